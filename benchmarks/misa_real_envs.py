"""Causal state selection on real (nonlinear, deterministic) gymnasium environments.

For each task, three training environments differ in the behaviour policy or in a physical
parameter; the observation gets three distractor dimensions:

* ``copy``: an environment-scaled copy ``c_e * x_j`` of a causal dimension, taken from the
  clean state while the original ``x_j`` is observed with noise (sd 5% of its sd), so that
  within one environment the copy predicts better than the original (the paper's spurious
  correlation);
* ``ar``: an irrelevant AR(1) process whose noise sd changes with the environment;
* ``env_id``: the environment's index.

Ground truth (from the environments' equations): every original dimension of Pendulum,
MountainCarContinuous and Acrobot is an ancestor of the reward; no distractor is. The
MuJoCo tasks (``gymnasium[mujoco]``, the ``mujoco`` extra; skipped without it) use
Swimmer-v5: observation = the orientation of the front link, the two joint angles and the
five velocities (x, y of the front tip, three angular); the x, y position is left out and,
by translation invariance, does not enter the step. The reward
``(x_after - x_before) / dt - 1e-4 |a|^2`` is the displacement of the step from the
observed state, so in the transition table (obs, action, reward, next obs) it is a function
of the current observation and the action, and every one of the 8 dimensions enters it
directly (checked on the simulator in
``tests/abstractions/test_misa_real_envs_mujoco.py``): all 8 are ancestors, with very
unequal weight (at a typical state d reward / d vx is about 1, the others 10^-3 to 0.2).
``swimmer-policy``: a travelling-wave gait ``a_i = amp sin(2 pi t / 25 + i pi / 2)`` plus
noise, amp 0.3, 0.6, 1.0 (the mechanisms are invariant); ``swimmer-density``: the gait
with amp 0.8 in fluids of density 2000, 4000, 8000 (``env.unwrapped.model.opt.density``;
every velocity's mechanism changes). Symmetric random policies leave the conditional
means unchanged between environments, and the prediction-gain test then accepts the
empty set for every target; the gait shifts them. With 8 + 2 searched candidates a full
nonlinear search is 2^10 sets per target, so the nonlinear methods preselect 4 variables
per target by random-forest importance (``Task.preselect``, ``--preselect``).
Methods: ``nonlinear`` is ``select_causal_state(model="nonlinear")``: nonlinear ICP per
target with the prediction-gain invariance test (calibrated against the regressor's
cross-validated error) and ``on_rejected="significant"``; ``nonlinear-residual`` the same
with R's residual-distribution test; ``linear`` the linear model. Over seeds it reports:
causal dimensions recovered, distractors included, how many targets had every set
rejected, unresolved targets, whether the final model-irrelevance check rejected, and the
time of ``select_causal_state`` (collection excluded).

Run::

    nice -n 10 python benchmarks/misa_real_envs.py --quick      # about a minute
    nice -n 10 python benchmarks/misa_real_envs.py              # 5 seeds, 10^4 transitions
    nice -n 10 python benchmarks/misa_real_envs.py --tasks swimmer-policy swimmer-density

The default run includes the MuJoCo tasks when ``mujoco`` is installed. The numbers go
to ``benchmarks/RESULTS.md`` by hand with the command line.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import icp_rl
from icp_rl.rl import TransitionTable, collect_transitions

try:
    import mujoco  # noqa: F401  (the MuJoCo tasks need gymnasium[mujoco])
    HAS_MUJOCO = True
except ImportError:
    HAS_MUJOCO = False

DISTRACTORS = ("copy", "ar", "env_id")


@dataclass(frozen=True)
class Task:
    """One benchmark task. ``environments``: label -> ``{"policy": (kind, kwargs)}`` with
    optional ``"make"`` (keyword arguments of ``gym.make``) and ``"physics"`` (attributes
    of the MuJoCo model, see ``set_physics``). ``preselect``: the nonlinear methods
    preselect this many variables per target by random-forest importance (None: all)."""

    name: str
    env_id: str
    state_names: tuple[str, ...]
    copy_of: int                       # which dimension the spurious copy copies
    environments: dict[str, dict[str, Any]]
    preselect: int | None = None

    @property
    def causal(self) -> tuple[str, ...]:
        """The ground truth: the ancestors of the reward among the observed dimensions,
        every one of them in these tasks (module docstring)."""
        return self.state_names


def _policy(kind: str, space: gym.Space, rng: np.random.Generator, **kw) -> Callable:
    if kind == "random":
        scale = kw.get("scale", 1.0)
        if isinstance(space, gym.spaces.Discrete):
            probs = np.asarray(kw.get("probs", np.full(space.n, 1.0 / space.n)))
            return lambda obs: int(rng.choice(space.n, p=probs))
        low, high = space.low, space.high
        return lambda obs: np.clip(scale * rng.uniform(low, high), low, high).astype(
            space.dtype)
    if kind == "pump":   # MountainCar: push with the velocity, with noise
        gain, noise = kw["gain"], kw["noise"]
        return lambda obs: np.clip([gain * np.sign(obs[1]) + noise * rng.normal()],
                                   -1.0, 1.0).astype(np.float32)
    if kind == "gait":   # Swimmer: travelling wave a_i = amp sin(2 pi t / period + i lag)
        amp, noise, period = kw["amp"], kw.get("noise", 0.2), kw.get("period", 25)
        step = iter(range(10**9))
        lag = np.array([0.0, 0.5 * np.pi])

        def gait(obs):
            phase = 2 * np.pi * next(step) / period + lag
            return np.clip(amp * np.sin(phase) + noise * rng.normal(size=2), -1.0,
                           1.0).astype(np.float32)
        return gait
    raise ValueError(kind)


TASKS = {
    "pendulum-policy": Task(
        "pendulum-policy", "Pendulum-v1", ("cos_theta", "sin_theta", "theta_dot"), 2,
        {"torque x0.3": {"policy": ("random", {"scale": 0.3})},
         "torque x0.6": {"policy": ("random", {"scale": 0.6})},
         "torque x1.0": {"policy": ("random", {"scale": 1.0})}}),
    "pendulum-gravity": Task(
        "pendulum-gravity", "Pendulum-v1", ("cos_theta", "sin_theta", "theta_dot"), 2,
        {"g=8": {"make": {"g": 8.0}, "policy": ("random", {})},
         "g=10": {"make": {"g": 10.0}, "policy": ("random", {})},
         "g=12": {"make": {"g": 12.0}, "policy": ("random", {})}}),
    "mountaincar-policy": Task(
        "mountaincar-policy", "MountainCarContinuous-v0", ("position", "velocity"), 1,
        {"pump 0.5": {"policy": ("pump", {"gain": 0.5, "noise": 0.5})},
         "pump 0.8": {"policy": ("pump", {"gain": 0.8, "noise": 0.3})},
         "pump 1.0": {"policy": ("pump", {"gain": 1.0, "noise": 0.1})}}),
    "acrobot-policy": Task(
        "acrobot-policy", "Acrobot-v1",
        ("cos_t1", "sin_t1", "cos_t2", "sin_t2", "t1_dot", "t2_dot"), 4,
        {"uniform": {"policy": ("random", {})},
         "left-heavy": {"policy": ("random", {"probs": [0.6, 0.2, 0.2]})},
         "right-heavy": {"policy": ("random", {"probs": [0.2, 0.2, 0.6]})}}),
    # MuJoCo (gymnasium[mujoco]): a planar three-link swimmer in a viscous fluid.
    # Observation qpos[2:] (orientation of the front link, the two joint angles; the x, y
    # position of the front tip is left out) and qvel (x, y velocity of the tip, angular
    # velocities). Reward (x_after - x_before) / dt - 1e-4 |a|^2: the step's forward
    # displacement, a function of the observed state and the action.
    "swimmer-policy": Task(
        "swimmer-policy", "Swimmer-v5",
        ("tip_angle", "joint1", "joint2", "vx", "vy", "tip_angvel", "joint1_vel",
         "joint2_vel"), 3,
        {f"gait {amp}": {"policy": ("gait", {"amp": amp})} for amp in (0.3, 0.6, 1.0)},
        preselect=4),
    "swimmer-density": Task(
        "swimmer-density", "Swimmer-v5",
        ("tip_angle", "joint1", "joint2", "vx", "vy", "tip_angvel", "joint1_vel",
         "joint2_vel"), 3,
        {f"density={rho}": {"physics": {"density": rho}, "policy": ("gait", {"amp": 0.8})}
         for rho in (2000, 4000, 8000)}, preselect=4),
}

#: Tasks that need ``gymnasium[mujoco]`` (the ``mujoco`` extra).
MUJOCO_TASKS = ("swimmer-policy", "swimmer-density")


def set_physics(env: gym.Env, physics: dict[str, Any]) -> None:
    """Set physical parameters on ``env.unwrapped.model`` (a ``mujoco.MjModel``), which
    resets keep (they reset ``MjData`` only): ``"density"`` (kg/m^3) sets the fluid
    density ``model.opt.density``, ``"gravity"`` (m/s^2, downward) sets
    ``model.opt.gravity[2] = -g``."""
    unknown = set(physics) - {"density", "gravity"}
    if unknown:
        raise ValueError(f"unknown physics settings {sorted(unknown)}; valid: "
                         "['density', 'gravity']")
    if not physics:
        return   # nothing to set (and a classic-control env has no MuJoCo model)
    model = env.unwrapped.model
    if "density" in physics:
        model.opt.density = float(physics["density"])
    if "gravity" in physics:
        model.opt.gravity[2] = -float(physics["gravity"])


def with_distractors(table: TransitionTable, index: int, task: Task,
                     rng: np.random.Generator) -> TransitionTable:
    """Append copy, ar and env_id; add observation noise to the copied dimension."""
    j = task.copy_of
    factor = (0.5, 1.0, 2.0)[index]
    obs, nxt = table.observations.copy(), table.next_observations.copy()
    sd = 0.05 * obs[:, j].std()
    copy, copy_next = factor * obs[:, j], factor * nxt[:, j]
    obs[:, j] += sd * rng.normal(size=len(obs))
    nxt[:, j] += sd * rng.normal(size=len(nxt))
    n = len(obs)
    ar = np.empty(n + 1)
    ar[0] = rng.normal()
    for t in range(n):
        ar[t + 1] = 0.9 * ar[t] + (0.5 + 0.5 * index) * rng.normal()
    env_id = np.full(n, float(index))
    return TransitionTable(
        np.column_stack([obs, copy, ar[:-1], env_id]), table.actions, table.rewards,
        np.column_stack([nxt, copy_next, ar[1:], env_id]), table.environment, table.episode,
        table.terminated, table.truncated, task.state_names + DISTRACTORS, table.action_names,
        table.accounting)


def collect(task: Task, n_per_env: int, seed: int) -> list[TransitionTable]:
    rng = np.random.default_rng(seed)
    tables = []
    for i, (label, spec) in enumerate(task.environments.items()):
        env = gym.make(task.env_id, **spec.get("make", {}))
        set_physics(env, spec.get("physics", {}))
        kind, kw = spec["policy"]
        policy = _policy(kind, env.action_space, rng, **kw)
        table = collect_transitions(env, policy, n_per_env, seed=seed * 10 + i,
                                    environment=label, state_names=task.state_names)
        tables.append(with_distractors(table, i, task, rng))
        env.close()
    return tables


def run(task: Task, n_per_env: int, seed: int, method: str,
        preselect: int | None = None) -> dict[str, Any]:
    """``method``: "nonlinear" (prediction-gain test), "nonlinear-residual" (R's residual
    distribution test) or "linear". ``preselect`` overrides ``task.preselect`` (0: none)."""
    tables = collect(task, n_per_env, seed)
    model, _, variant = method.partition("-")
    test = {"residual": "residual_distribution", "": None}[variant]
    k = task.preselect if preselect is None else (preselect or None)
    options = {} if model == "linear" or k is None else {
        "preselection": "random_forest", "max_preselected": k}
    start = time.perf_counter()
    result = icp_rl.select_causal_state(tables, model=model, test=test, progress=False,
                                        seed=seed, **options)
    seconds = time.perf_counter() - start
    chosen = set(result.state_names)
    rejected_models = sum(bool(getattr(r, "model_rejected", False))
                          for r in result.per_target.values())
    return {
        "task": task.name, "model": method, "seed": seed, "preselect": options.get(
            "max_preselected"),
        "targets_rejected": rejected_models, "targets": len(result.per_target),
        "n_transitions": result.n_transitions,
        "causal_recovered": len(chosen & set(task.causal)),
        "causal_total": len(task.causal),
        "distractors_included": sorted(chosen & set(DISTRACTORS)),
        "unresolved": list(result.unresolved),
        "check_rejected": None if result.model_irrelevance is None
        else bool(result.model_irrelevance.rejected),
        "state": sorted(chosen), "seconds": seconds,
        "forward": sorted(f"{u} -> {v}" for u, v, s in result.graph.edges(data="source")
                          if s == "forward"),
    }


def linear_presets(seeds: int) -> None:
    """The paper-faithful and the authors' (violating) linear presets, linear model."""
    from icp_rl.rl.envs import paper_faithful_linear_family, paper_linear_family

    print("\n| linear preset | seeds | state {x1, x2} | complete | unresolved x1 "
          "| check rejected | seconds per run |")
    print("|---|---|---|---|---|---|---|")
    for family in (paper_faithful_linear_family, paper_linear_family):
        exact = complete = x1 = rejected = 0
        start = time.perf_counter()
        for seed in range(seeds):
            buffers = {label: collect_transitions(env, None, 2000, seed=100 * seed + i,
                                                  environment=label)
                       for i, (label, env) in enumerate(family().items())}
            r = icp_rl.select_causal_state(buffers, progress=False)
            exact += r.state_names == ("x1", "x2")
            complete += r.complete
            x1 += "x1" in r.unresolved
            rejected += bool(r.model_irrelevance.rejected)
        secs = (time.perf_counter() - start) / seeds
        print(f"| {family.__name__} | {seeds} | {exact} | {complete} | {x1} | {rejected} "
              f"| {secs:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="1 seed, 1000 transitions per environment, Pendulum (policy) "
                             "and MountainCar, methods nonlinear and linear")
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--n", type=int, default=None, help="transitions per environment")
    parser.add_argument("--tasks", nargs="+", default=None, choices=sorted(TASKS))
    parser.add_argument("--methods", nargs="+", default=None,
                        choices=["nonlinear", "nonlinear-residual", "linear"],
                        help="default: nonlinear, nonlinear-residual and linear")
    parser.add_argument("--preselect", type=int, default=None, metavar="K",
                        help="nonlinear: random-forest preselection of K variables per "
                             "target (0: none; default: the task's, 4 for the MuJoCo tasks)")
    parser.add_argument("--json", help="save every run")
    parser.add_argument("--presets", type=int, default=0, metavar="SEEDS",
                        help="also run the two linear presets over SEEDS seeds")
    args = parser.parse_args()
    seeds = args.seeds or (1 if args.quick else 5)
    n = args.n or (1000 if args.quick else 3334)
    names = args.tasks or (["pendulum-policy", "mountaincar-policy"] if args.quick
                           else [t for t in TASKS if t not in MUJOCO_TASKS or HAS_MUJOCO])
    models = args.methods or (["nonlinear", "linear"] if args.quick
                              else ["nonlinear", "nonlinear-residual", "linear"])
    rows = []
    for name in names:
        for model in models:
            for seed in range(seeds):
                row = run(TASKS[name], n, seed, model, args.preselect)
                rows.append(row)
                print(json.dumps(row), flush=True)
    print("\n| task | method | transitions | causal dims recovered | distractors included "
          "| targets with invariant model rejected | unresolved targets | check rejected "
          "| seconds |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        for model in models:
            rs = [r for r in rows if r["task"] == name and r["model"] == model]
            rec = np.mean([r["causal_recovered"] / r["causal_total"] for r in rs])
            dis = sum(len(r["distractors_included"]) for r in rs)
            which = sorted({d for r in rs for d in r["distractors_included"]})
            unres = np.mean([len(r["unresolved"]) for r in rs])
            rej = sum(bool(r["check_rejected"]) for r in rs)
            secs = np.mean([r["seconds"] for r in rs])
            mrej = sum(r["targets_rejected"] for r in rs)
            tot = sum(r["targets"] for r in rs)
            print(f"| {name} | {model} | {rs[0]['n_transitions']} | {rec:.0%} "
                  f"| {dis} in {len(rs)} runs {' '.join(which)} | {mrej}/{tot} "
                  f"| {unres:.1f} | {rej}/{len(rs)} | {secs:.0f} |")
    if args.presets:
        linear_presets(args.presets)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
