"""The MuJoCo task of benchmarks/misa_real_envs.py: its table, its physics settings, and
the ground truth it scores against (checked on the simulator itself)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
gym = pytest.importorskip("gymnasium")

import icp_rl  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "misa_real_envs.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("misa_real_envs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module          # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


@pytest.mark.parametrize("name", ["swimmer-policy", "swimmer-density"])
def test_table_has_the_observation_and_the_distractors(bench, name):
    task = bench.TASKS[name]
    tables = bench.collect(task, 40, seed=0)
    assert [t.environment[0] for t in tables] == list(task.environments)
    for i, t in enumerate(tables):
        assert t.state_names == task.state_names + bench.DISTRACTORS
        assert t.observations.shape == (40, 8 + 3) and t.action_dim == 2
        assert np.all(t.observations[:, -1] == i)             # env_id
        assert np.all(t.next_observations[:, -1] == i)
        # the copy is c_e times vx, vx itself observed with 5% noise
        ratio = t.observations[:, 8] / t.observations[:, task.copy_of]
        assert np.median(ratio) == pytest.approx((0.5, 1.0, 2.0)[i], rel=0.05)


def test_physics_settings_survive_resets(bench):
    env = gym.make("Swimmer-v5")
    bench.set_physics(env, {"density": 2000})
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())
    env.reset()
    assert env.unwrapped.model.opt.density == 2000
    with pytest.raises(ValueError, match="unknown physics settings"):
        bench.set_physics(env, {"viscosity": 1.0})
    env.close()


def test_ground_truth_every_observed_dimension_is_a_parent_of_the_reward(bench):
    """Swimmer-v5 from its equations, checked on the simulator: (observation, action) fixes
    the step (the unobserved x, y position does not matter: translation invariance), and
    every observed dimension changes the step's reward, so all are ancestors."""
    task = bench.TASKS["swimmer-policy"]
    assert task.causal == task.state_names and len(task.causal) == 8
    env = gym.make("Swimmer-v5")
    env.reset(seed=0)
    env.action_space.seed(0)   # the 30 random steps, hence the state, are fixed
    sim = env.unwrapped
    for _ in range(30):
        env.step(env.action_space.sample())
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    obs, action = np.concatenate([qpos[2:], qvel]), np.array([0.3, -0.5])

    def step_from(o, xy=(5.0, -2.0)):
        sim.set_state(np.concatenate([xy, o[:3]]), o[3:].copy())
        nxt, reward, *_ = sim.step(action)
        return nxt, reward

    nxt0, r0 = step_from(obs)
    nxt1, r1 = step_from(obs, xy=qpos[:2])
    np.testing.assert_allclose(nxt0, nxt1, atol=1e-9)
    assert r0 == pytest.approx(r1, abs=1e-9)
    for j in range(8):
        moved = obs.copy()
        moved[j] += 1e-3
        assert abs(step_from(moved)[1] - r0) > 1e-7, task.state_names[j]
    env.close()


def test_run_scores_against_the_ground_truth_with_the_task_preselection(bench, monkeypatch):
    """run() counts recovered dimensions in task.causal and distractors among DISTRACTORS,
    and passes the task's random-forest preselection to the nonlinear model."""
    task = bench.TASKS["swimmer-policy"]
    real = icp_rl.select_causal_state
    seen = {}

    def spy(tables, **kw):
        seen.update(kw)
        return real(tables, model="linear", progress=False, check=False)

    monkeypatch.setattr(icp_rl, "select_causal_state", spy)
    row = bench.run(task, 200, 0, "nonlinear")
    assert seen["preselection"] == "random_forest"
    assert seen["max_preselected"] == task.preselect == 4
    chosen = set(row["state"])
    assert row["causal_total"] == 8
    assert row["causal_recovered"] == len(chosen & set(task.causal))
    assert row["distractors_included"] == sorted(chosen & set(bench.DISTRACTORS))
    seen.clear()
    bench.run(task, 200, 0, "linear")
    assert seen["model"] == "linear" and "preselection" not in seen
