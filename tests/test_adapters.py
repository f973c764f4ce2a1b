"""Adapters from RL data sources to TransitionTable: content, ring order, episode ids,
accounting (read == kept + dropped), and bad-input messages.

Stable-Baselines3, Tianshou and TorchRL are exercised with small stand-ins that follow
those libraries' storage semantics (neither torch nor they are installed here); Minari
with stand-ins and, when the package is installed, a real dataset written offline;
gymnasium with real environments.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_rl.rl import TransitionTable
from icp_rl.rl.adapters import (
    from_arrays,
    from_d4rl,
    from_dataframe,
    from_minari,
    from_sb3_replay_buffer,
    from_tianshou,
    from_torchrl,
)


# --------------------------------------------------------------------------- helpers
def check_accounting(t: TransitionTable) -> dict:
    acc = dict(t.accounting)
    dropped = sum(v for k, v in acc.items() if k.startswith("dropped_"))
    assert acc["read"] == acc["kept"] + dropped, acc
    assert acc["kept"] == len(t)
    return acc


def check_chained(t: TransitionTable) -> None:
    """Within an episode, consecutive rows chain (x'_i == x_{i+1}); flagged rows end
    their episode (no transition spans a boundary)."""
    same = (t.episode[1:] == t.episode[:-1]) & (t.environment[1:] == t.environment[:-1])
    np.testing.assert_array_equal(t.next_observations[:-1][same], t.observations[1:][same])
    ended = (t.terminated | t.truncated)[:-1]
    assert not np.any(ended & same), "a terminal/truncated row is followed by its episode"


def check_contiguous_episodes(t: TransitionTable) -> None:
    starts = np.r_[True, t.episode[1:] != t.episode[:-1]]
    assert len(np.unique(t.episode)) == int(starts.sum()), "an episode is split"


# --------------------------------------------------------------------- from_arrays
def test_from_arrays_with_next_observations_keeps_every_row():
    obs = np.arange(10.0).reshape(5, 2)
    nxt = obs + 2
    nxt[2] = [99.0, 99.0]  # final observation of an episode that ends by terminal
    t = from_arrays(obs, np.zeros((5, 1)), np.arange(5.0), nxt, terminals=[0, 0, 1, 0, 0],
                    timeouts=[0, 0, 0, 0, 1], environment="e")
    assert check_accounting(t) == {"read": 5, "kept": 5}
    assert t.terminated.tolist() == [False, False, True, False, False]
    assert t.truncated.tolist() == [False, False, False, False, True]
    assert t.episode.tolist() == [0, 0, 0, 1, 1]
    check_chained(t)


def test_from_arrays_episode_breaks_where_next_obs_does_not_chain():
    # d4rl.qlearning_dataset output: no timeouts, but next_observations shows the break
    obs = np.array([[0.0], [1.0], [5.0], [6.0]])
    nxt = np.array([[1.0], [2.0], [6.0], [7.0]])
    t = from_arrays(obs, np.zeros(4), np.zeros(4), nxt, environment="e")
    assert t.episode.tolist() == [0, 0, 1, 1]


def test_from_arrays_without_next_pairs_consecutive_rows():
    obs = np.arange(7.0)[:, None]
    t = from_arrays(obs, np.zeros((7, 1)), np.arange(7.0), terminals=[0, 1, 0, 0, 0, 0, 0],
                    timeouts=[0, 0, 0, 0, 1, 0, 0], environment="e")
    acc = check_accounting(t)
    assert acc == {"read": 7, "kept": 4, "dropped_no_successor": 3}
    assert t.observations[:, 0].tolist() == [0.0, 2.0, 3.0, 5.0]
    assert t.next_observations[:, 0].tolist() == [1.0, 3.0, 4.0, 6.0]
    assert t.rewards.tolist() == [0.0, 2.0, 3.0, 5.0]
    assert t.episode.tolist() == [0, 1, 1, 2]
    assert not t.terminated.any() and not t.truncated.any()
    check_chained(t)


def test_from_arrays_interleaved_episodes_by_id():
    # two parallel streams logged alternately: ids a, b, a, b, ...
    obs = np.array([0.0, 100.0, 1.0, 101.0, 2.0, 102.0])[:, None]
    ep = np.array(["a", "b", "a", "b", "a", "b"])
    t = from_arrays(obs, np.zeros(6), np.zeros(6), episode=ep, environment="e")
    assert t.observations[:, 0].tolist() == [0.0, 100.0, 1.0, 101.0]
    assert t.next_observations[:, 0].tolist() == [1.0, 101.0, 2.0, 102.0]
    assert t.episode.tolist() == [0, 1, 0, 1]  # string ids become codes
    assert t.accounting["dropped_no_successor"] == 2


def test_from_arrays_integer_episode_ids_are_kept():
    obs = np.arange(4.0)[:, None]
    t = from_arrays(obs, np.zeros(4), np.zeros(4), obs + 1, episode=[7, 7, 9, 9],
                    environment="e")
    assert t.episode.tolist() == [7, 7, 9, 9]


def test_from_arrays_environment_as_series():
    obs = np.arange(4.0)[:, None]
    env = pd.Series(["a", "a", "b", "b"])
    t = from_arrays(obs, np.zeros(4), np.zeros(4), obs + 1, environment=env)
    assert t.environment.tolist() == ["a", "a", "b", "b"]
    assert t.episode.tolist() == [0, 0, 1, 1]


def test_from_arrays_environment_change_is_a_boundary():
    obs = np.arange(6.0)[:, None]
    env = np.array(["a", "a", "a", "b", "b", "b"])
    t = from_arrays(obs, np.zeros(6), np.zeros(6), environment=env)
    assert t.observations[:, 0].tolist() == [0.0, 1.0, 3.0, 4.0]
    assert t.environment.tolist() == ["a", "a", "b", "b"]
    assert t.accounting["dropped_no_successor"] == 2


@pytest.mark.parametrize(
    ("actions", "kw", "expected_dim"),
    [
        (np.array([0, 2, 1, 0]), {}, 3),                        # 1-D int: one-hot
        (np.array([[0], [2], [1], [0]]), {}, 3),                # (n, 1) int: one-hot
        (np.array([0, 2, 1, 0]), {"n_actions": 5}, 5),
        (np.array([0.0, 2.0, 1.0, 0.0]), {}, 1),                # float: continuous
        (np.array([0.0, 2.0, 1.0, 0.0]), {"discrete_actions": True}, 3),
        (np.array([0, 2, 1, 0]), {"discrete_actions": False}, 1),
        (np.array([[0, 1], [1, 0], [1, 1], [0, 0]]), {}, 2),    # two components: as is
    ],
)
def test_discrete_action_rule(actions, kw, expected_dim):
    obs = np.zeros((4, 1))
    t = from_arrays(obs, actions, np.zeros(4), obs, environment="e", **kw)
    assert t.action_dim == expected_dim
    if expected_dim >= 3:
        assert t.actions.sum(axis=1).tolist() == [1.0] * 4
        assert t.actions[1, 2] == 1.0


def test_from_arrays_bad_input_messages():
    obs = np.zeros((4, 2))
    with pytest.raises(ValueError, match="rewards has 3 rows but observations has 4"):
        from_arrays(obs, np.zeros(4), np.zeros(3), environment="e")
    bad = obs.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="observations contains 1 NaN.*row 2"):
        from_arrays(bad, np.zeros(4), np.zeros(4), environment="e")
    with pytest.raises(ValueError, match="next_observations contains 1 NaN"):
        from_arrays(obs, np.zeros(4), np.zeros(4), bad, environment="e")
    with pytest.raises(TypeError, match="actions must be numeric"):
        from_arrays(obs, np.array(list("abcd")), np.zeros(4), environment="e")
    with pytest.raises(TypeError, match="environment is required"):
        from_arrays(obs, np.zeros(4), np.zeros(4), environment=None)
    with pytest.raises(ValueError, match="environment has shape"):
        from_arrays(obs, np.zeros(4), np.zeros(4), environment=np.array(["a", "b"]))
    with pytest.raises(ValueError, match="terminals must hold booleans"):
        from_arrays(obs, np.zeros(4), np.zeros(4), terminals=[0, 2, 0, 0], environment="e")
    with pytest.raises(ValueError, match="timeouts has shape"):
        from_arrays(obs, np.zeros(4), np.zeros(4), timeouts=[0, 1], environment="e")
    with pytest.raises(ValueError, match="next_observations has shape"):
        from_arrays(obs, np.zeros(4), np.zeros(4), np.zeros((4, 3)), environment="e")
    with pytest.raises(ValueError, match="actions must lie in 0..1"):
        from_arrays(obs, np.array([0, 1, 2, 0]), np.zeros(4), obs, n_actions=2,
                    environment="e")
    with pytest.raises(TypeError, match="non-integer"):
        from_arrays(obs, np.array([0, 0.5, 1, 0]), np.zeros(4), obs, discrete_actions=True,
                    environment="e")
    with pytest.raises(ValueError, match="terminals marks row 1 as the end of an episode, "
                                         "but episode 0 continues at row 2"):
        from_arrays(obs, np.zeros(4), np.zeros(4), terminals=[0, 1, 0, 0],
                    episode=[0, 0, 0, 1], environment="e")
    with pytest.raises(ValueError, match="episode contains missing ids"):
        from_arrays(obs, np.zeros(4), np.zeros(4), episode=[0, None, 1, 1], environment="e")


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans(), st.integers(0, 2)),
                min_size=1, max_size=25),
       st.booleans())
def test_from_arrays_accounting_property(rows, use_ids):
    n = len(rows)
    term = np.array([r[0] for r in rows])
    trunc = np.array([r[1] for r in rows]) & ~term
    obs = np.arange(n, dtype=float)[:, None]
    kw = {}
    if use_ids:
        ids = np.array([r[2] for r in rows])
        kw["episode"] = ids
        term = trunc = np.zeros(n, dtype=bool)
    t = from_arrays(obs, np.zeros(n), np.zeros(n), terminals=term, timeouts=trunc,
                    environment="e", **kw)
    check_accounting(t)
    # each transition's successor is the next row of the same episode, in row order
    src, dst = t.observations[:, 0].astype(int), t.next_observations[:, 0].astype(int)
    assert np.all(dst > src)
    if use_ids:
        assert np.all(ids[src] == ids[dst])
        assert all(not np.any(ids[s + 1:d] == ids[s]) for s, d in zip(src, dst))
    else:
        assert np.all(dst == src + 1) and not np.any((term | trunc)[src])


# ----------------------------------------------------------------------- from_d4rl
def d4rl_data(n=6):
    return {"observations": np.arange(2.0 * n).reshape(n, 2), "actions": np.zeros((n, 3)),
            "rewards": np.ones(n), "terminals": np.eye(n)[2].astype(bool),
            "timeouts": np.eye(n)[4].astype(bool), "infos/qpos": np.zeros((n, 5))}


def test_from_d4rl_without_next_observations():
    t = from_d4rl(d4rl_data(), environment="medium")
    assert check_accounting(t) == {"read": 6, "kept": 3, "dropped_no_successor": 3}
    assert t.episode.tolist() == [0, 0, 1]
    assert t.action_dim == 3 and t.state_dim == 2
    check_chained(t)


def test_from_d4rl_with_next_observations():
    data = d4rl_data()
    data["next_observations"] = data["observations"] + 2
    t = from_d4rl(data, environment="medium", state_names=["p", "v"])
    assert check_accounting(t) == {"read": 6, "kept": 6}
    assert t.terminated.tolist() == [False, False, True, False, False, False]
    assert t.truncated.tolist() == [False, False, False, False, True, False]
    assert t.state_names == ("p", "v")


def test_from_d4rl_bad_input():
    data = d4rl_data()
    del data["rewards"]
    with pytest.raises(ValueError, match=r"missing the D4RL key\(s\) \['rewards'\]"):
        from_d4rl(data, environment="e")
    with pytest.raises(TypeError, match="mapping must be a mapping"):
        from_d4rl([1, 2, 3], environment="e")
    data = d4rl_data()
    data["rewards"] = data["rewards"].copy()
    data["rewards"][3] = np.inf
    with pytest.raises(ValueError, match=r"mapping\['rewards'\] contains 1 NaN or infinite"):
        from_d4rl(data, environment="e")
    data = d4rl_data()
    del data["timeouts"]
    with pytest.warns(UserWarning, match="neither 'next_observations' nor 'timeouts'"):
        from_d4rl(data, environment="e")


# ------------------------------------------------------------------- from_dataframe
def frame():
    return pd.DataFrame({
        "x": [0.0, 1.0, 2.0, 10.0, 11.0, 12.0], "y": [5, 6, 7, 8, 9, 10],
        "a": [0, 2, 1, 1, 0, 2], "r": [0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
        "ep": [3, 3, 3, 4, 4, 4], "env": ["lo", "lo", "lo", "hi", "hi", "hi"],
        "done": [False, False, True, False, False, True],
    })


def test_from_dataframe_consecutive_rows():
    t = from_dataframe(frame(), state_columns=["x", "y"], action_columns="a",
                       reward_column="r", episode_column="ep", environment_column="env",
                       terminated_column="done")
    assert check_accounting(t) == {"read": 6, "kept": 4, "dropped_no_successor": 2}
    assert t.state_names == ("x", "y") and t.action_names == ("a_0", "a_1", "a_2")
    assert t.environment.tolist() == ["lo", "lo", "hi", "hi"]
    assert t.episode.tolist() == [3, 3, 4, 4]
    np.testing.assert_array_equal(t.next_observations[0], [1.0, 6.0])
    check_chained(t)


def test_from_dataframe_next_state_columns_and_single_label():
    df = frame().assign(x2=lambda d: d.x + 1, y2=lambda d: d.y + 1)
    t = from_dataframe(df, state_columns=["x", "y"], action_columns=["a"], reward_column="r",
                       next_state_columns=["x2", "y2"], environment="lab",
                       terminated_column="done", discrete_actions=False)
    assert check_accounting(t) == {"read": 6, "kept": 6}
    assert t.action_names == ("a",) and t.action_dim == 1
    assert t.terminated.tolist() == frame().done.tolist()
    assert t.environment_labels == ("lab",)


def test_from_dataframe_nullable_integer_columns():
    df = frame().astype({"y": "Int64", "a": "Int64"})
    t = from_dataframe(df, state_columns=["x", "y"], action_columns="a", reward_column="r",
                       environment_column="env", episode_column="ep")
    assert t.action_dim == 3


def test_from_dataframe_bad_input():
    df = frame()
    kw = {"state_columns": ["x", "y"], "action_columns": "a", "reward_column": "r"}
    with pytest.raises(ValueError, match=r"no column\(s\) \['z'\] \(named in state_columns\)"):
        from_dataframe(df, **{**kw, "state_columns": ["x", "z"]}, environment="e")
    with pytest.raises(TypeError, match="exactly one of environment_column"):
        from_dataframe(df, **kw)
    with pytest.raises(TypeError, match="exactly one of environment_column"):
        from_dataframe(df, **kw, environment="e", environment_column="env")
    bad = df.astype({"x": float})
    bad.loc[4, "x"] = np.nan
    with pytest.raises(ValueError, match=r"column 'x' \(state_columns\) has 1 missing value"):
        from_dataframe(bad, **kw, environment="e")
    with pytest.raises(TypeError, match=r"column 'env' \(reward_column\) must be numeric"):
        from_dataframe(df, **{**kw, "reward_column": "env"}, environment="e")
    with pytest.raises(ValueError, match="next_state_columns has 1 columns"):
        from_dataframe(df, **kw, next_state_columns=["x"], environment="e")
    na = df.astype({"done": "boolean"})
    na.loc[1, "done"] = pd.NA
    with pytest.raises(ValueError, match="terminated_column 'done' contains missing values"):
        from_dataframe(na, **kw, terminated_column="done", environment="e")
    with pytest.raises(TypeError, match="df must be a pandas DataFrame"):
        from_dataframe(df.to_dict(), **kw, environment="e")


# -------------------------------------------------------- Stable-Baselines3 stand-in
class FakeSB3Buffer:
    """The storage logic of stable_baselines3.common.buffers.ReplayBuffer (add())."""

    def __init__(self, buffer_size, n_envs, obs_dim, *, optimize_memory_usage=False,
                 action_space=None, action_dtype=np.float32):
        self.buffer_size, self.n_envs = buffer_size, n_envs
        self.optimize_memory_usage = optimize_memory_usage
        self.handle_timeout_termination = not optimize_memory_usage
        self.observations = np.zeros((buffer_size, n_envs, obs_dim), dtype=np.float32)
        if not optimize_memory_usage:
            self.next_observations = np.zeros_like(self.observations)
        self.actions = np.zeros((buffer_size, n_envs, 1), dtype=action_dtype)
        self.rewards = np.zeros((buffer_size, n_envs), dtype=np.float32)
        self.dones = np.zeros((buffer_size, n_envs), dtype=np.float32)
        self.timeouts = np.zeros((buffer_size, n_envs), dtype=np.float32)
        self.pos, self.full, self.action_space = 0, False, action_space

    def add(self, obs, next_obs, action, reward, done, infos):
        self.observations[self.pos] = np.array(obs)
        if self.optimize_memory_usage:
            self.observations[(self.pos + 1) % self.buffer_size] = np.array(next_obs)
        else:
            self.next_observations[self.pos] = np.array(next_obs)
        self.actions[self.pos] = np.array(action).reshape(self.n_envs, 1)
        self.rewards[self.pos] = np.array(reward)
        self.dones[self.pos] = np.array(done)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array([i.get("TimeLimit.truncated", False)
                                                for i in infos])
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full, self.pos = True, 0


def simulate(n_envs, n_steps, lengths=(3, 4, 2)):
    """Vectorised steps of a toy env with unique observations [env, episode, t].

    Episode k of copy e lasts lengths[(k + e) % len] steps and ends terminated when k is
    even, truncated when odd. Returns, per step, (obs, next_obs, action, reward, term,
    trunc) arrays over copies, next_obs holding the true final observation."""
    k, t = np.zeros(n_envs, int), np.zeros(n_envs, int)
    steps = []
    for s in range(n_steps):
        obs = np.stack([[e, k[e], t[e]] for e in range(n_envs)]).astype(np.float32)
        nxt = obs.copy()
        nxt[:, 2] += 1
        length = np.array([lengths[(k[e] + e) % len(lengths)] for e in range(n_envs)])
        done = t + 1 == length
        term, trunc = done & (k % 2 == 0), done & (k % 2 == 1)
        steps.append((obs, nxt, np.full(n_envs, s, np.float32), obs[:, 2] * 10 + obs[:, 0],
                      term, trunc))
        t = np.where(done, 0, t + 1)
        k = np.where(done, k + 1, k)
    return steps


def fill_sb3(buf, steps):
    for obs, nxt, act, rew, term, trunc in steps:
        infos = [{"TimeLimit.truncated": bool(x)} for x in trunc]
        buf.add(obs, nxt, act, rew, term | trunc, infos)


def expected_stream(steps, e, size, optimize):
    """Ground truth of copy e: the last `size` transitions, minus SB3's invalid rows."""
    rows = [(s[0][e], s[1][e], s[2][e], s[3][e], s[4][e], s[5][e]) for s in steps][-size:]
    full = len(steps) >= size
    keep = [True] * len(rows)
    if optimize:
        if full:
            keep[0] = False
        for i, r in enumerate(rows[:-1]):
            if r[4] or r[5]:
                keep[i] = False
    return [r for r, k in zip(rows, keep) if k]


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


# ------------------------------------------------------------------ Tianshou stand-in
class FakeTianshouBuffer:
    """The ring logic of tianshou.data.ReplayBuffer (_add_index, len, _index)."""

    def __init__(self, maxsize, obs_dim=3, *, ignore_obs_next=False, old_done_only=False):
        self.maxsize, self._index, self._size = maxsize, 0, 0
        self._save_obs_next = not ignore_obs_next
        self.obs = np.zeros((maxsize, obs_dim))
        if not ignore_obs_next:
            self.obs_next = np.zeros((maxsize, obs_dim))
        self.act = np.zeros(maxsize, dtype=np.int64)
        self.rew = np.zeros(maxsize)
        self.done = np.zeros(maxsize, dtype=bool)
        if not old_done_only:
            self.terminated = np.zeros(maxsize, dtype=bool)
            self.truncated = np.zeros(maxsize, dtype=bool)

    def __len__(self):
        return self._size

    def add(self, obs, act, rew, term, trunc, obs_next):
        ptr = self._index
        self._size = min(self._size + 1, self.maxsize)
        self._index = (self._index + 1) % self.maxsize
        self.obs[ptr], self.act[ptr], self.rew[ptr] = obs, act, rew
        self.done[ptr] = term or trunc
        if hasattr(self, "terminated"):
            self.terminated[ptr], self.truncated[ptr] = term, trunc
        if self._save_obs_next:
            self.obs_next[ptr] = obs_next


def fill_tianshou(buf, steps, e=0):
    for obs, nxt, act, rew, term, trunc in steps:
        buf.add(obs[e], int(act[e]) % 4, rew[e], bool(term[e]), bool(trunc[e]), nxt[e])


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


# ------------------------------------------------------------------- TorchRL stand-ins
class FakeTensor:
    """Something tensor-like: .detach().cpu().numpy()."""

    def __init__(self, array):
        self._array = np.asarray(array)

    def detach(self):
        return self

    def cpu(self):
        return self

    def numpy(self):
        return self._array


class FakeTensorDict(dict):
    """A flat dict with tuple keys and a batch_size, like a TensorDict."""

    def __init__(self, data, batch_size):
        super().__init__(data)
        self.batch_size = tuple(batch_size)


def torchrl_arrays(n_envs, n_steps):
    steps = simulate(n_envs, n_steps)
    def stack(i):
        return np.stack([s[i] for s in steps], axis=1)  # [copies, time, ...]
    obs, nxt, act, rew, term, trunc = (stack(i) for i in range(6))
    return obs, nxt, act, rew, term, trunc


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


class FakeTorchRLStorage:
    def __init__(self, max_size):
        self.max_size, self._storage, self._n = max_size, None, 0

    def __len__(self):
        return self._n


class FakeTorchRLBuffer:
    """A TorchRL ReplayBuffer with a tensor storage and a round-robin writer."""

    def __init__(self, max_size):
        self._storage = FakeTorchRLStorage(max_size)
        self._writer = SimpleNamespace(_cursor=0)
        self._sampler = None

    def extend(self, data):
        st_ = self._storage
        n = len(data["observation"])
        if st_._storage is None:
            st_._storage = {k: np.zeros((st_.max_size, *np.shape(v)[1:]), np.asarray(v).dtype)
                            for k, v in data.items()}
        idx = (np.arange(n) + self._writer._cursor) % st_.max_size
        for k, v in data.items():
            st_._storage[k][idx] = v
        self._writer._cursor = int((self._writer._cursor + n) % st_.max_size)
        st_._n = min(st_._n + n, st_.max_size)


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


# ------------------------------------------------------------------------------ Minari
def minari_episode(ep_id, steps, terminated=True):
    return SimpleNamespace(
        id=ep_id, observations=np.arange(steps + 1.0)[:, None] + 100 * ep_id,
        actions=np.arange(steps) % 2, rewards=np.ones(steps),
        terminations=np.r_[np.zeros(steps - 1, bool), terminated],
        truncations=np.r_[np.zeros(steps - 1, bool), not terminated])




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




# --------------------------------------------------------------- collect_transitions
def pseudo_random_cartpole(obs):
    """Deterministic in the observation, so single and vector runs agree."""
    return (np.floor(np.asarray(obs)[..., 0] * 1e4).astype(np.int64) % 2)


def damping(obs):
    return np.clip(-np.asarray(obs)[..., 2:3], -2.0, 2.0).astype(np.float32)














# ------------------------------------------------------------------------- dispatcher


