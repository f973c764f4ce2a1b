"""Adapters for SB3, Tianshou, TorchRL and Minari layouts (stand-ins of the real buffers)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from adapter_fakes import (
    FakeSB3Buffer,
    FakeTensor,
    FakeTensorDict,
    FakeTianshouBuffer,
    FakeTorchRLBuffer,
    check_accounting,
    check_chained,
    check_contiguous_episodes,
    expected_stream,
    fill_sb3,
    fill_tianshou,
    minari_episode,
    simulate,
    torchrl_arrays,
)

from icp_rl.rl.adapters import (
    from_minari,
    from_sb3_replay_buffer,
    from_tianshou,
    from_torchrl,
)


@pytest.mark.parametrize("optimize", [False, True])
@pytest.mark.parametrize("n_steps", [5, 8, 13, 23])  # not full, exactly full, wrapped
def test_sb3_replay_buffer_matches_ground_truth(optimize, n_steps):
    size, n_envs = 8, 2
    buf = FakeSB3Buffer(size, n_envs, 3, optimize_memory_usage=optimize)
    steps = simulate(n_envs, n_steps)
    fill_sb3(buf, steps)
    t = from_sb3_replay_buffer(buf, environment="train")
    acc = check_accounting(t)
    assert acc["read"] == min(n_steps, size) * n_envs
    if not optimize:
        assert acc == {"read": acc["read"], "kept": acc["read"]}
    expected = [r for e in range(n_envs) for r in expected_stream(steps, e, size, optimize)]
    assert len(t) == len(expected)
    exp = [np.array([r[i] for r in expected]) for i in range(6)]
    np.testing.assert_array_equal(t.observations, exp[0])
    np.testing.assert_array_equal(t.next_observations, exp[1])
    np.testing.assert_array_equal(t.actions[:, 0], exp[2])
    np.testing.assert_array_equal(t.rewards, exp[3])
    if not optimize:  # with optimize_memory_usage SB3 stores no timeouts
        np.testing.assert_array_equal(t.terminated, exp[4])
        np.testing.assert_array_equal(t.truncated, exp[5])
    else:
        np.testing.assert_array_equal(t.terminated, exp[4] | exp[5])
    assert set(t.environment.tolist()) == {"train"}
    # the two copies never share an episode id, and each episode is one (env, ep) run
    copy = t.observations[:, 0]
    assert not set(t.episode[copy == 0]) & set(t.episode[copy == 1])
    for ep in np.unique(t.episode):
        assert len(set(map(tuple, t.observations[t.episode == ep][:, :2]))) == 1
    check_chained(t)
    check_contiguous_episodes(t)



def test_sb3_optimize_memory_keeps_newest_done_row():
    buf = FakeSB3Buffer(6, 1, 3, optimize_memory_usage=True)
    steps = simulate(1, 3)  # the third step ends episode 0 (terminated)
    fill_sb3(buf, steps)
    t = from_sb3_replay_buffer(buf, environment="e")
    assert check_accounting(t) == {"read": 3, "kept": 3, "dropped_overwritten": 0,
                                   "dropped_no_successor": 0}
    np.testing.assert_array_equal(t.next_observations[-1], [0, 0, 3])
    assert t.terminated.tolist() == [False, False, True]



def test_sb3_bad_input():
    buf = FakeSB3Buffer(4, 1, 3)
    fill_sb3(buf, simulate(1, 2))
    with pytest.raises(TypeError, match=r"no attribute\(s\) \['dones'\]"):
        from_sb3_replay_buffer(SimpleNamespace(observations=1, actions=1, rewards=1, pos=0,
                                               full=False), environment="e")
    buf.pos = 7
    with pytest.raises(ValueError, match="buffer.pos must be an integer"):
        from_sb3_replay_buffer(buf, environment="e")
    buf.pos = 2
    with pytest.raises(TypeError, match="environment must be one label"):
        from_sb3_replay_buffer(buf, environment=["a", "b"])
    buf.rewards = np.zeros((3, 1))
    with pytest.raises(ValueError, match="buffer.rewards has shape"):
        from_sb3_replay_buffer(buf, environment="e")
    buf = FakeSB3Buffer(4, 1, 3)
    buf.observations = {"image": np.zeros((4, 1, 2))}
    with pytest.raises(TypeError, match="DictReplayBuffer"):
        from_sb3_replay_buffer(buf, environment="e")
    buf = FakeSB3Buffer(4, 1, 3)
    fill_sb3(buf, simulate(1, 2))
    buf.next_observations[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match="buffer.next_observations contains 1 NaN"):
        from_sb3_replay_buffer(buf, environment="e")



@pytest.mark.parametrize("optimize", [False, True])
def test_sb3_states_sb3_never_reaches_are_refused(optimize):
    """pos=buffer_size with full=False would pair the newest row with row 0 (3 -> 0)."""
    buf = FakeSB3Buffer(4, 1, 3, optimize_memory_usage=optimize)
    fill_sb3(buf, simulate(1, 3))
    assert (buf.pos, buf.full) == (3, False)
    good = from_sb3_replay_buffer(buf, environment="e")
    buf.pos = 4
    with pytest.raises(ValueError, match="pos=0 and full=True"):
        from_sb3_replay_buffer(buf, environment="e")
    buf.pos, buf.full = 0, "False"
    with pytest.raises(TypeError, match="buffer.full must be a bool"):
        from_sb3_replay_buffer(buf, environment="e")
    assert len(good) == 3 and good.accounting["read"] == 3


@pytest.mark.parametrize("ignore_obs_next", [False, True])
@pytest.mark.parametrize("n_steps", [4, 7, 11])
def test_tianshou_ring_order(ignore_obs_next, n_steps):
    buf = FakeTianshouBuffer(7, ignore_obs_next=ignore_obs_next)
    steps = simulate(1, n_steps)
    fill_tianshou(buf, steps)
    t = from_tianshou(buf, environment="e")
    acc = check_accounting(t)
    rows = [(s[0][0], s[1][0], s[4][0] | s[5][0]) for s in steps][-7:]
    if ignore_obs_next:  # drop rows that end an episode, and the newest row
        rows = [r for i, r in enumerate(rows) if not r[2] and i < len(rows) - 1]
    assert acc["read"] == min(n_steps, 7) and len(t) == len(rows)
    np.testing.assert_array_equal(t.observations, [r[0] for r in rows])
    np.testing.assert_array_equal(t.next_observations, [r[1] for r in rows])
    assert t.action_dim == int(t.actions.shape[1]) and np.all(t.actions.sum(axis=1) == 1)
    check_chained(t)
    check_contiguous_episodes(t)



def test_tianshou_vector_buffer_and_old_done_only():
    subs = [FakeTianshouBuffer(5, old_done_only=True) for _ in range(2)]
    steps = simulate(2, 8)
    for e, sub in enumerate(subs):
        fill_tianshou(sub, steps, e)
    vec = SimpleNamespace(buffers=subs)
    t = from_tianshou(vec, environment="e")
    assert check_accounting(t) == {"read": 10, "kept": 10, "dropped_no_successor": 0}
    np.testing.assert_array_equal(t.observations[:5, 0], 0)
    np.testing.assert_array_equal(t.observations[5:, 0], 1)
    assert not set(t.episode[:5]) & set(t.episode[5:])
    assert not t.truncated.any()  # old buffers: done counts as terminated
    assert t.terminated.sum() == sum(bool(s[4][e] | s[5][e]) for s in steps[-5:]
                                     for e in range(2))



@pytest.mark.parametrize("ignore_obs_next", [False, True])
def test_tianshou_not_full_with_a_moved_index_is_refused(ignore_obs_next):
    """len < maxsize means rows 0..len-1 in order (_index == len); another _index would make
    the ring join the newest row to the oldest."""
    buf = FakeTianshouBuffer(6, ignore_obs_next=ignore_obs_next)
    fill_tianshou(buf, simulate(1, 4))
    assert len(from_tianshou(buf, environment="e")) > 0  # the valid state reads
    buf._index = 2
    with pytest.raises(ValueError, match="not full"):
        from_tianshou(buf, environment="e")


def test_tianshou_bad_input():
    with pytest.raises(ValueError, match="buffer is empty"):
        from_tianshou(FakeTianshouBuffer(4), environment="e")
    with pytest.raises(TypeError, match="must be a Tianshou ReplayBuffer"):
        from_tianshou(object(), environment="e")
    buf = FakeTianshouBuffer(4)
    fill_tianshou(buf, simulate(1, 2))
    buf._index = 9
    with pytest.raises(ValueError, match=r"buffer._index must be an integer in 0..2"):
        from_tianshou(buf, environment="e")
    buf._index = 2
    buf.obs = {"a": np.zeros(4)}
    with pytest.raises(TypeError, match="dict observations"):
        from_tianshou(buf, environment="e")



def test_torchrl_nested_mapping_and_tensors():
    obs, nxt, act, rew, term, trunc = (a[0] for a in torchrl_arrays(1, 9))
    td = {"observation": FakeTensor(obs), "action": FakeTensor(act[:, None]),
          "next": {"observation": FakeTensor(nxt), "reward": FakeTensor(rew[:, None]),
                   "done": FakeTensor((term | trunc)[:, None]),
                   "terminated": FakeTensor(term[:, None]),
                   "truncated": FakeTensor(trunc[:, None])}}
    t = from_torchrl(td, environment="e", discrete_actions=False)
    assert check_accounting(t) == {"read": 9, "kept": 9}
    np.testing.assert_array_equal(t.observations, obs)
    np.testing.assert_array_equal(t.next_observations, nxt)
    np.testing.assert_array_equal(t.terminated, term)
    np.testing.assert_array_equal(t.truncated, trunc)
    check_chained(t)



def test_torchrl_batched_copies_with_traj_ids():
    obs, nxt, act, rew, term, trunc = torchrl_arrays(2, 7)
    done = (term | trunc)[..., None]
    ep = np.zeros((2, 7), dtype=np.int64)
    for e in range(2):
        ep[e] = 100 * e + np.r_[0, np.cumsum(done[e, :-1, 0])]
    td = FakeTensorDict({
        "observation": obs, "action": act.astype(np.int64) % 3,
        ("next", "observation"): nxt, ("next", "reward"): rew[..., None],
        ("next", "done"): done, ("next", "terminated"): term[..., None],
        ("collector", "traj_ids"): ep,
    }, batch_size=(2, 7))
    t = from_torchrl(td, environment="e")
    assert check_accounting(t) == {"read": 14, "kept": 14}
    assert t.action_dim == 3  # categorical actions one-hot encoded
    np.testing.assert_array_equal(t.observations, obs.reshape(14, 3))
    np.testing.assert_array_equal(t.episode, ep.reshape(-1))
    np.testing.assert_array_equal(t.truncated, (done[..., 0] & ~term).reshape(-1))
    check_chained(t)
    # time first instead: same content
    td_t = FakeTensorDict({k: np.swapaxes(v, 0, 1) for k, v in td.items()}, (7, 2))
    t2 = from_torchrl(td_t, environment="e", time_dim=0)
    np.testing.assert_array_equal(t2.observations, t.observations)



@pytest.mark.parametrize("n_steps", [5, 10, 17])
def test_torchrl_replay_buffer_ring_order(n_steps):
    obs, nxt, act, rew, term, trunc = (a[0] for a in torchrl_arrays(1, n_steps))
    rb = FakeTorchRLBuffer(10)
    for chunk in np.array_split(np.arange(n_steps), 3):
        rb.extend({"observation": obs[chunk], "action": act[chunk, None],
                   ("next", "observation"): nxt[chunk], ("next", "reward"): rew[chunk, None],
                   ("next", "terminated"): term[chunk, None],
                   ("next", "truncated"): trunc[chunk, None]})
    t = from_torchrl(rb, environment="e")
    last = slice(max(0, n_steps - 10), n_steps)
    assert check_accounting(t) == {"read": min(n_steps, 10), "kept": min(n_steps, 10)}
    np.testing.assert_array_equal(t.observations, obs[last])
    np.testing.assert_array_equal(t.next_observations, nxt[last])
    np.testing.assert_array_equal(t.truncated, trunc[last])
    check_chained(t)



def test_torchrl_tensor_storage_directly():
    obs, nxt, act, rew, term, trunc = (a[0] for a in torchrl_arrays(1, 6))
    rb = FakeTorchRLBuffer(6)
    rb.extend({"observation": obs, "action": act[:, None], ("next", "observation"): nxt,
               ("next", "reward"): rew[:, None], ("next", "done"): (term | trunc)[:, None]})
    t = from_torchrl(rb._storage, environment="e")  # a storage has no writer: row order
    np.testing.assert_array_equal(t.observations, obs)
    np.testing.assert_array_equal(t.terminated, term | trunc)



def test_torchrl_bad_input():
    with pytest.raises(ValueError, match=r"no key \('next', 'reward'\)"):
        from_torchrl({"observation": np.zeros((2, 1)), ("next", "observation"): np.zeros(
            (2, 1)), "action": np.zeros((2, 1))}, environment="e")
    with pytest.raises(TypeError, match="tensordict_or_buffer must be a TensorDict"):
        from_torchrl({"obs": 1}, environment="e")
    rb = FakeTorchRLBuffer(4)
    rb._storage._storage = [1, 2]
    with pytest.raises(TypeError, match="ListStorage"):
        from_torchrl(rb, environment="e")
    with pytest.raises(ValueError, match="batch shape"):
        from_torchrl({"observation": np.zeros((3, 1)), "action": np.zeros((2, 1)),
                      ("next", "observation"): np.zeros((3, 1)),
                      ("next", "reward"): np.zeros((3, 1))}, environment="e")



def test_minari_bad_input():
    with pytest.raises(ValueError, match="episode 0 has 4 observations for 4 rewards"):
        ep = minari_episode(0, 4)
        ep.observations = ep.observations[:4]
        from_minari([ep], environment="e")
    with pytest.raises(ValueError, match="episode id 3 occurs twice"):
        from_minari([minari_episode(3, 2), minari_episode(3, 2)], environment="e")
    with pytest.raises(TypeError, match="dataset_or_episodes must be a MinariDataset"):
        from_minari(5, environment="e")
    with pytest.raises(TypeError, match=r"episode 0 has no attribute\(s\)"):
        from_minari([SimpleNamespace(observations=1)], environment="e")
    with pytest.raises(ValueError, match="holds no episodes"):
        from_minari([], environment="e")



def test_d3rlpy_mdp_dataset():
    """A d3rlpy MDPDataset (a faithful stand-in: d3rlpy would downgrade gymnasium here)."""
    from adapter_fakes import FakeMDPDataset

    from icp_rl.rl import as_transition_table, from_d3rlpy

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(9, 2))
    actions = np.array([0, 2, 1, 1, 0, 2, 2, 1, 0])
    rewards = np.arange(9.0)
    terminals = np.array([0, 0, 1, 0, 0, 0, 0, 0, 0])
    timeouts = np.array([0, 0, 0, 0, 0, 1, 0, 0, 0])   # rows 6..8 end no episode
    data = FakeMDPDataset(obs, actions, rewards, terminals, timeouts, action_size=4)
    t = from_d3rlpy(data, environment="expert")
    assert dict(t.accounting) == {"read": 6, "kept": 4, "dropped_no_successor": 2}
    np.testing.assert_array_equal(t.observations, obs[[0, 1, 3, 4]])
    np.testing.assert_array_equal(t.next_observations, obs[[1, 2, 4, 5]])
    np.testing.assert_array_equal(t.rewards, rewards[[0, 1, 3, 4]])
    np.testing.assert_array_equal(t.actions, np.eye(4)[actions[[0, 1, 3, 4]]])  # action_size
    assert t.episode.tolist() == [0, 0, 1, 1] and not t.terminated.any()
    check_chained(t)
    assert as_transition_table(data, environment="expert").accounting == t.accounting
    cont = FakeMDPDataset(obs, rng.normal(size=(9, 3)), rewards, terminals, timeouts)
    assert from_d3rlpy(cont, environment="e").action_dim == 3
    tuple_obs = FakeMDPDataset(obs, actions, rewards, terminals, timeouts)
    tuple_obs.episodes[0].observations = [obs[:3], obs[:3]]
    with pytest.raises(TypeError, match="tuple"):
        from_d3rlpy(tuple_obs, environment="e")
    bad = FakeMDPDataset(obs, actions, rewards, terminals, timeouts)
    bad.episodes[1].rewards = bad.episodes[1].rewards[:2]
    with pytest.raises(ValueError, match="episode 1 has 3 observations for 2 rewards"):
        from_d3rlpy(bad, environment="e")
