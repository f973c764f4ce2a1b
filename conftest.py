"""Skip doctest collection of optional submodules whose extra is not installed; keep
stable-baselines3's log folders out of the system's temporary directory."""

from __future__ import annotations

import importlib.util
import os

import pytest

collect_ignore: list[str] = []
if importlib.util.find_spec("gymnasium") is None:
    collect_ignore += ["icp_rl/rl/envs", "icp_rl/experiments",
                       "icp_rl/rl/adapters/gym_collect.py"]
elif importlib.util.find_spec("pygame") is None:  # rendering examples (the rl extra has it)
    collect_ignore.append("icp_rl/rl/envs/rich.py")
if importlib.util.find_spec("numba") is None:
    collect_ignore.append("icp_rl/causal/_kernels_numba.py")
if importlib.util.find_spec("torch") is None:
    collect_ignore.append("icp_rl/abstractions/neural")
if importlib.util.find_spec("torch") is None or \
        importlib.util.find_spec("stable_baselines3") is None:
    collect_ignore.append("icp_rl/rl/agents")
if importlib.util.find_spec("dask") is None or importlib.util.find_spec("distributed") is None:
    collect_ignore += ["icp_rl/io/dask_moments.py", "icp_rl/io/dask_source.py"]
if importlib.util.find_spec("pyarrow") is None:
    collect_ignore += ["icp_rl/io/parquet.py", "icp_rl/io/partitions.py"]


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_pytest_tmp(tmp_path_factory):
    """stable-baselines3 makes a log folder for every ``learn()`` call, in ``$TMPDIR``
    unless ``SB3_LOGDIR`` names one: the suite's go to one folder of pytest's own
    temporary directory (pytest keeps the last three runs' and removes older ones)."""
    ours = "SB3_LOGDIR" not in os.environ
    if ours:
        os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-logs"))
    yield
    if ours:
        os.environ.pop("SB3_LOGDIR", None)
