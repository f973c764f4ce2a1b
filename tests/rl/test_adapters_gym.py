"""Adapter tests that need gymnasium (the ``rl`` extra); the rest are in test_adapters.py."""

from __future__ import annotations

import pytest

gym = pytest.importorskip("gymnasium")

import warnings  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from adapter_fakes import (  # noqa: E402  (stand-ins and helpers)
    FakeSB3Buffer,
    FakeTianshouBuffer,
    FakeTorchRLBuffer,
    check_accounting,
    check_chained,
    check_contiguous_episodes,
    damping,
    fill_sb3,
    fill_tianshou,
    minari_episode,
    pseudo_random_cartpole,
    simulate,
    torchrl_arrays,
)

from icp_rl.rl import TransitionTable  # noqa: E402
from icp_rl.rl.adapters import (  # noqa: E402
    SUPPORTED_SOURCES,
    as_transition_table,
    collect_transitions,
    from_arrays,
    from_minari,
    from_sb3_replay_buffer,
)


def test_sb3_empty_buffer_gives_empty_table():
    buf = FakeSB3Buffer(4, 2, 3, action_space=gym.spaces.Discrete(2), action_dtype=np.int64)
    t = from_sb3_replay_buffer(buf, environment="e")
    assert len(t) == 0 and t.state_dim == 3 and t.action_dim == 2
    assert check_accounting(t) == {"read": 0, "kept": 0}


def test_sb3_discrete_action_space_one_hot():
    buf = FakeSB3Buffer(4, 1, 3, action_space=gym.spaces.Discrete(3, start=1),
                        action_dtype=np.int64)
    for i, (obs, nxt, _, rew, term, trunc) in enumerate(simulate(1, 3)):
        buf.add(obs, nxt, np.array([1 + i % 3]), rew, term | trunc, [{}])
    t = from_sb3_replay_buffer(buf, environment="e")
    np.testing.assert_array_equal(t.actions, np.eye(3))


def test_minari_stand_in_dataset():
    episodes = [minari_episode(0, 4), minari_episode(1, 3, terminated=False)]
    dataset = SimpleNamespace(iterate_episodes=lambda: iter(episodes),
                              action_space=gym.spaces.Discrete(3))
    t = from_minari(dataset, environment="expert")
    assert check_accounting(t) == {"read": 7, "kept": 7}
    assert t.action_dim == 3  # the dataset's action space decides the categories
    assert t.episode.tolist() == [0] * 4 + [1] * 3
    assert t.terminated.tolist() == [False] * 3 + [True] + [False] * 3
    assert t.truncated.tolist()[-1]
    check_chained(t)
    t1 = from_minari(episodes[1], environment="expert")
    assert len(t1) == 3 and t1.action_dim == 2


