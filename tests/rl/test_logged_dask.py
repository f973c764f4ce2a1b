"""Dask sources: moments per partition merged by a tree reduction, on threads and on a real
distributed.LocalCluster (2 worker processes); the answer is the in-memory one."""

from __future__ import annotations

import numpy as np
import pytest
from test_logged_tables import interleave, logged, same_selection

import icp_rl

dask = pytest.importorskip("dask")
dd = pytest.importorskip("dask.dataframe")
da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def table():
    return interleave(logged(seed=7))


def test_dask_dataframe_gives_the_in_memory_selection_on_threads(table):
    memory = icp_rl.select_causal_state(table)
    frame = dd.from_pandas(table.to_dataframe(), npartitions=7)
    with dask.config.set(scheduler="threads"):
        got = icp_rl.select_causal_state(frame)
    same_selection(got, memory)
    assert got.accounting["read"] == got.accounting["kept"] == len(table)
    assert got.accounting["partitions"] == 7


def test_dask_arrays_and_column_names_in_icp(table):
    df = table.to_dataframe()
    preds = ["obs_x1", "obs_x2", "obs_x3"]
    ref = icp_rl.causal.icp_from_arrays(df[preds], df["next_obs_x2"].to_numpy(),
                                        df["environment"], family="gaussian")
    X = da.from_array(df[preds].to_numpy(), chunks=(301, 2))
    y = da.from_array(df["next_obs_x2"].to_numpy(), chunks=250)
    with dask.config.set(scheduler="threads"):
        by_arrays = icp_rl.icp(X, y, df["environment"].to_numpy(), feature_names=preds)
        by_name = icp_rl.icp(dd.from_pandas(df, npartitions=4), target="next_obs_x2",
                             environment="environment", predictors=preds)
    for got in (by_arrays, by_name):
        assert got.causal_names == ref.causal_names
        np.testing.assert_allclose(got.pvalues, ref.pvalues, rtol=1e-8, atol=1e-12)
        assert got.environments == ref.environments


def test_dask_bad_input_names_the_column(table):
    df = table.to_dataframe()
    with pytest.raises(ValueError, match=r"no column\(s\) \['next_obs_x2'\]|no next-state"):
        icp_rl.select_causal_state(dd.from_pandas(df.drop(columns="next_obs_x2"),
                                                  npartitions=2))
    bad = df.copy()
    bad.loc[bad.index[-3], "obs_x3"] = np.nan
    with dask.config.set(scheduler="threads"), pytest.raises(
            ValueError, match=r"partition 2: column .obs_x3. has 1 missing, NaN or infinite"):
        icp_rl.select_causal_state(dd.from_pandas(bad, npartitions=3))
    with pytest.raises(TypeError, match="column 'obs_x1' must be numeric"):
        icp_rl.select_causal_state(dd.from_pandas(df.astype({"obs_x1": str}),
                                                  npartitions=2))


def test_distributed_local_cluster_with_two_worker_processes(table):
    memory = icp_rl.select_causal_state(table)
    frame = dd.from_pandas(table.to_dataframe(), npartitions=6)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        got = icp_rl.select_causal_state(frame)
        workers = client.scheduler_info()["workers"]
        assert len(workers) == 2
        # the partition tasks ran on the workers, not in this process
        processed = client.run(lambda dask_worker: len(dask_worker.data)
                               + dask_worker.state.executed_count)
        assert sum(processed.values()) >= 6
    same_selection(got, memory)
    assert got.accounting["partitions"] == 6
