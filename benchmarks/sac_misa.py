"""SAC with MISA against SAC and SAC + IRM under spurious correlations (paper Sec. 6.4).

Training environments: Pendulum-v1 (or any Box-observation gym id, e.g. a dm_control task
through shimmy with ``--env dm_control/cartpole-swingup-v0``, the paper's task; needs
``pip install "shimmy[dm-control]"``) wrapped by ``SpuriousCorrelationWrapper``: Gaussian noise
(sd ``--noise``) on the original dimensions, a noise-free spurious copy
``factor * obs[-1]`` with factors 1x and 2x, optionally a one-hot environment id (3
slots). Held-out environment: factor 3x (never a training factor) and its own id slot.
Agents (Stable-Baselines3 SAC underneath, the same networks: a linear 50-d encoder and
two hidden layers): ``sac`` (plain SB3 SAC), ``sac_irm`` (IRMv1 penalty on the critic),
``sac_misa`` (shared encoder + MISA auxiliary losses and L1). Generalisation gap =
training return (mean over the two training environments) - held-out return, with the
deterministic policy.

    .venv/bin/python benchmarks/sac_misa.py --quick   # CPU: 3 seeds, short runs
    .venv/bin/python benchmarks/sac_misa.py --full    # GPU: 5 seeds, 100k steps (not run here)
    # the paper's task, on a GPU (not run here; its RESULTS section is sac_misa_<task>):
    .venv/bin/python benchmarks/sac_misa.py --full --env dm_control/cartpole-swingup-v0 \
        --device cuda --noise 0.1

dm_control tasks are state-based here (nothing is rendered); ``MUJOCO_GL`` defaults to
``egl`` so that importing dm_control does not look for a display.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import machine_line, write_section  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from icp_rl.rl.agents import IRMSAC, MISASAC, LinearEncoder  # noqa: E402
from icp_rl.rl.envs import SpuriousCorrelationWrapper  # noqa: E402

TRAIN_FACTORS, TEST_FACTOR = (1.0, 2.0), 3.0
AGENTS = {"sac": SAC, "sac_irm": IRMSAC, "sac_misa": MISASAC}


def make_env(env_id: str, factor: float, slot: int, with_id: bool, noise: float,
             seed: int) -> gym.Env:
    if env_id.startswith("dm_control/"):
        os.environ.setdefault("MUJOCO_GL", "egl")
        try:
            import shimmy  # noqa: F401  (registers the dm_control/* ids with gymnasium)
        except ImportError as exc:
            raise SystemExit(f"--env {env_id} needs shimmy: pip install "
                             "'shimmy[dm-control]'") from exc
    env = gym.make(env_id)
    if isinstance(env.observation_space, gym.spaces.Dict):   # dm_control through shimmy
        env = gym.wrappers.FlattenObservation(env)
    return SpuriousCorrelationWrapper(env, source_dim=-1, factor=factor, include_env_id=with_id,
                                      env_id=slot if with_id else None,
                                      n_env_ids=3 if with_id else None, noise_sd=noise,
                                      seed=seed)


def evaluate(model, env: gym.Env, episodes: int, seed: int) -> float:
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def run_one(agent: str, with_id: bool, seed: int, args) -> dict:
    torch.set_num_threads(1)
    venv = DummyVecEnv([
        (lambda f=f, i=i: make_env(args.env, f, i, with_id, args.noise, 1000 * seed + i))
        for i, f in enumerate(TRAIN_FACTORS)])
    kw = dict(policy_kwargs=dict(net_arch=list(args.hidden),
                                 features_extractor_class=LinearEncoder,
                                 features_extractor_kwargs=dict(features_dim=50)),
              learning_rate=args.lr, batch_size=args.batch, buffer_size=args.steps,
              learning_starts=args.learning_starts, gamma=args.gamma, seed=seed, verbose=0,
              device=args.device)
    if agent == "sac_irm":
        kw["irm_weight"] = args.irm_weight
    if agent == "sac_misa":
        kw.update(aux_hidden=tuple(args.hidden), l1_weight=args.l1, alpha_C=args.alpha_c)
    model = AGENTS[agent]("MlpPolicy", venv, **kw)
    start = time.perf_counter()
    model.learn(args.steps)
    seconds = time.perf_counter() - start
    train = [evaluate(model, make_env(args.env, f, i, with_id, args.noise, 77 + i),
                      args.eval_episodes, 10_000 + seed) for i, f in enumerate(TRAIN_FACTORS)]
    test = evaluate(model, make_env(args.env, TEST_FACTOR, 2, with_id, args.noise, 99),
                    args.eval_episodes, 20_000 + seed)
    return {"agent": agent, "env_id": with_id, "seed": seed, "train_returns": train,
            "train_return": float(np.mean(train)), "test_return": test,
            "gap": float(np.mean(train) - test), "train_seconds": seconds}


def _ms(values: list[float]) -> str:
    v = np.asarray(values)
    se = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return f"{v.mean():.1f} ± {se:.1f}"


def table(rows: list[dict]) -> str:
    out = ["| agent | one-hot id | training return | held-out (3x) return | gap | "
           "seconds per run |", "|---|---|---|---|---|---|"]
    for with_id in (False, True):
        for agent in AGENTS:
            rs = [r for r in rows if r["agent"] == agent and r["env_id"] == with_id]
            if not rs:
                continue
            out.append(f"| {agent} | {'yes' if with_id else 'no'} | "
                       f"{_ms([r['train_return'] for r in rs])} | "
                       f"{_ms([r['test_return'] for r in rs])} | {_ms([r['gap'] for r in rs])} "
                       f"| {np.mean([r['train_seconds'] for r in rs]):.0f} |")
    return "\n".join(out)


def reading(rows: list[dict], env_id: str = "Pendulum-v1") -> str:
    """The comparison the paper makes, computed from the runs: is MISA's gap smaller than
    SAC's by more than two standard errors of the difference?"""
    lines = ["Reading (computed from the runs above):"]
    for with_id in (False, True):
        def gaps(agent: str, with_id: bool = with_id) -> np.ndarray:
            return np.array([r["gap"] for r in rows
                             if r["agent"] == agent and r["env_id"] == with_id])
        base, misa = gaps("sac"), gaps("sac_misa")
        if len(base) < 2 or len(misa) < 2:
            continue
        diff = base.mean() - misa.mean()
        se = np.sqrt(base.var(ddof=1) / len(base) + misa.var(ddof=1) / len(misa))
        learned = np.mean([r["train_return"] for r in rows
                           if r["agent"] == "sac" and r["env_id"] == with_id])
        verdict = ("reproduced (MISA's gap is smaller by more than 2 standard errors)"
                   if diff > 2 * se else "not reproduced at this budget (difference within "
                   "2 standard errors or reversed)")
        lines.append(f"- {'with' if with_id else 'without'} the one-hot id: SAC gap "
                     f"{base.mean():.1f}, MISA gap {misa.mean():.1f}, difference "
                     f"{diff:.1f} ± {se:.1f}: the paper's claim is {verdict}. Plain SAC's "
                     f"mean training return is {learned:.0f}" + (
                         " (Pendulum: about -1200 for a random policy, above -200 when "
                         "solved)." if env_id.startswith("Pendulum") else "."))
    if not env_id.startswith("Pendulum"):
        return "\n".join(lines)
    means = {a: np.mean([r["train_return"] for r in rows if r["agent"] == a])
             for a in AGENTS if any(r["agent"] == a for r in rows)}
    failed = [f"{a} ({m:.0f})" for a, m in means.items() if m < -800]
    if failed:
        lines.append("- Did not learn the training task at this budget (mean training return "
                     f"below -800): {', '.join(failed)}; its gap compares two failures.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CPU configuration (default)")
    ap.add_argument("--full", action="store_true",
                    help="GPU configuration: 5 seeds, 100k steps, batch 1024")
    ap.add_argument("--env", default="Pendulum-v1")
    ap.add_argument("--seeds", type=int)
    ap.add_argument("--steps", type=int, help="environment steps, both training envs counted")
    ap.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    ap.add_argument("--ids", default="both", choices=["both", "yes", "no"])
    ap.add_argument("--noise", type=float, default=0.1,
                    help="sd of the noise on the original dimensions (paper: N(0, 0.01))")
    ap.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--learning-starts", type=int, default=500)
    ap.add_argument("--irm-weight", type=float, default=1e-3)
    ap.add_argument("--l1", type=float, default=1e-5)
    ap.add_argument("--alpha-c", type=float, default=0.1)
    ap.add_argument("--eval-episodes", type=int, default=3)
    ap.add_argument("--device", default="cpu", help="torch device of the agents (cuda on a GPU)")
    ap.add_argument("--json", help="save every run as JSON")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--no-results", action="store_true", help="do not update RESULTS.md")
    ap.add_argument("--from-json", help="render the runs saved by --json (same settings) "
                    "instead of training")
    args = ap.parse_args(argv)
    full = args.full
    args.seeds = args.seeds or (5 if full else 3)
    args.steps = args.steps or (100_000 if full else 8_000)
    args.batch = args.batch or (1024 if full else 256)
    ids = {"both": (False, True), "yes": (True,), "no": (False,)}[args.ids]
    jobs = [(a, i, s) for i in ids for a in args.agents for s in range(args.seeds)]
    rows = []
    start = time.perf_counter()
    if args.from_json:
        rows = json.loads(Path(args.from_json).read_text())
        seconds = sum(r["train_seconds"] for r in rows)
    for agent, with_id, seed in ([] if args.from_json else
                                 tqdm(jobs, disable=args.quiet, desc="sac runs")):
        rows.append(run_one(agent, with_id, seed, args))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))
    if not args.from_json:
        seconds = time.perf_counter() - start
    argv_used = sys.argv[1:] if argv is None else list(argv)
    command = shlex.join(["python", "benchmarks/sac_misa.py"] + argv_used)
    provenance = (" Tables rendered from the runs that `python benchmarks/sac_misa.py "
                  "--quick --json FILE` saved in that file (total = the runs' training "
                  "time).") if args.from_json else ""
    text = "\n".join([
        "## SAC with MISA under spurious correlations (paper Sec. 6.4, reduced)"
        + ("" if args.env == "Pendulum-v1" else f": {args.env}"), "",
        f"Command: `{command}`.{provenance} {machine_line()} {args.env}, {args.steps} "
        f"environment steps per run (both training environments counted, one gradient "
        f"step per vectorised step), batch {args.batch}, lr {args.lr:g}, "
        f"seeds 0..{args.seeds - 1}, "
        f"{args.eval_episodes} deterministic evaluation episodes per environment; "
        f"{seconds / 60:.1f} min in all.", "",
        "Training factors 1x and 2x, held-out 3x; noise sd "
        f"{args.noise:g} on the original dimensions; networks: linear 50-d encoder, hidden "
        f"{args.hidden}; IRM weight {args.irm_weight:g}; MISA L1 {args.l1:g}, "
        f"alpha_C {args.alpha_c:g}. Mean ± standard error over seeds.", "",
        table(rows),
    ])
    text += "\n\n" + reading(rows, args.env)
    print(text)
    if not args.no_results:
        section = "sac_misa" if args.env == "Pendulum-v1" else "sac_misa_" + "".join(
            c if c.isalnum() else "_" for c in args.env.split("/")[-1])
        write_section(section, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