def test_minari_real_dataset(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = gym.make("CartPole-v1")
    env.action_space.seed(0)
    buffers, truth = [], []
    for k in range(3):
        obs, _ = env.reset(seed=k)
        o, a, r, te, tr = [obs], [], [], [], []
        for step in range(12):
            action = env.action_space.sample()
            obs, rew, term, trunc, _ = env.step(action)
            trunc = trunc or step == 11
            o.append(obs), a.append(action), r.append(rew), te.append(term), tr.append(trunc)
            if term or trunc:
                break
        buffers.append(EpisodeBuffer(id=k, observations=o, actions=a, rewards=r,
                                     terminations=te, truncations=tr))
        truth.append((np.array(o), np.array(a)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        try:
            dataset = minari.create_dataset_from_buffers(
                "cartpole/icp-test-v0", buffers, env="CartPole-v1", algorithm_name="random")
        except ImportError as exc:  # e.g. no storage backend (h5py / pyarrow)
            pytest.skip(f"minari cannot write a dataset here: {exc}")
    t = from_minari(dataset, environment="g=9.8")
    assert check_accounting(t)["read"] == sum(len(a) for _, a in truth)
    assert t.action_dim == 2
    np.testing.assert_allclose(t.observations, np.concatenate([o[:-1] for o, _ in truth]),
                               rtol=1e-6)
    np.testing.assert_allclose(t.next_observations, np.concatenate([o[1:] for o, _ in truth]),
                               rtol=1e-6)
    np.testing.assert_array_equal(t.actions.argmax(axis=1),
                                  np.concatenate([a for _, a in truth]))
    assert sorted(set(t.episode.tolist())) == [0, 1, 2]
    check_chained(t)
    assert as_transition_table(dataset, environment="g").accounting == t.accounting


def test_collect_cartpole_single():
    env = gym.make("CartPole-v1")
    t = collect_transitions(env, None, 120, seed=1, environment="g")
    assert check_accounting(t) == {"read": 120, "kept": 120}
    assert t.action_dim == 2 and np.all(t.actions.sum(axis=1) == 1)
    assert np.all(t.rewards == 1.0)
    check_chained(t)
    check_contiguous_episodes(t)
    assert t.terminated.sum() >= 2 and len(np.unique(t.episode)) == t.terminated.sum() + 1
    again = collect_transitions(gym.make("CartPole-v1"), None, 120, seed=1, environment="g")
    np.testing.assert_array_equal(again.observations, t.observations)  # seeded


def test_collect_pendulum_single_truncation():
    env = gym.make("Pendulum-v1", max_episode_steps=5)
    t = collect_transitions(env, damping, 12, seed=0, environment="e")
    assert check_accounting(t) == {"read": 12, "kept": 12}
    assert t.truncated.tolist() == [i in (4, 9) for i in range(12)]
    assert t.episode.tolist() == [0] * 5 + [1] * 5 + [2] * 2
    assert t.action_dim == 1
    check_chained(t)


def vector(env_id, n, mode, **kw):
    return gym.vector.SyncVectorEnv([lambda: gym.make(env_id, **kw)] * n,
                                    autoreset_mode=mode)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])


def test_collect_pendulum_vector_modes(mode):
    env = vector("Pendulum-v1", 2, gym.vector.AutoresetMode(mode), max_episode_steps=5)
    t = collect_transitions(env, damping, 12, seed=3, environment="e")
    acc = check_accounting(t)
    assert acc["read"] == 24
    per_copy = 10 if mode == "NextStep" else 12
    assert acc["dropped_autoreset"] == 24 - 2 * per_copy and len(t) == 2 * per_copy
    check_chained(t)
    check_contiguous_episodes(t)
    assert len(np.unique(t.episode)) == 2 * (2 if mode == "NextStep" else 3)
    # each copy's rows are exactly what a single env seeded seed + i gives
    for i in range(2):
        single = collect_transitions(gym.make("Pendulum-v1", max_episode_steps=5), damping,
                                     per_copy, seed=3 + i, environment="e")
        rows = slice(i * per_copy, (i + 1) * per_copy)
        np.testing.assert_allclose(t.observations[rows], single.observations)
        np.testing.assert_allclose(t.next_observations[rows], single.next_observations)
        np.testing.assert_allclose(t.actions[rows], single.actions)
        np.testing.assert_array_equal(t.truncated[rows], single.truncated)


def test_collect_cartpole_vector_drops_autoreset_steps():
    env = vector("CartPole-v1", 3, gym.vector.AutoresetMode.NEXT_STEP)
    t = collect_transitions(env, pseudo_random_cartpole, 60, seed=0, environment="g")
    acc = check_accounting(t)
    assert acc["read"] == 180
    ended = int((t.terminated | t.truncated).sum())
    assert ended >= 3 and ended - 3 <= acc["dropped_autoreset"] <= ended
    assert np.all(t.rewards == 1.0)  # a reset step would have reward 0
    assert t.action_dim == 2
    check_chained(t)
    check_contiguous_episodes(t)
    # every episode starts from a reset observation (CartPole resets within +-0.05)
    first = np.r_[True, t.episode[1:] != t.episode[:-1]]
    assert np.all(np.abs(t.observations[first]) <= 0.05)
    single = collect_transitions(gym.make("CartPole-v1"), pseudo_random_cartpole, 30, seed=0,
                                 environment="g")
    np.testing.assert_allclose(t.observations[:20], single.observations[:20])
    np.testing.assert_array_equal(t.terminated[:20], single.terminated[:20])


def test_collect_bad_input():
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError, match="n_steps must be a positive integer"):
        collect_transitions(env, None, 0, seed=0, environment="e")
    with pytest.raises(TypeError, match="policy must be a callable"):
        collect_transitions(env, 3, 5, seed=0, environment="e")
    with pytest.raises(TypeError, match="env must be a gymnasium Env"):
        collect_transitions(object(), None, 5, seed=0, environment="e")
    with pytest.raises(TypeError, match="environment must be one label"):
        collect_transitions(env, None, 5, seed=0, environment=["a"])


def test_dispatcher_recognises_every_source():
    obs, nxt, act, rew, term, trunc = (a[0] for a in torchrl_arrays(1, 6))
    d4rl = {"observations": obs, "actions": act[:, None], "rewards": rew,
            "next_observations": nxt, "terminals": term, "timeouts": trunc}
    sb3 = FakeSB3Buffer(8, 1, 3)
    fill_sb3(sb3, simulate(1, 6))
    tian = FakeTianshouBuffer(8)
    fill_tianshou(tian, simulate(1, 6))
    torch_td = {"observation": obs, "action": act[:, None], ("next", "observation"): nxt,
                ("next", "reward"): rew[:, None], ("next", "terminated"): term[:, None],
                ("next", "truncated"): trunc[:, None]}
    rb = FakeTorchRLBuffer(8)
    rb.extend(torch_td)
    df = pd.DataFrame({"x": obs[:, 2], "a": act, "r": rew})
    sources = {
        "d4rl": (d4rl, {}), "sb3": (sb3, {}), "tianshou": (tian, {}),
        "torchrl": (torch_td, {}), "torchrl-buffer": (rb, {}),
        "minari": ([minari_episode(0, 6)], {}),
        "dataframe": (df, {"state_columns": "x", "action_columns": "a", "reward_column": "r"}),
        "gym": (gym.make("CartPole-v1"), {"n_steps": 6, "seed": 0}),
    }
    for name, (source, kw) in sources.items():
        t = as_transition_table(source, environment=name, **kw)
        assert isinstance(t, TransitionTable) and t.environment_labels == (name,), name
        check_accounting(t)
    assert as_transition_table(t) is t


def test_dispatcher_errors():
    with pytest.raises(TypeError, match="supported sources") as info:
        as_transition_table(42, environment="e")
    assert all(kind in str(info.value) for kind in SUPPORTED_SOURCES)
    with pytest.raises(TypeError, match="environment is required"):
        as_transition_table({"observations": np.zeros((2, 1))})
    table = from_arrays(np.zeros((2, 1)), np.zeros(2), np.zeros(2), np.zeros((2, 1)),
                        environment="e")
    with pytest.raises(TypeError, match="already a TransitionTable"):
        as_transition_table(table, environment="e")
    with pytest.raises(TypeError, match=r"pass \['n_steps', 'seed'\]"):
        as_transition_table(gym.make("CartPole-v1"), environment="e")
