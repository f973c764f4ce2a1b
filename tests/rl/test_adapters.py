"""Adapters from RL data sources to TransitionTable: content, ring order, episode ids,
accounting (read == kept + dropped), and bad-input messages.

Stable-Baselines3, Tianshou and TorchRL are exercised with small stand-ins that follow
those libraries' storage semantics (neither torch nor they are installed here); Minari
with stand-ins and, when the package is installed, a real dataset written offline;
gymnasium with real environments.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from adapter_fakes import (
    check_accounting,
    check_chained,
    d4rl_data,
    frame,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from icp_rl.rl.adapters import (
    from_arrays,
    from_d4rl,
    from_dataframe,
)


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

