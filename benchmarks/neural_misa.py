"""Neural MISA vs its baselines on held-out environments (Zhang, Lyle et al. 2020, Sec. 6.1.2).

Pendulum-v1, random-policy transitions, two experiments (what is compared: see METHOD):

* pixels: the rendered pendulum (two stacked frames, so the velocity is visible) on an
  environment-specific background colour (RichObservationWrapper); 2 training and 2 held-out
  backgrounds, drawn per seed uniformly from [0, 255]^3;
* vector: (cos, sin, theta_dot) + noise, a noise-free copy factor * theta_dot and the
  environment id (SpuriousCorrelationWrapper, the paper's RL setting); training factors 1 and
  2, held-out -1, 3 (the paper's test factor) and 5.

    .venv/bin/python benchmarks/neural_misa.py --quick    # 11 + 6 min on 1 CPU thread
    .venv/bin/python benchmarks/neural_misa.py            # full: ~80 h + 3 h on CPU
    .venv/bin/python benchmarks/neural_misa.py --report results.json  # re-render only
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import ROOT, machine_line, write_section  # noqa: E402

from icp_rl.abstractions.neural import (  # noqa: E402
    IRMModel,
    MISAConfig,
    NeuralMISA,
    PooledModel,
    SingleEnvironmentMISA,
)
from icp_rl.rl import TransitionTable  # noqa: E402
from icp_rl.rl.adapters.gym_collect import collect_transitions  # noqa: E402
from icp_rl.rl.envs import RichObservationWrapper, SpuriousCorrelationWrapper  # noqa: E402

FIGURES = ROOT / "benchmarks" / "figures"
MODELS = ("MISA", "MISA - 1 env", "Pooled - 1 decoder", "IRM")


@dataclass
class Setting:
    """One experiment: its data, model configuration and training schedule."""

    name: str
    description: str
    shape: tuple[int, ...]
    config: MISAConfig
    steps: int
    eval_every: int
    seeds: int
    n_train: int
    n_held_out: int
    train: dict = field(default_factory=dict)      # label -> env (then -> table)
    held_out: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)


# ------------------------------------------------------------------ settings
def background_colours(n: int, seed: int) -> list[tuple[int, int, int]]:
    """``n`` colours uniform on [0, 255]^3, redrawing those near the rod or the axle."""
    rng, out = np.random.default_rng(seed), []
    while len(out) < n:
        c = rng.integers(0, 256, size=3)
        if min(np.linalg.norm(c - np.array(p)) for p in ((204, 77, 77), (0, 0, 0))) >= 80:
            out.append(tuple(int(v) for v in c))
    return out


def pixel_setting(quick: bool, seed: int = 0) -> Setting:
    size = 24 if quick else 32
    colours = background_colours(4, 2020 + seed)
    cfg = dict(z_dim=16, h_dim=8, conv_layers=2, conv_channels=16, dynamics_hidden=(64, 64),
               classifier_hidden=(64,), batch_size=32) if quick else \
        dict(z_dim=50, h_dim=50, conv_layers=4, conv_channels=32, batch_size=128)
    s = Setting("pixels", "", (6, size, size), MISAConfig(**cfg), 2000 if quick else 20000,
                200 if quick else 1000, 3 if quick else 10, 5000 if quick else 10000,
                1000 if quick else 2000)

    def make(c):
        env = gym.make("Pendulum-v1", render_mode="rgb_array")
        env.unwrapped.screen_dim = 4 * size  # render at 4x the image size: 8x faster than 500
        return RichObservationWrapper(env, size=(size, size), background=c, frame_stack=2,
                                      dtype=np.float32)
    labels = [f"rgb{c}".replace(" ", "") for c in colours]
    s.train = {labels[k]: make(colours[k]) for k in (0, 1)}
    s.held_out = {labels[k]: make(colours[k]) for k in (2, 3)}
    s.description = (
        f"Pendulum-v1 rendered at {4 * size}x{4 * size} and area-averaged to {size}x{size} "
        f"RGB, 2 stacked frames (observation {s.shape}, values in [0, 1]); 2 training and 2 "
        "held-out backgrounds, drawn per seed uniformly from [0, 255]^3 (colours within 80 "
        "of the red rod or the black axle are redrawn)")
    return s


def vector_setting(quick: bool, noise_sd: float, seed: int = 0) -> Setting:
    cfg = dict(z_dim=16, h_dim=8, hidden_sizes=(64, 64), dynamics_hidden=(64, 64),
               classifier_hidden=(64,)) if quick else dict(z_dim=50, h_dim=50)
    s = Setting("vector", "", (5,), MISAConfig(**cfg), 4000 if quick else 20000,
                250 if quick else 1000, 5 if quick else 10, 20000 if quick else 50000,
                5000 if quick else 10000)
    factors = {"x1": (1.0, 0), "x2": (2.0, 1), "x-1": (-1.0, 2), "x3": (3.0, 3),
               "x5": (5.0, 4)}

    def make(label):
        f, i = factors[label]
        return SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=-1, factor=f,
                                          include_env_id=True, env_id=i, noise_sd=noise_sd)
    s.train = {k: make(k) for k in ("x1", "x2")}
    s.held_out = {k: make(k) for k in ("x-1", "x3", "x5")}
    s.description = (
        f"Pendulum-v1 state (cos, sin, theta_dot) + N(0, {noise_sd}^2) noise, then "
        "factor * theta_dot (noise-free) and the scalar environment id; training factors 1, "
        "2 (ids 0, 1), held-out factors -1, 3 (the paper's test factor), 5 (ids 2, 3, 4)")
    return s


def collect(setting: Setting, seed: int) -> None:
    """Replace the environments by tables of random-policy transitions (one seed per env)."""
    k = 0
    for part, n in (("train", setting.n_train), ("held_out", setting.n_held_out)):
        for label, env in getattr(setting, part).items():
            base = 1000 * seed + 17 * k
            getattr(setting, part)[label] = collect_transitions(
                env, None, n, seed=base, environment=label)
            if part == "train":
                setting.validation[label] = collect_transitions(
                    env, None, setting.n_held_out // 2, seed=base + 7, environment=label)
            k += 1


def relabel(table: TransitionTable, label) -> TransitionTable:
    return TransitionTable(table.observations, table.actions, table.rewards,
                           table.next_observations, environment=label)


# ------------------------------------------------------------------ training
def make_model(name: str, s: Setting, first_label):
    cfg = s.config.with_updates(irm_weight=10.0, irm_anneal_steps=s.steps // 10)
    if name == "MISA":
        return NeuralMISA(s.shape, 1, 2, cfg)
    if name == "MISA - 1 env":
        return SingleEnvironmentMISA(s.shape, 1, config=cfg, environment=first_label)
    return (PooledModel if name.startswith("Pooled") else IRMModel)(s.shape, 1, 2, cfg)


def errors(model, name: str, tables: dict, heads: dict) -> dict[str, float]:
    """Mean over ``tables`` of the reward and next-observation errors; MISA decodes an
    unseen environment with each training head in ``heads`` (label -> relabelled tables)."""
    out = {"reward": [], "next_observation": []}
    for label, table in tables.items():
        evs = [model.evaluate(t) for t in heads[label]] if name == "MISA" and label in heads \
            else [model.evaluate(table)]
        out["reward"].append(evs[0]["reward"])
        out["next_observation"].append(float(np.mean([e["next_observation"] for e in evs])))
    return {k: float(np.mean(v)) for k, v in out.items()} | {"per_env": out}


def run_setting(make, progress: bool) -> dict:
    """For every seed: make the setting ``make(seed)`` (environments, data) and train every
    model; held-out curves, final errors on fresh training-environment transitions."""
    s = make(0)
    runs, refs, envs = {m: [] for m in MODELS}, [], []
    collect_seconds = 0.0
    bar = tqdm(total=s.seeds * len(MODELS) * s.steps, disable=not progress, desc=s.name)
    for seed in range(s.seeds):
        s = make(seed)
        t0 = time.perf_counter()
        collect(s, seed)
        collect_seconds += time.perf_counter() - t0
        train = TransitionTable.concatenate(list(s.train.values()))
        labels = list(s.train)
        heads = {h: [relabel(t, lab) for lab in labels] for h, t in s.held_out.items()}
        held = list(s.held_out.values())
        refs.append({"reward (training-mean predictor)": float(np.mean(
            [np.mean((t.rewards - train.rewards.mean()) ** 2) for t in held])),
            "next observation (x' = x)": float(np.mean(
                [np.mean((t.next_observations - t.observations) ** 2) for t in held]))})
        envs.append({"train": labels, "held_out": list(s.held_out)})
        for name in MODELS:
            model = make_model(name, s, labels[0])
            curve = {"step": [], "reward": [], "next_observation": [], "per_env": []}
            seconds, done, chunk = 0.0, 0, 0
            while done < s.steps:
                k = min(s.eval_every, s.steps - done)
                t0 = time.perf_counter()
                model.fit(train, k, seed=seed * 100_003 + chunk, progress=False)
                seconds += time.perf_counter() - t0
                done, chunk = done + k, chunk + 1
                ev = errors(model, name, s.held_out, heads)
                curve["step"].append(done)
                for key in ("reward", "next_observation", "per_env"):
                    curve[key].append(ev[key])
                bar.update(k)
            runs[name].append({"seed": seed, "curve": curve, "train_seconds": seconds,
                               "seconds_per_step": seconds / s.steps,
                               "training_envs": errors(model, name, s.validation, {})})
        del train, heads
        s.train = s.held_out = s.validation = {}
    bar.close()
    return {"name": s.name, "description": s.description, "config": s.config.to_dict(),
            "steps": s.steps, "eval_every": s.eval_every, "seeds": s.seeds,
            "n_train": s.n_train, "n_held_out": s.n_held_out, "collect_seconds": collect_seconds,
            "reference": {k: float(np.mean([r[k] for r in refs])) for k in refs[0]},
            "environments": envs, "runs": runs,
            "held_out": envs[0]["held_out"] if all(e == envs[0] for e in envs) else None}


def time_full_config(s: Setting, repeats: int = 3) -> dict[str, float]:
    """Seconds per training step of each model in ``s``'s configuration (synthetic data)."""
    rng = np.random.default_rng(0)
    d = int(np.prod(s.shape))
    data = TransitionTable.concatenate([TransitionTable(
        rng.uniform(size=(256, d)), rng.uniform(-2, 2, size=(256, 1)), rng.normal(size=256),
        rng.uniform(size=(256, d)), environment=e) for e in ("a", "b")])
    out = {}
    for name in MODELS:
        model = make_model(name, s, "a")
        model.fit(data, 1, seed=0, progress=False)
        t0 = time.perf_counter()
        model.fit(data, repeats, seed=1, progress=False)
        out[name] = (time.perf_counter() - t0) / repeats
    return out


