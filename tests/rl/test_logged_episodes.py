"""Minari episodes and HDF5 episode files streamed episode by episode, and the
partition-record merge of the Spark recipe: the same moments as the in-memory table."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

import icp_rl
from icp_rl.rl import (
    TransitionTable,
    from_minari,
    from_moment_records,
    moment_records,
    transition_moments,
)
from icp_rl.rl.logged import table_moments


def episodes(scale, seed, n_episodes=30, steps=40, discrete=False):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_episodes):
        obs = np.zeros((steps + 1, 3))
        obs[0] = rng.normal(size=3) * scale
        act = rng.integers(0, 3, size=steps) if discrete else rng.normal(size=(steps, 1))
        for t in range(steps):
            push = (act[t] - 1.0) if discrete else act[t, 0]
            obs[t + 1] = [0.5 * obs[t, 0] + scale * rng.normal(),
                          obs[t, 0] + 0.3 * push + rng.normal(),
                          0.9 * obs[t, 2] + scale * rng.normal()]
        out.append(SimpleNamespace(id=100 * seed + i, observations=obs, actions=act,
                                   rewards=obs[:-1, 1] + 0.1 * rng.normal(size=steps),
                                   terminations=np.zeros(steps, bool),
                                   truncations=np.eye(1, steps, steps - 1, dtype=bool)[0]))
    return out


def assert_same_moments(a, b):
    assert a.labels == b.labels and a.state_names == b.state_names
    for x, y in zip(a.stats.moments.per_environment, b.stats.moments.per_environment):
        assert x.n == y.n
        np.testing.assert_allclose(x.mean, y.mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(x.raw_comoment(), y.raw_comoment(), rtol=1e-9, atol=1e-9)


def test_minari_episodes_streamed_equal_the_in_memory_table():
    calm, windy = episodes(0.5, 1), episodes(2.0, 2)
    streamed = (transition_moments(calm, environment="calm")
                .merge(transition_moments(windy, environment="windy")))
    table = TransitionTable.concatenate([from_minari(calm, environment="calm"),
                                         from_minari(windy, environment="windy")])
    assert_same_moments(streamed, table_moments(table))
    assert streamed.accounting == {"read": 2400, "kept": 2400, "episodes": 60}
    a = icp_rl.select_causal_state(streamed)
    b = icp_rl.select_causal_state(table)

    class Dataset:  # a Minari dataset: episodes come from iterate_episodes()
        def __init__(self, eps):
            self.eps, self.action_space = eps, None

        def iterate_episodes(self):
            yield from self.eps

    c = icp_rl.select_causal_state({"calm": Dataset(calm), "windy": Dataset(windy)})
    assert c.accounting == streamed.accounting and c.state_names == b.state_names
    assert a.state_names == b.state_names
    np.testing.assert_allclose(a.per_target["reward"].pvalues, b.per_target["reward"].pvalues,
                               rtol=1e-8, atol=1e-12)


def test_discrete_actions_need_the_number_of_categories_while_streaming():
    eps = episodes(1.0, 3, discrete=True)
    with pytest.raises(ValueError, match="pass n_actions"):
        transition_moments(eps, environment="e")
    from icp_rl.rl.episodes import episode_moments

    got = episode_moments(eps, environment="e", n_actions=3)
    ref = table_moments(from_minari(eps, environment="e", n_actions=3))
    assert got.action_dim == 3
    assert_same_moments(got, ref.__class__(ref.stats, got.state_names, got.action_names))


def test_hdf5_episode_file_is_read_group_by_group(tmp_path):
    h5py = pytest.importorskip("h5py")
    eps = episodes(1.0, 4)
    path = tmp_path / "main_data.hdf5"
    with h5py.File(path, "w") as fh:
        for ep in eps:
            g = fh.create_group(f"episode_{ep.id}")
            for key in ("observations", "actions", "rewards", "terminations", "truncations"):
                g.create_dataset(key, data=getattr(ep, key))
    got = transition_moments(path, environment="lab")
    assert_same_moments(got, table_moments(from_minari(eps, environment="lab")))
    with h5py.File(path, "a") as fh:
        del fh[f"episode_{eps[3].id}/rewards"]
    with pytest.raises(ValueError, match=r"episode_403' has no dataset 'rewards'"):
        transition_moments(path, environment="lab")
    (tmp_path / "bad.h5").write_text("no")
    with pytest.raises(ValueError, match=r"bad\.h5: not a readable HDF5 file"):
        transition_moments(tmp_path / "bad.h5", environment="lab")
    with pytest.raises(TypeError, match="environment is required"):
        transition_moments(path)


def test_episode_errors_name_the_episode():
    eps = episodes(1.0, 5, n_episodes=3)
    eps[1].observations = eps[1].observations[:-2]
    with pytest.raises(ValueError, match=r"episode 501 has 39 observations for 40 rewards"):
        transition_moments(eps, environment="e")
    eps = episodes(1.0, 5, n_episodes=3)
    eps[2].rewards = eps[2].rewards.copy()
    eps[2].rewards[5] = np.nan
    with pytest.raises(ValueError, match=r"episode 502: column 'reward' has 1 NaN"):
        transition_moments(eps, environment="e")


def test_partition_records_merge_exactly():
    calm = from_minari(episodes(0.5, 6), environment="calm")
    windy = from_minari(episodes(2.0, 7), environment="windy")
    df = TransitionTable.concatenate([calm, windy]).to_dataframe().sample(
        frac=1.0, random_state=1)
    records = pd.concat([moment_records(df.iloc[rows])
                         for rows in np.array_split(np.arange(len(df)), 5)])
    assert len(records) == 10
    merged = from_moment_records(records)
    direct = transition_moments(df)
    assert_same_moments(merged, direct)
    assert merged.accounting["read"] == len(df)
    with pytest.raises(ValueError, match="records lack the column"):
        from_moment_records(records.drop(columns="comoment"))
    with pytest.raises(ValueError, match="records is empty"):
        from_moment_records(records.iloc[:0])
