"""Imitation learning across camera angles (paper Sec. 6.3): behaviour cloning from pixels of
dm_control cheetah-run, trained on two cameras, tested on a third.

1. Expert: Stable-Baselines3 SAC on the cheetah's proprioceptive state (dm_control through
   shimmy), trained briefly (its quality matters little: it only labels the states).
2. Data: expert roll-outs (executed actions = the expert's deterministic action plus
   Gaussian noise, for state diversity; labels = the deterministic action). Each state is
   rendered from three free cameras (``mujoco.MjvCamera`` through dm_control's
   ``MovableCamera``: fixed azimuth/elevation/distance, looking at the torso's centre of
   mass, so each camera tracks the cheetah like the model's own ``side`` camera).
   Observations stack the last two frames (channels first); the same states are rendered
   by every camera, but no method is told which rows correspond.
3. Behaviour cloning (``icp_rl.abstractions.neural.imitation``), same encoder and head for
   all: ``misa`` (neural MISA across cameras-as-environments, action from the invariant
   latent), ``single`` (the first training camera only), ``pooled`` (both training cameras)
   and ``irm`` (pooled with the IRMv1 penalty on each camera's action risk).
4. Scores: mean squared action error on held-out episodes, on the training cameras and on
   the held-out camera (same states).

    MUJOCO_GL=egl python benchmarks/imitation_cameras.py --quick      # CPU, ~30 min
    MUJOCO_GL=egl python benchmarks/imitation_cameras.py --full --device cuda   # GPU

``--full`` (meant for a GPU, not run here): a 100k-step expert, 10 training roll-outs of 1000
steps, 64x64 frames, the paper's encoder (4 conv layers x 32 channels, z 50), 20k steps of
128 rows per camera, 5 seeds; its tables take about 10 GB of host memory (float64).
``--data FILE.npz`` caches the expert's rendered roll-outs so a rerun only trains.

Rendering: ``MUJOCO_GL=egl`` works on a CPU-only machine with Debian's ``libegl1`` and
``libgl1-mesa-dri`` (Mesa's llvmpipe); ``MUJOCO_GL=osmesa`` works too once ``libosmesa6``
is installed (it prints harmless clean-up tracebacks at exit). On this 2-core machine
either renders 64x64 frames at about 25-35 per second.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before dm_control/mujoco are imported

import argparse  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import shimmy  # noqa: E402, F401  (registers the dm_control/* environments)
import torch  # noqa: E402
from dm_control.mujoco.engine import MovableCamera  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine_line, write_section  # noqa: E402

from icp_rl.abstractions.neural import MISAConfig  # noqa: E402
from icp_rl.abstractions.neural.imitation import (  # noqa: E402
    IRMBehaviourCloning,
    MISABehaviourCloning,
    PooledBehaviourCloning,
    SingleEnvironmentBehaviourCloning,
    bc_config,
)
from icp_rl.rl import TransitionTable  # noqa: E402

ENV_ID = "dm_control/cheetah-run-v0"
#: name -> (azimuth, elevation) in degrees; distance 3 m, looking at the torso's centre of mass
CAMERAS = {"az60": (60.0, -20.0), "az120": (120.0, -20.0), "az90": (90.0, -10.0)}
TRAIN_CAMERAS, HELDOUT_CAMERA = ("az60", "az120"), "az90"
METHODS = ("misa", "single", "pooled", "irm")
FIGURES = Path(__file__).resolve().parent / "figures"


def make_env(seed: int) -> gym.Env:
    env = gym.wrappers.FlattenObservation(gym.make(ENV_ID))
    env.reset(seed=seed)
    return env


def train_expert(args) -> SAC:
    env = make_env(args.seed_base)
    # lr 1e-3 and an initial entropy weight 0.1 (SB3: 3e-4 and 1.0) make the policy decisive
    # within a few thousand steps: with SB3's defaults, 6000 steps gave deterministic actions
    # of sd 0.09, labels a constant predicts as well as any image model
    expert = SAC("MlpPolicy", env, learning_starts=1000, seed=args.seed_base, verbose=0,
                 learning_rate=1e-3, ent_coef="auto_0.1", batch_size=args.expert_batch,
                 policy_kwargs={"net_arch": [args.expert_hidden] * 2},
                 device="cpu" if args.device == "cpu" else "auto")
    expert.learn(args.expert_steps, progress_bar=False)
    return expert


def collect(expert: SAC, args) -> dict[str, np.ndarray]:
    """Roll the expert out; render every visited state from every camera."""
    rng = np.random.default_rng(args.seed_base + 1)
    env = make_env(args.seed_base + 2)
    physics = env.unwrapped.physics
    cams = {name: MovableCamera(physics, args.size, args.size) for name in CAMERAS}
    E, T = args.episodes, args.episode_steps
    frames = {n: np.zeros((E, T + 1, 3, args.size, args.size), np.uint8) for n in CAMERAS}
    actions = np.zeros((E, T, 6))
    rewards, returns = np.zeros((E, T)), []

    def render(e: int, t: int) -> None:
        lookat = physics.named.data.subtree_com["torso"].copy()
        for name, (azimuth, elevation) in CAMERAS.items():
            cams[name].set_pose(lookat, 3.0, azimuth, elevation)
            frames[name][e, t] = cams[name].render().transpose(2, 0, 1)

    bar = tqdm(total=E * T, desc="roll-outs + rendering", disable=args.quiet)
    for e in range(E):
        obs, _ = env.reset(seed=args.seed_base + 100 + e)
        render(e, 0)
        for t in range(T):
            label, _ = expert.predict(obs, deterministic=True)
            act = np.clip(label + rng.normal(0, args.action_noise, 6), -1, 1)
            obs, r, *_ = env.step(act)
            actions[e, t], rewards[e, t] = label, r
            render(e, t + 1)
            bar.update()
        returns.append(rewards[e].sum())
    bar.close()
    return {"actions": actions, "rewards": rewards, "returns": np.array(returns),
            **{f"frames_{n}": f for n, f in frames.items()}}


def table_for(data: dict[str, np.ndarray], camera: str, episodes: range) -> TransitionTable:
    """Two stacked frames per observation (the first frame repeated at t = 0)."""
    f = data[f"frames_{camera}"][list(episodes)].astype(np.float64) / 255.0
    prev = np.concatenate([f[:, :1], f[:, :-2]], axis=1)          # frame t-1 for t = 0..T-1
    obs = np.concatenate([prev, f[:, :-1]], axis=2)              # (E, T, 6, S, S)
    nxt = np.concatenate([f[:, :-1], f[:, 1:]], axis=2)
    n = obs.shape[0] * obs.shape[1]
    return TransitionTable(obs.reshape(n, -1), data["actions"][list(episodes)].reshape(n, -1),
                           data["rewards"][list(episodes)].reshape(n),
                           nxt.reshape(n, -1), environment=np.full(n, camera))


def configs(args) -> tuple[MISAConfig, MISAConfig]:
    common = dict(encoder="conv", z_dim=args.z_dim, conv_layers=args.conv_layers,
                  conv_channels=args.conv_channels, batch_size=args.batch, lr=args.lr,
                  device=args.device, num_threads=1)
    misa = MISAConfig(h_dim=args.h_dim, hidden_sizes=(args.hidden,),
                      dynamics_hidden=(args.hidden,), classifier_hidden=(args.hidden,),
                      alpha_C=args.alpha_c, **common)
    return misa, bc_config(irm_weight=args.irm_weight, irm_anneal_steps=args.steps // 10,
                           **common)


def make_model(method: str, shape: tuple[int, ...], args):
    misa_cfg, bc_cfg = configs(args)
    head = (args.hidden, args.hidden)
    if method == "misa":
        return MISABehaviourCloning(shape, 6, len(TRAIN_CAMERAS), misa_cfg, head_hidden=head)
    if method == "single":
        return SingleEnvironmentBehaviourCloning(shape, 6, config=bc_cfg, head_hidden=head,
                                                 environment=TRAIN_CAMERAS[0])
    cls = PooledBehaviourCloning if method == "pooled" else IRMBehaviourCloning
    return cls(shape, 6, config=bc_cfg, head_hidden=head)


def run_one(method: str, seed: int, tables: dict, args) -> dict:
    torch.set_num_threads(1)
    shape = (6, args.size, args.size)
    model = make_model(method, shape, args)
    train = {c: tables["train", c] for c in TRAIN_CAMERAS}
    start = time.perf_counter()
    model.fit(train, args.steps, seed=seed, progress=not args.quiet)
    seconds = time.perf_counter() - start
    test = {c: model.action_error(tables["test", c]) for c in CAMERAS}
    fit = {c: model.action_error(tables["train", c]) for c in TRAIN_CAMERAS}
    return {"method": method, "seed": seed, "seconds": seconds, "test_error": test,
            "train_error": fit,
            "train_cameras_error": float(np.mean([test[c] for c in TRAIN_CAMERAS])),
            "heldout_error": test[HELDOUT_CAMERA]}


def _ms(values) -> str:
    v = np.asarray(values, dtype=float)
    se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return f"{v.mean():.4f} ± {se:.4f}"


def summary_table(rows: list[dict], baseline_mse: float) -> str:
    out = ["| method | fit error (training episodes, training cameras) | test error, training "
           f"cameras {'/'.join(TRAIN_CAMERAS)} | test error, held-out camera {HELDOUT_CAMERA} "
           "| seconds per fit |", "|---|---|---|---|---|"]
    for m in METHODS:
        rs = [r for r in rows if r["method"] == m]
        if rs:
            out.append(f"| {m} | {_ms([np.mean(list(r['train_error'].values())) for r in rs])}"
                       f" | {_ms([r['train_cameras_error'] for r in rs])} | "
                       f"{_ms([r['heldout_error'] for r in rs])} | "
                       f"{np.mean([r['seconds'] for r in rs]):.0f} |")
    out.append(f"| (predict the mean training action) | | {baseline_mse:.4f} | "
               f"{baseline_mse:.4f} | |")
    return "\n".join(out)


def reading(rows: list[dict]) -> str:
    """Is MISA's held-out-camera error below every baseline's by more than 2 standard errors
    of the difference (seeds paired by nothing: Welch-style standard error)?"""
    def errs(m: str) -> np.ndarray:
        return np.array([r["heldout_error"] for r in rows if r["method"] == m])

    misa = errs("misa")
    lines, wins = ["Reading (computed from the runs above):"], []
    for m in METHODS[1:]:
        base = errs(m)
        if len(base) < 2 or len(misa) < 2:
            continue
        diff = base.mean() - misa.mean()
        se = np.sqrt(base.var(ddof=1) / len(base) + misa.var(ddof=1) / len(misa))
        wins.append(diff > 2 * se)
        lines.append(f"- held-out camera: {m} {base.mean():.4f} vs MISA {misa.mean():.4f}, "
                     f"difference {diff:+.4f} ± {se:.4f} (positive = MISA lower).")
    if wins:
        verdict = ("reproduced: MISA's held-out-camera action error is below every baseline's "
                   "by more than 2 standard errors" if all(wins) else
                   "not reproduced at this budget: MISA's held-out-camera error is not below "
                   "every baseline's by more than 2 standard errors")
        lines.append(f"- The paper's claim (Sec. 6.3, Fig. 6) is {verdict}.")
    return "\n".join(lines)


def plot(rows: list[dict], data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(10, 3.4))
    for k, cam in enumerate(CAMERAS):
        ax = fig.add_subplot(1, 5, k + 1)
        frames = data[f"frames_{cam}"]
        ax.imshow(frames[-1, min(50, frames.shape[1] - 1)].transpose(1, 2, 0))
        ax.set_title(cam + (" (held out)" if cam == HELDOUT_CAMERA else " (train)"), fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(1, 5, (4, 5))
    x = np.arange(len(METHODS))
    for j, (key, label) in enumerate((("train_cameras_error", "training cameras"),
                                      ("heldout_error", "held-out camera"))):
        vals = [[r[key] for r in rows if r["method"] == m] for m in METHODS]
        mean = [np.mean(v) if v else np.nan for v in vals]
        se = [np.std(v, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0 for v in vals]
        ax.bar(x + (j - 0.5) * 0.38, mean, 0.38, yerr=se, label=label, capsize=3)
    ax.set_xticks(x, METHODS)
    ax.set_ylabel("action MSE (test episodes)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CPU configuration (default)")
    ap.add_argument("--full", action="store_true", help="GPU configuration (use --device cuda)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seeds", type=int)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--expert-steps", type=int)
    ap.add_argument("--expert-hidden", type=int, help="width of the expert's two layers")
    ap.add_argument("--expert-batch", type=int)
    ap.add_argument("--episodes", type=int, help="roll-outs; the last one is the test set")
    ap.add_argument("--episode-steps", type=int)
    ap.add_argument("--action-noise", type=float, default=0.3)
    ap.add_argument("--size", type=int, help="image side in pixels")
    ap.add_argument("--steps", type=int, help="gradient steps per fit")
    ap.add_argument("--batch", type=int, help="rows per camera per step")
    ap.add_argument("--conv-layers", type=int)
    ap.add_argument("--conv-channels", type=int)
    ap.add_argument("--z-dim", type=int)
    ap.add_argument("--h-dim", type=int)
    ap.add_argument("--hidden", type=int)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--alpha-c", type=float, default=0.1)
    ap.add_argument("--irm-weight", type=float, default=10.0)
    ap.add_argument("--seed-base", type=int, default=0)
    ap.add_argument("--data", help="cache the expert's rendered roll-outs in this .npz "
                    "(read back when it exists, with allow_pickle=False)")
    ap.add_argument("--json", help="save every run as JSON")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--no-results", action="store_true", help="do not update RESULTS.md")
    ap.add_argument("--figure", help="file name of the figure in benchmarks/figures "
                    "(default imitation_cameras.png, imitation_cameras_full.png with --full)")
    args = ap.parse_args(argv)
    full = {"seeds": 5, "expert_steps": 100_000, "expert_hidden": 256, "expert_batch": 256,
            "episodes": 11, "episode_steps": 1000,
            "size": 64, "steps": 20_000, "batch": 128, "conv_layers": 4, "conv_channels": 32,
            "z_dim": 50, "h_dim": 50, "hidden": 200}
    quick = {"seeds": 3, "expert_steps": 9_000, "expert_hidden": 128, "expert_batch": 128,
             "episodes": 8, "episode_steps": 400,
             "size": 32, "steps": 1_200, "batch": 32, "conv_layers": 2, "conv_channels": 16,
             "z_dim": 32, "h_dim": 16, "hidden": 64}
    for key, value in (full if args.full else quick).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.episodes < 2:
        ap.error("--episodes must be >= 2 (the last roll-out is the test set)")
    return args


def load_or_collect(args) -> tuple[dict, float]:
    start = time.perf_counter()
    if args.data and Path(args.data).exists():
        with np.load(args.data, allow_pickle=False) as f:
            return dict(f), 0.0
    expert = train_expert(args)
    data = collect(expert, args)
    if args.data:
        np.savez_compressed(args.data, **data)
    return data, time.perf_counter() - start


def main(argv=None) -> int:
    args = parse(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    data, data_seconds = load_or_collect(args)
    train_eps, test_eps = range(args.episodes - 1), range(args.episodes - 1, args.episodes)
    tables = {(split, c): table_for(data, c, eps) for c in CAMERAS
              for split, eps in (("train", train_eps), ("test", test_eps))}
    mean_action = data["actions"][list(train_eps)].reshape(-1, 6).mean(0)
    baseline = float(((data["actions"][list(test_eps)] - mean_action) ** 2).mean())
    rows = []
    jobs = [(m, s) for s in range(args.seeds) for m in args.methods]
    for method, seed in tqdm(jobs, desc="fits", disable=args.quiet):
        rows.append(run_one(method, seed, tables, args))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))
    seconds = time.perf_counter() - t0
    FIGURES.mkdir(exist_ok=True)
    figure = FIGURES / (args.figure or f"imitation_cameras{'_full' if args.full else ''}.png")
    plot(rows, data, figure)
    argv_used = sys.argv[1:] if argv is None else list(argv)
    command = shlex.join(["MUJOCO_GL=" + os.environ["MUJOCO_GL"], "python",
                          "benchmarks/imitation_cameras.py"] + argv_used)
    cams = ", ".join(f"{n} (azimuth {a:g}°, elevation {e:g}°)" for n, (a, e) in CAMERAS.items())
    text = "\n".join([
        "## Imitation learning across camera angles (paper Sec. 6.3, reduced)", "",
        f"Command: `{command}`. {machine_line()} {seconds / 60:.1f} min in all "
        f"(expert + roll-outs + rendering {data_seconds / 60:.1f} min). Seeds "
        f"0..{args.seeds - 1} (model initialisation and batches; one data set).", "",
        f"Expert: SB3 SAC ({args.expert_hidden}x{args.expert_hidden}, batch "
        f"{args.expert_batch}, lr 1e-3, initial entropy weight 0.1), {args.expert_steps} "
        f"steps on the state of {ENV_ID}; expert action sd {data['actions'].std():.2f}; roll-out "
        f"returns (noisy actions, sd {args.action_noise:g}, {args.episode_steps} steps): "
        f"{', '.join(f'{r:.0f}' for r in data['returns'])}. Data: {args.episodes - 1} "
        f"training roll-outs, 1 test roll-out, two stacked {args.size}x{args.size} RGB "
        f"frames. Cameras (free MjvCamera, 3 m from the torso's centre of mass): {cams}; "
        f"training {' and '.join(TRAIN_CAMERAS)}, held out {HELDOUT_CAMERA}. Same conv "
        f"encoder for all ({args.conv_layers} layers x {args.conv_channels} channels, "
        f"z {args.z_dim}), action head {args.hidden}x{args.hidden}, {args.steps} steps of "
        f"{args.batch} rows per camera, lr {args.lr:g}; MISA h {args.h_dim}, alpha_C "
        f"{args.alpha_c:g}; IRM weight {args.irm_weight:g}. Action MSE (6 actions in "
        "[-1, 1]), mean ± standard error over seeds.", "",
        summary_table(rows, baseline), "",
        reading(rows), "",
        f"![imitation across cameras](figures/{figure.name})",
    ])
    print(text)
    if not args.no_results:
        write_section("imitation_cameras" + ("_full" if args.full else ""), text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