# ------------------------------------------------------------------ reporting
def mean_se(v) -> tuple:
    """Mean and standard error over the first axis."""
    v = np.asarray(v, dtype=float)
    return v.mean(0), v.std(0, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else v[0] * np.nan


def summary(res: dict, key: str, where: str = "curve") -> dict:
    """Final mean and standard error over seeds, per model."""
    return {name: mean_se([r[where][key][-1] if where == "curve" else r[where][key]
                           for r in runs]) for name, runs in res["runs"].items()}


def changed(cfg: MISAConfig) -> str:
    """The fields of ``cfg`` that differ from MISAConfig's defaults."""
    base = MISAConfig().to_dict()
    return ", ".join(f"{k}={v}" for k, v in cfg.to_dict().items()
                     if v != base[k] and k != "device") or "defaults"


def per_env_table(res: dict) -> str:
    """Final reward error per held-out environment (mean ± SE over seeds); empty when the
    held-out environments differ between seeds."""
    if not res["held_out"]:
        return ""
    lines = ["| model | " + " | ".join(f"reward MSE, {h}" for h in res["held_out"]) + " |",
             "|---" * (len(res["held_out"]) + 1) + "|"]
    for name, runs in res["runs"].items():
        m, se = mean_se([r["curve"]["per_env"][-1]["reward"] for r in runs])
        lines.append(f"| {name} | " + " | ".join(map(fmt, zip(m, se))) + " |")
    return "\n".join(lines)


def fmt(mean_se: tuple[float, float]) -> str:
    return f"{mean_se[0]:.4g} ± {mean_se[1]:.2g}"


def table(res: dict) -> str:
    cols = [("held-out reward MSE", summary(res, "reward")),
            ("held-out next-obs MSE", summary(res, "next_observation")),
            ("training-env reward MSE", summary(res, "reward", "training_envs")),
            ("training-env next-obs MSE", summary(res, "next_observation", "training_envs"))]
    lines = ["| model | " + " | ".join(c for c, _ in cols) + " | train s/step |",
             "|---" * (len(cols) + 2) + "|"]
    for name, runs in res["runs"].items():
        sps = np.mean([r["seconds_per_step"] for r in runs])
        lines.append(f"| {name} | " + " | ".join(fmt(v[name]) for _, v in cols)
                     + f" | {sps * 1e3:.1f} ms |")
    ref = res["reference"]
    lines.append("| *reference* | " + f"{ref['reward (training-mean predictor)']:.4g} "
                 "(predict the training mean) | "
                 f"{ref[next(iter(k for k in ref if k.startswith('next')))]:.4g} "
                 "(predict x' = x) | | | |")
    return "\n".join(lines)


def comparison(res: dict) -> str:
    """Automatic verdict: MISA's final held-out reward error vs each baseline, paired by seed
    (a seed gives every model the same data and environments)."""
    def final(name):
        return np.array([r["curve"]["reward"][-1] for r in res["runs"][name]])
    misa, parts = final("MISA"), []
    for name in MODELS[1:]:
        d = final(name) - misa
        m, se = mean_se(d)
        word = ("lower than" if m > 0 else "higher than") if abs(m) > 2 * se \
            else "not distinguishable from"
        parts.append(f"{word} {name}'s (difference {m:+.3g} ± {se:.2g}, MISA lower in "
                     f"{int((d > 0).sum())} of {len(d)} seeds)")
    return ("Paired by seed, MISA's final held-out reward error is " + "; ".join(parts)
            + " (a mean difference beyond 2 standard errors counts as a difference).")


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, ref, title in (
            (axes[0], "reward", "reward (training-mean predictor)",
             "reward error, held-out envs (reward units²)"),
            (axes[1], "next_observation", "next observation (x' = x)",
             "next-observation error, held-out envs")):
        for name, runs in res["runs"].items():
            steps = np.array(runs[0]["curve"]["step"])
            mean, se = mean_se([r["curve"][key] for r in runs])
            se = np.nan_to_num(se)
            ax.plot(steps, mean, label=name)
            ax.fill_between(steps, mean - se, mean + se, alpha=0.25)
        ax.axhline(res["reference"][ref], color="grey", ls="--", lw=1, label=ref)
        ax.set_yscale("log")
        ax.set_xlabel("training step")
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8)
    axes[1].legend(handles=axes[1].get_lines()[-1:], fontsize=8)
    fig.suptitle(f"Neural MISA, {res['name']}: {res['seeds']} seeds, mean ± 1 SE",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def estimate(res: dict) -> str:
    """Expected CPU time of the full configuration from its measured per-step costs."""
    full, costs = res["full"], res["full_costs"]
    quick_train = sum(r["train_seconds"] for runs in res["runs"].values() for r in runs)
    overhead = res["seconds"] / max(quick_train, 1e-9)  # data, evaluation, fit overheads
    train = sum(costs.values()) * full["steps"] * full["seeds"]
    return (f"Full configuration ({full['seeds']} seeds x {full['steps']} steps, observation "
            f"{tuple(full['shape'])}, {full['n_train']} transitions per training env; "
            f"MISAConfig {changed(MISAConfig.from_dict(full['config']))}): measured training "
            "cost per step " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in costs.items())
            + f" (1 CPU thread); expected about {train / 3600:.1f} h of training, "
            f"{train * overhead / 3600:.1f} h with this run's overhead factor "
            f"{overhead:.2f} (data collection, evaluation, data preparation in `fit`).")


