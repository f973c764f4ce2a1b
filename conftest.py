"""Skip doctest collection of optional submodules whose extra is not installed."""

from __future__ import annotations

import importlib.util

collect_ignore: list[str] = []
if importlib.util.find_spec("gymnasium") is None:
    collect_ignore += ["icp_rl/rl/envs", "icp_rl/experiments",
                       "icp_rl/rl/adapters/gym_collect.py"]
elif importlib.util.find_spec("pygame") is None:  # rendering examples (the rl extra has it)
    collect_ignore.append("icp_rl/rl/envs/rich.py")
if importlib.util.find_spec("numba") is None:
    collect_ignore.append("icp_rl/causal/glm_icp/_kernels_numba.py")
if importlib.util.find_spec("torch") is None:
    collect_ignore.append("icp_rl/abstractions/neural")
if importlib.util.find_spec("torch") is None or \
        importlib.util.find_spec("stable_baselines3") is None:
    collect_ignore.append("icp_rl/rl/agents")
if importlib.util.find_spec("dask") is None or importlib.util.find_spec("distributed") is None:
    collect_ignore.append("icp_rl/io/dask_moments.py")
if importlib.util.find_spec("pyarrow") is None:
    collect_ignore += ["icp_rl/io/parquet.py"]
