"""The SB3 adapter against the real stable_baselines3.ReplayBuffer (needs torch + SB3)."""

from __future__ import annotations

import numpy as np
import pytest

sb3_buffers = pytest.importorskip("stable_baselines3.common.buffers")
gym = pytest.importorskip("gymnasium")

from icp_rl.rl.adapters import from_sb3_replay_buffer  # noqa: E402


@pytest.mark.parametrize("optimize", [False, True])
@pytest.mark.parametrize("n_steps", [7, 16, 23])
def test_real_replay_buffer_round_trip(optimize, n_steps):
    """Fill a real buffer (2 parallel copies) from a known trajectory and read it back."""
    n_envs, size = 2, 16
    obs_space = gym.spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
    act_space = gym.spaces.Box(-1, 1, shape=(1,), dtype=np.float32)
    buf = sb3_buffers.ReplayBuffer(size, obs_space, act_space, device="cpu", n_envs=n_envs,
                                   optimize_memory_usage=optimize and True,
                                   handle_timeout_termination=not optimize)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n_envs, 3)).astype(np.float32)
    truth = []  # (copy, obs, next_obs, reward, done)
    for t in range(n_steps):
        act = rng.uniform(-1, 1, size=(n_envs, 1)).astype(np.float32)
        nxt = (obs + act).astype(np.float32)
        rew = nxt[:, 0].astype(np.float32)
        done = np.array([t % 5 == 4, False])
        infos = [{"TimeLimit.truncated": False} for _ in range(n_envs)]
        buf.add(obs, nxt, act, rew, done, infos)
        for e in range(n_envs):
            truth.append((e, obs[e].copy(), nxt[e].copy(), float(rew[e]), bool(done[e])))
        obs = np.where(done[:, None], rng.normal(size=(n_envs, 3)), nxt).astype(np.float32)
    table = from_sb3_replay_buffer(buf, environment="train")
    acc = dict(table.accounting)
    assert acc["read"] == acc["kept"] + sum(v for k, v in acc.items()
                                             if k.startswith("dropped_"))
    assert set(table.environment) == {"train"}
    # Every kept transition is a real one, with the right successor and reward.
    real = {(tuple(np.round(o, 5)), tuple(np.round(n, 5)), round(r, 5))
            for _, o, n, r, _ in truth}
    assert acc["kept"] >= acc["read"] - 2 * n_envs * (1 + n_steps // 5)
    for o, n, r in zip(table.observations, table.next_observations, table.rewards):
        assert (tuple(np.round(o.astype(np.float32), 5)), tuple(np.round(
            n.astype(np.float32), 5)), round(float(np.float32(r)), 5)) in real
    rows = size // n_envs  # SB3 splits buffer_size over the parallel copies
    expected_read = min(n_steps, rows) * n_envs
    assert acc["read"] == expected_read