def section(res: dict) -> list[str]:
    name = res["name"]
    return [
        f"### {name.capitalize()} ({res['label']} configuration)", "",
        res["description"] + ".", "",
        f"{res['seeds']} seeds (each: new data{' and backgrounds' if name == 'pixels' else ''}"
        f", new initialisation and batches), {res['steps']} steps, held-out errors every "
        f"{res['eval_every']} steps, {res['n_train']} random-policy transitions per training "
        f"environment, {res['n_held_out']} per held-out environment (and "
        f"{res['n_held_out'] // 2} fresh ones per training environment for the training-env "
        f"columns); MISAConfig {changed(MISAConfig.from_dict(res['config']))}; IRM penalty "
        f"weight 10 after {res['steps'] // 10} steps. Run time {res['seconds'] / 60:.1f} min "
        f"(data collection {res['collect_seconds']:.0f} s); 'train s/step' is the wall time "
        "of the `fit` calls per step.", "",
        table(res), "", *([per_env_table(res), ""] if res["held_out"] else []),
        f"![{name}](figures/neural_misa_{name}.png)", "",
        comparison(res), "", estimate(res), ""]


# ------------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small images, networks and runs")
    ap.add_argument("--experiment", choices=("pixels", "vector", "both"), default="both")
    ap.add_argument("--seeds", type=int, help="seeds (default: quick 3 / 5, full 10)")
    ap.add_argument("--steps", type=int, help="training steps per model and seed")
    ap.add_argument("--eval-every", type=int, help="steps between held-out evaluations")
    ap.add_argument("--noise-sd", type=float, default=0.1, help="vector: state noise sd")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--json", help="save all curves and results as JSON")
    ap.add_argument("--report", metavar="JSON", help="only re-render figures and RESULTS.md "
                    "from a JSON file written by --json")
    ap.add_argument("--no-results", action="store_true", help="do not write RESULTS/figures")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.report:
        results = json.loads(Path(args.report).read_text())
    else:
        results = {}
        names = ("pixels", "vector") if args.experiment == "both" else (args.experiment,)
        command = shlex.join(["python", "benchmarks/neural_misa.py"] + sys.argv[1:])
        for name in names:
            results[name] = run_experiment(name, args)
            results[name]["command"] = command
            print("\n".join(section(results[name])), flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    if args.no_results:
        return 0
    for name, res in results.items():
        plot(res, FIGURES / f"neural_misa_{name}.png")
    if set(results) != {"pixels", "vector"}:
        print("RESULTS.md is only updated when both experiments ran", file=sys.stderr)
        return 0
    first = next(iter(results.values()))
    total = sum(r["seconds"] for r in results.values())
    text = "\n".join([
        "## Neural MISA: held-out environments (rich observations, spurious dimensions)", "",
        f"Command: `{first['command']}` ({first['label']} configuration, total "
        f"{total / 60:.1f} min). {first['machine']}", "",
        METHOD, "", *section(results["pixels"]), *section(results["vector"]), READING])
    write_section("neural_misa", text)
    print("updated benchmarks/RESULTS.md", file=sys.stderr)
    return 0


def run_experiment(name: str, args) -> dict:
    """Run one experiment with the command line's overrides; its results as plain data."""
    def make(seed, quick=args.quick):
        s = pixel_setting(quick, seed) if name == "pixels" else \
            vector_setting(quick, args.noise_sd, seed)
        if quick == args.quick:
            s.seeds = args.seeds or s.seeds
            s.steps = args.steps or s.steps
            s.eval_every = args.eval_every or s.eval_every
        return s
    start = time.perf_counter()
    res = run_setting(make, progress=not args.quiet)
    res["seconds"] = time.perf_counter() - start
    full = make(0, quick=False)
    res["full_costs"] = time_full_config(full)
    res["full"] = {"seeds": full.seeds, "steps": full.steps, "n_train": full.n_train,
                   "shape": list(full.shape), "config": full.config.to_dict()}
    res["label"] = "quick" if args.quick else "full"
    res["machine"] = f"{machine_line()} torch {torch.__version__}, 1 thread."
    return res


METHOD = """Pendulum-v1, random-policy transitions. Models: NeuralMISA (2 training environments),
SingleEnvironmentMISA ('MISA - 1 env', the first one only), PooledModel ('Pooled - 1 decoder')
and IRMModel (pooled, IRMv1 penalty). **Plotted: the reward error on the held-out
environments**, E[(R(phi(x), a, phi(x')) - r)^2] in reward units. Every model predicts the
same observed reward from its own latents, so this is comparable across models. The latent
part of `model_error` (what the paper's reference code plots) is not: it is measured in each
model's own latent space, and an encoder that shrinks its latents scores well on it. Also
recorded: the next-observation error (mean squared error per pixel in [0, 1], or per
dimension). MISA needs an environment-specific head to decode, so on an unseen environment
this is the mean over its two training heads (psi_e, f_eta^e); MISA - 1 env uses its one
head. Tables: mean ± standard error over seeds at the last step."""

READING = """### Reading (quick configuration, CPU scale)

**MISA does not beat the baselines here.** *Vector:* all models trained on two environments
fit them about equally well (reward MSE on fresh training-environment transitions 0.11 for MISA
and pooled, 0.16 for IRM). All of them lose most of that on the held-out factors (4.0-5.4;
predicting the mean gives 13.2). MISA is a little better than pooled (lower in 4 of 5 paired
seeds, about 2 SE) and indistinguishable from IRM. MISA - 1 env never saw the factor vary; it
is far the worst and grows with the factor (27 at 5x). Training on several environments helps,
but the paper's zero-shot invariance does not appear. Likely why: the environment classifier
ends near chance (cross-entropy 0.67 vs ln 2 = 0.69, checked on one seed of each experiment),
so phi's distribution is nearly the same in both training environments, but phi still reads
the spurious inputs. With the id in the observation, copy / factor(id) is an exactly invariant
feature on the training pair, and any weight on the copy or the id is extrapolated at factors
-1, 3, 5 (ids 2-4). Matching latent distributions over two environments does not single out
the causal features (the paper's RL agent also puts an L1 penalty on the latent; not used here).

*Pixels:* no model generalises reliably to new backgrounds. Held-out reward MSE is 8.9-14.8
(the constant predictor gives 12.7), and the spread between seeds (which colours were drawn)
is much larger than between models. In the seed whose held-out colours are near its training
colours, every model gets 0.7-1.5; in the other two, every model is near or above the constant
predictor. The held-out next-observation error is over 100x that of copying x (0.09-0.12 vs
0.0007) because the decoders paint a training background. MISA does train (training-env reward
MSE 0.11, pooled 0.06); what is missing at this scale is invariance to unseen colours. Two
training colours give little to generalise from, and the networks are small (2 conv layers of
16 channels, z of 16) and briefly trained (2000 steps of 32 transitions per environment). So
this run neither confirms nor refutes the paper's Figure 3 (Cheetah Run, 84x84, 10 seeds). The
test is the full configuration: about 80 h on one CPU thread (estimates above). There was no
GPU to measure on; those small networks should be launch-bound at roughly 5-10 ms per model
step, i.e. about 1-2 h for 10 seeds x 20000 steps x 4 models (an estimate)."""

if __name__ == "__main__":
    raise SystemExit(main())
