"""Behaviour snapshot of icp_rl's public entry points: record before a refactor, compare after.

What it is for
--------------
A refactor that moves files, splits functions or merges the data-in paths should not
change a single number that the package returns. This script runs a fixed set of named
cases (``CASES``: name -> zero-argument function), each calling one public entry point on
one kind of input, and turns what comes back into a JSON record:

* a result object: ``r.to_dict()`` (ICPResult, CausalStateResult, IASResult,
  HiddenICPResult, NonlinearICPResult, ModelIrrelevanceResult), plus the key
  ``"_summary"``: ``r.summary()``, the text the command line prints;
* a call that raises: ``{"error": <exception type name>, "message": str(exc)}`` (error
  messages are part of the behaviour);
* the command line (``icp_rl.cli.main(argv)``): ``argv``, ``exit_code``, the captured
  ``stdout`` and ``stderr``, and the contents of the files it wrote (``--json``) or
  whether it wrote them (``--plot``);
* anything else: plain JSON (lists, numbers, strings).

Keys that start with an underscore are added by this script: ``_summary`` (above) and
``_warnings`` (the warnings the call emitted from icp_rl's code or with an icp_rl warning
class, as ``[category, message]``).

Usage
-----
::

    .venv/bin/python tools/behaviour_snapshot.py record            # before the refactor
    .venv/bin/python tools/behaviour_snapshot.py compare           # after it
    .venv/bin/python tools/behaviour_snapshot.py record --out /tmp/other.json
    .venv/bin/python tools/behaviour_snapshot.py compare --baseline /tmp/other.json
    .venv/bin/python tools/behaviour_snapshot.py list              # the case names
    ... record|compare --cases 'icp/*'                            # a subset (fnmatch)

``record`` writes one JSON file (default ``tools/behaviour/baseline.json``; sorted keys,
indent 1, floats as Python's ``repr``) mapping case name -> record, with a top-level
``"_meta"`` holding the library versions. ``compare`` recomputes every case and prints,
per case, ``same`` or the first differences (their path inside the record, old and new
value), then ``N same, M different, K missing/new``; its exit code is 0 only if every case
is the same. Record the baseline on the commit before the refactor, commit it, refactor,
run ``compare``, and explain every difference it reports (a difference is either a bug of
the refactor or a deliberate change that the commit message must name); re-record only
after that. Compare on the same machine and library versions as the record (``_meta``
differences are printed as a warning: floating-point results may legitimately change
with numpy/scipy/BLAS versions).

Determinism
-----------
Every case builds its data from ``np.random.default_rng(<fixed seed>)``; files are written
under a fresh temporary directory whose path is replaced by ``<tmp>`` in every string of
every record; progress bars are off (``progress=False``, ``--quiet``, and stderr is never a
terminal here); ``COLUMNS`` is fixed to 100 so that argparse's help text does not depend
on the terminal; matplotlib uses the Agg backend. The cases run in the order they are
defined, in one process; the ``kernels/*`` cases load the compiled (numba) ICP kernels,
which every later search in the process then uses, so they are defined last (a subset
run with ``--cases`` keeps this order; the compiled path's last bits differ from the numpy
path's, which is why it has cases of its own). The first load after an install compiles
the kernels (up to about 30 s, then cached by numba). A run of every case takes about 15 s
on 2 cores.

Stripped, because they are not deterministic (found by running ``record`` twice and
diffing, and by reading the code):

* the temporary directory's path (``<tmp>``), in file names, notes ("read from ..."),
  error messages and CLI output;
* ``Run time: <seconds> s.`` in the demo's report (wall-clock time), written as
  ``Run time: <stripped> s.``;
* memory addresses ``0x7f...`` (six or more hex digits) in any string, as ``0x<addr>``
  (reprs of objects in error messages);
* the PNG files of ``--plot`` are not recorded byte for byte (only that they were
  written): their bytes depend on the matplotlib version and its font cache.

Non-finite floats outside ``to_dict`` (which already writes "inf"/"nan") become the
strings ``"float:nan"``, ``"float:inf"``, ``"float:-inf"``, so the file is strict JSON and
NaN compares equal to itself.
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import io
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ["COLUMNS"] = "100"            # argparse help width
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import icp_rl  # noqa: E402

DEFAULT_BASELINE = ROOT / "tools" / "behaviour" / "baseline.json"
PACKAGE_DIR = str(Path(icp_rl.__file__).resolve().parent)
SCRIPT = str(Path(__file__).resolve())

# --------------------------------------------------------------------------- temp files
_TMP: dict[str, str] = {}


def tmp() -> Path:
    """The run's temporary directory (created on first use)."""
    if "root" not in _TMP:
        _TMP["root"] = tempfile.mkdtemp(prefix="icp_rl_snapshot_")
    return Path(_TMP["root"])


def cleanup_tmp() -> None:
    root = _TMP.pop("root", None)
    if root:
        shutil.rmtree(root, ignore_errors=True)


_ADDRESS = re.compile(r"0x[0-9a-fA-F]{6,}")
_RUNTIME = re.compile(r"Run time: [0-9.]+ s\.")


def scrub(text: str) -> str:
    """Replace the temp dir by <tmp>, memory addresses by 0x<addr>, run times."""
    root = _TMP.get("root")
    if root:
        for form in {root, os.path.realpath(root)}:
            text = text.replace(form, "<tmp>")
    text = _ADDRESS.sub("0x<addr>", text)
    return _RUNTIME.sub("Run time: <stripped> s.", text)


def canon(obj: Any) -> Any:
    """Plain, strict JSON: tuples/sets/arrays as lists, numpy scalars unwrapped, non-finite
    floats as "float:nan"/"float:inf"/"float:-inf", strings scrubbed."""
    if isinstance(obj, dict):
        return {scrub(str(k)): canon(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [canon(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted((canon(v) for v in obj), key=repr)
    if isinstance(obj, np.ndarray):
        return canon(obj.tolist())
    if isinstance(obj, np.generic):
        return canon(obj.item())
    if isinstance(obj, bool) or obj is None or isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return "float:nan" if math.isnan(obj) else ("float:inf" if obj > 0 else "float:-inf")
    if isinstance(obj, str):
        return scrub(obj)
    return {"__repr__": scrub(repr(obj))}


def as_record(value: Any) -> Any:
    """A result object's to_dict() (and summary()); anything else as it is."""
    if hasattr(value, "to_dict") and not isinstance(value, (pd.DataFrame, pd.Series)):
        out = dict(value.to_dict())
        if hasattr(value, "summary"):
            out["_summary"] = value.summary()
        return out
    return value


def _from_icp_rl(w: warnings.WarningMessage) -> bool:
    fname = str(getattr(w, "filename", "") or "")
    return (getattr(w.category, "__module__", "").startswith("icp_rl")
            or fname.startswith(PACKAGE_DIR) or fname == SCRIPT)


def run_case(fn: Callable[[], Any]) -> Any:
    """The canonical JSON record of one case."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rec = as_record(fn())
        except Exception as exc:  # noqa: BLE001 - errors are behaviour
            rec = {"error": type(exc).__name__, "message": str(exc)}
    emitted = [[w.category.__name__, str(w.message)] for w in caught if _from_icp_rl(w)]
    if emitted:
        rec = dict(rec) if isinstance(rec, dict) else {"value": rec}
        rec["_warnings"] = emitted
    return json.loads(json.dumps(canon(rec), allow_nan=False))


# --------------------------------------------------------------------------- data
def rng(k: int) -> np.random.Generator:
    return np.random.default_rng(k)


def basic(seed: int = 1, n: int = 300):
    """README example: X1 -> y -> X2; X1 shifted per environment, X2 shifted in env 2."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n) + env
    y = 2.0 * x1 + g.normal(size=3 * n)
    x2 = y + g.normal(size=3 * n) + 2 * (env == 2)
    return np.column_stack([x1, x2]), y, env


def four(seed: int = 2, n: int = 200):
    """y <- X1, X2; X3 an effect of y; X4 noise. Interventions shift X1, scale X2, shift X3."""
    g = rng(seed)
    env = np.repeat(["obs", "shift", "noise"], n)
    k = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n) + 1.5 * (k == 1)
    x2 = 0.5 * x1 + g.normal(size=3 * n) * np.where(k == 2, 2.5, 1.0)
    y = x1 - 0.8 * x2 + g.normal(size=3 * n)
    x3 = 0.7 * y + 0.5 * g.normal(size=3 * n) - 2.0 * (k == 2)
    x4 = g.normal(size=3 * n)
    return np.column_stack([x1, x2, x3, x4]), y, env


def rejected_data(seed: int = 3, n: int = 200):
    """y's mechanism changes between environments: every set is rejected."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n) + env
    x2 = g.normal(size=3 * n)
    coef = np.array([1.0, 3.0, -2.0])[env]
    y = coef * x1 + 0.5 * x2 + g.normal(size=3 * n) * (1 + env)
    return np.column_stack([x1, x2]), y, env


def empty_data(seed: int = 4, n: int = 200):
    """No intervention anywhere: the empty set is accepted, the estimate is empty."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n)
    y = x1 + g.normal(size=3 * n)
    x2 = y + g.normal(size=3 * n)
    return np.column_stack([x1, x2, g.normal(size=3 * n)]), y, env


def wide(seed: int = 5, n: int = 150, p: int = 10):
    """p predictors, y <- X1, X2; others noise or effects (for preselection/candidates)."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    X = g.normal(size=(3 * n, p))
    X[:, 0] += env
    X[:, 1] *= 1 + env
    y = X[:, 0] + 0.7 * X[:, 1] + g.normal(size=3 * n)
    X[:, 2] = y + g.normal(size=3 * n) + (env == 1)
    return X, y, env


def binary(seed: int = 6, n: int = 200):
    """Binary y from a logistic model in X1; X2 an effect, X3 noise."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n) + 0.8 * env
    y = (g.uniform(size=3 * n) < 1 / (1 + np.exp(-1.5 * x1))).astype(int)
    x2 = y + 0.7 * g.normal(size=3 * n) + (env == 2)
    return np.column_stack([x1, x2, g.normal(size=3 * n)]), y, env


def hidden_data(seed: int = 7, n: int = 300):
    """A hidden variable H confounds X2 and y; shift interventions on X1, X2."""
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    h = g.normal(size=3 * n)
    x1 = g.normal(size=3 * n) + 1.0 * (env == 1)
    x2 = h + g.normal(size=3 * n) + 1.5 * (env == 2)
    y = 1.5 * x1 + 0.5 * x2 + h + 0.5 * g.normal(size=3 * n)
    x3 = y + g.normal(size=3 * n)
    return np.column_stack([x1, x2, x3]), y, env


def nonlinear_data(seed: int = 8, n: int = 60):
    g = rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = g.normal(size=3 * n) + env
    y = np.tanh(x1) + 0.3 * g.normal(size=3 * n)
    x2 = y + 0.3 * g.normal(size=3 * n) + (env == 2)
    return np.column_stack([x1, x2, g.normal(size=3 * n)]), y, env


def small_forest(trees: int = 10):
    from sklearn.ensemble import RandomForestRegressor

    return RandomForestRegressor(n_estimators=trees, min_samples_leaf=5, n_jobs=1)


def frame(seed: int = 2, n: int = 200) -> pd.DataFrame:
    """four() as a table: columns x1..x4, y, env (string labels)."""
    X, y, env = four(seed, n)
    df = pd.DataFrame(X, columns=["x1", "x2", "x3", "x4"])
    df["y"] = y
    df["env"] = env
    return df


_FILES: dict[str, str] = {}


def file_once(key: str, write: Callable[[Path], None], name: str) -> str:
    """Write a fixture file (or directory) once per run, return its path."""
    if key not in _FILES:
        path = tmp() / name
        write(path)
        _FILES[key] = str(path)
    return _FILES[key]


def parquet_file() -> str:
    return file_once("pq", lambda p: frame().to_parquet(p, index=False), "data.parquet")


def parquet_dir() -> str:
    def write(p: Path) -> None:
        p.mkdir()
        df = frame()
        for i, part in enumerate(np.array_split(np.arange(len(df)), 3)):
            df.iloc[part].to_parquet(p / f"part-{i}.parquet", index=False)
    return file_once("pqdir", write, "pqdir")


def csv_file() -> str:
    return file_once("csv", lambda p: frame().to_csv(p, index=False), "data.csv")


# ----- transitions
def logged(seed: int = 0, n: int = 300, labels=("lo", "mid", "hi")):
    """x1' = x1 + e, x2' = x1 + e, x3' = x3 + a + e, r = x2 + 100; interventions scale x1, x3
    (the tests' logged data)."""
    from icp_rl.rl import TransitionTable

    g = rng(seed)
    tables = []
    for e, scale in zip(labels, (0.5, 1.0, 2.0)):
        before = g.normal(size=(n, 3)) * scale
        noise = g.normal(size=(n, 6))
        a = g.normal(size=(n, 1))
        x = np.column_stack([before[:, 0] + scale * noise[:, 0], before[:, 0] + noise[:, 1],
                             before[:, 2] + scale * noise[:, 2]])
        nxt = np.column_stack([x[:, 0] + scale * noise[:, 3], x[:, 0] + noise[:, 4],
                               x[:, 2] + scale * noise[:, 5] + 0.5 * a[:, 0]])
        tables.append(TransitionTable(x, a, x[:, 1] + 100.0, nxt, environment=e,
                                      episode=np.arange(n) // 20))
    return TransitionTable.concatenate(tables)


_CACHE: dict[str, Any] = {}


def cached(key: str, make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def paper_buffers(n: int = 500, faithful: bool = False):
    from icp_rl.rl import collect_transitions
    from icp_rl.rl.envs import paper_faithful_linear_family, paper_linear_family

    def make():
        family = paper_faithful_linear_family() if faithful else paper_linear_family()
        return {label: collect_transitions(env, None, n, seed=i, environment=label)
                for i, (label, env) in enumerate(family.items())}
    return cached(f"paper-{n}-{faithful}", make)


def logged_df() -> pd.DataFrame:
    return cached("logged_df", lambda: logged().to_dataframe())


def logged_parquet() -> str:
    return file_once("lpq", lambda p: logged_df().to_parquet(p, index=False),
                     "transitions.parquet")


def logged_parquet_dir() -> str:
    def write(p: Path) -> None:
        p.mkdir()
        df = logged_df()
        for i, part in enumerate(np.array_split(np.arange(len(df)), 4)):
            df.iloc[part].to_parquet(p / f"t-{i}.parquet", index=False)
    return file_once("lpqdir", write, "transitions_dir")


def logged_csv() -> str:
    return file_once("lcsv", lambda p: logged_df().to_csv(p, index=False), "transitions.csv")


def forward_tables():
    """docs/rl.md: ICP gives {x1}, the check flags the reward, a forward step takes x2."""
    from icp_rl.rl import TransitionTable

    g = rng(0)
    tables = []
    for e, s in enumerate((0.5, 1.0, 2.0)):
        x1, x2_clean, x3 = s * g.normal(size=600), g.normal(size=600), g.normal(size=600)
        x2 = x2_clean + 0.05 * g.normal(size=600)
        x4 = x2 + x3 + 0.01 * g.normal(size=600)
        copy = (0.5, 1.0, 2.0)[e] * x2_clean
        x = np.column_stack([x1, x2, x3, x4, copy])
        nxt = g.normal(size=x.shape) + np.outer(0.5 * x1, [1, 0, 0, 0, 0])
        tables.append(TransitionTable(x, np.zeros((600, 0)), x1 + 0.5 * x2_clean
                                      + g.normal(size=600), nxt, environment=e))
    return tables


def pendulum_like_tables(n: int = 150):
    """docs/rl.md's deterministic pendulum-like dynamics with an environment-id column."""
    from icp_rl.rl import TransitionTable

    g = rng(0)
    tables = []
    for e, s in enumerate((0.5, 1.0, 2.0)):
        th, w = g.uniform(-1, 1, size=(2, n)) * s
        a = g.uniform(-1, 1, size=(n, 1)) * s
        w2 = w + 0.1 * (a[:, 0] - np.sin(th))
        nxt = np.column_stack([th + 0.1 * w2, w2, np.full(n, e)])
        obs = np.column_stack([th, w, np.full(n, e)])
        tables.append(TransitionTable(obs, a, -(th ** 2 + 0.1 * w ** 2), nxt, environment=e,
                                      state_names=("theta", "omega", "id")))
    return tables


def irrelevance_tables():
    """docs/rl.md's model-irrelevance example: x2' needs x3."""
    from icp_rl.rl import TransitionTable

    g = rng(0)
    tables = []
    for e in range(3):
        x = g.normal(size=(400, 3)) * (1 + e)
        nxt = np.column_stack([x[:, 0] + g.normal(size=400),
                               x[:, 0] + x[:, 2] + g.normal(size=400),
                               g.normal(size=400)])
        tables.append(TransitionTable(x, np.zeros((400, 0)), x[:, 1], nxt, environment=e))
    return tables


def table_digest(t) -> dict:
    """A TransitionTable in a few numbers: names, sizes, accounting, sums, first rows."""
    return {"len": len(t), "state_names": list(t.state_names),
            "action_names": list(t.action_names),
            "environments": [str(x) for x in pd.unique(np.asarray(t.environment_labels,
                                                                 dtype=object))],
            "accounting": {k: int(v) for k, v in dict(t.accounting).items()},
            "obs_sum": t.observations.sum(axis=0), "next_sum": t.next_observations.sum(axis=0),
            "reward_sum": float(t.rewards.sum()), "action_sum": t.actions.sum(axis=0),
            "first_obs": t.observations[:3], "first_actions": t.actions[:3],
            "terminated": int(np.sum(t.terminated)), "truncated": int(np.sum(t.truncated))}


# --------------------------------------------------------------------------- CLI
def run_cli(argv: list[str], outputs: tuple[str, ...] = (), main: Callable | None = None
            ) -> dict:
    """Exit code, stdout, stderr of ``icp_rl.cli.main(argv)`` and the files it wrote."""
    if main is None:
        from icp_rl.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:   # --help
            code = exc.code
    rec: dict[str, Any] = {"argv": argv, "exit_code": code, "stdout": out.getvalue(),
                           "stderr": err.getvalue()}
    files = {}
    for path in outputs:
        p = Path(path)
        if p.suffix == ".json" and p.exists():
            files[path] = json.loads(p.read_text())
        elif p.is_dir():
            files[path] = {f.name: (json.loads(f.read_text()) if f.suffix == ".json"
                                    else "written") for f in sorted(p.iterdir())}
        else:
            files[path] = "written" if p.exists() else "missing"
    if outputs:
        rec["files"] = files
    return rec


def out_path(name: str) -> str:
    d = tmp() / "out"
    d.mkdir(exist_ok=True)
    return str(d / name)


def npz_file(name: str, table, with_env: bool = True, drop: tuple[str, ...] = ()) -> str:
    def write(p: Path) -> None:
        arrays = {"observations": table.observations, "actions": table.actions,
                  "rewards": table.rewards, "next_observations": table.next_observations,
                  "terminals": table.terminated, "timeouts": table.truncated}
        if with_env:
            arrays["environment"] = np.asarray([str(x) for x in table.environment])
        for k in drop:
            arrays.pop(k)
        np.savez(p, **arrays)
    return file_once(f"npz-{name}", write, name)


# --------------------------------------------------------------------------- cases
CASES: dict[str, Callable[[], Any]] = {}


def case(name: str, fn: Callable[[], Any]) -> None:
    if name in CASES:
        raise ValueError(f"duplicate case {name}")
    CASES[name] = fn


def define_icp_cases() -> None:
    icp = icp_rl.icp
    P = {"progress": False}

    # --- input kinds
    case("icp/numpy_basic", lambda: icp(*basic(), **P))
    case("icp/numpy_four_string_envs", lambda: icp(*four(), **P))
    case("icp/lists", lambda: (lambda X, y, e: icp(X.tolist(), y.tolist(), e.tolist(), **P))(
        *four()))
    case("icp/pandas_X", lambda: (lambda X, y, e: icp(
        pd.DataFrame(X, columns=["a", "b", "c", "d"]), pd.Series(y), pd.Series(e), **P))(
        *four()))
    case("icp/pandas_categorical_env", lambda: (lambda X, y, e: icp(
        X, y, pd.Categorical(e, categories=["noise", "shift", "obs"]), **P))(*four()))
    case("icp/feature_names", lambda: icp(*basic(), feature_names=["dose", "effect"], **P))
    case("icp/dataframe_target_env", lambda: icp(frame(), target="y", environment="env", **P))
    case("icp/dataframe_predictors_subset", lambda: icp(
        frame(), target="y", environment="env", predictors=["x1", "x2", "x4"], **P))
    case("icp/dataframe_covariates", lambda: icp(
        frame(), target="y", environment="env", predictors=["x1", "x3", "x4"],
        covariates=["x2"], **P))
    case("icp/dataframe_batch_rows", lambda: icp(
        frame(), target="y", environment="env", batch_rows=37, **P))
    case("icp/dataframe_exact", lambda: icp(
        frame(), target="y", environment="env", test="exact", **P))
    case("icp/dataframe_max_set_size", lambda: icp(
        frame(), target="y", environment="env", max_set_size=2, **P))
    case("icp/parquet_file", lambda: icp(parquet_file(), target="y", environment="env", **P))
    case("icp/parquet_file_path_object", lambda: icp(
        Path(parquet_file()), target="y", environment="env", batch_rows=100, **P))
    case("icp/parquet_dir", lambda: icp(parquet_dir(), target="y", environment="env", **P))
    case("icp/parquet_glob", lambda: icp(parquet_dir() + "/*.parquet", target="y",
                                          environment="env", **P))

    def pa_dataset():
        import pyarrow.dataset as ds

        return icp(ds.dataset(parquet_dir(), format="parquet"), target="y",
                   environment="env", **P)
    case("icp/pyarrow_dataset", pa_dataset)

    def dask_frame():
        import dask.dataframe as dd

        return icp(dd.from_pandas(frame(), npartitions=4), target="y", environment="env",
                   **P)
    case("icp/dask_dataframe", dask_frame)

    def dask_arrays():
        import dask.array as da

        X, y, env = four()
        return icp(da.from_array(X, chunks=(101, 2)), da.from_array(y, chunks=90), env,
                   feature_names=["x1", "x2", "x3", "x4"], **P)
    case("icp/dask_arrays", dask_arrays)

    def dask_arrays_default_names():
        import dask.array as da

        X, y, env = basic()
        return icp(da.from_array(X, chunks=(250, 2)), da.from_array(y, chunks=250), env,
                   max_set_size=1, **P)
    case("icp/dask_arrays_default_names", dask_arrays_default_names)

    def table_file(name, df):
        path = tmp() / name
        df.to_parquet(path, index=False)
        return str(path)

    def hostile_table(transform, name):
        def run():
            df = frame()
            cols = ["x1", "x2", "x3", "x4", "y"]
            df[cols] = transform(df[cols].to_numpy())
            return icp(table_file(name, df), target="y", environment="env", **P)
        return run
    case("icp/parquet_hostile_offset_1e13", hostile_table(lambda a: a + 1e13, "off.parquet"))
    case("icp/parquet_hostile_scale_1e155", hostile_table(lambda a: a * 1e155, "big.parquet"))
    case("icp/parquet_hostile_scale_1e-160", hostile_table(lambda a: a * 1e-160,
                                                           "small.parquet"))

    def table_collinear():
        df = frame()
        df["x4"] = df["x1"] + 1e-8 * rng(21).normal(size=len(df))
        return icp(df, target="y", environment="env", **P)
    case("icp/dataframe_hostile_collinear_1e8", table_collinear)

    def table_imbalanced():
        g = rng(12)
        env = np.r_[np.zeros(5, int), np.ones(10000, int)]
        x1 = g.normal(size=10005) + 2 * env
        y = x1 + g.normal(size=10005)
        df = pd.DataFrame({"x1": x1, "x2": y + g.normal(size=10005), "y": y, "e": env})
        return icp(df, target="y", environment="e", **P)
    case("icp/dataframe_hostile_5_rows_vs_10000", table_imbalanced)
    case("icp/parquet_exact_covariates_candidates", lambda: icp(
        parquet_file(), target="y", environment="env", predictors=["x1", "x3", "x4"],
        covariates=["x2"], candidates=["x1", "x3"], test="exact", **P))
    case("icp/parquet_stop_if_empty_gof", lambda: icp(
        parquet_dir(), target="y", environment="env", stop_if_empty=True, gof=0.2, **P))

    def table_preselection():
        X, y, env = wide()
        df = pd.DataFrame(X, columns=[f"v{j}" for j in range(X.shape[1])])
        df["y"], df["env"] = y, env
        return icp(df, target="y", environment="env", preselection="lasso",
                   max_preselected=3, **P)
    case("icp/dataframe_preselection_lasso", table_preselection)
    case("icp/error_glob_no_match", lambda: icp(str(tmp() / "none-*.parquet"), target="y",
                                                environment="env", **P))
    case("icp/error_csv_path_as_X", lambda: icp(csv_file(), target="y", environment="env",
                                                **P))

    # --- outcomes and options
    case("icp/rejected_model", lambda: icp(*rejected_data(), **P))
    case("icp/empty_estimate", lambda: icp(*empty_data(), **P))
    case("icp/test_exact", lambda: icp(*four(), test="exact", **P))
    case("icp/test_robust", lambda: icp(*four(), test="robust", **P))
    case("icp/test_normal_alias", lambda: icp(*basic(), test="normal", **P))
    case("icp/test_callable", lambda: icp(
        *basic(), test=lambda a, b: float(min(1.0, abs(a.mean() - b.mean()))), **P))
    case("icp/max_set_size_1", lambda: icp(*four(), max_set_size=1, **P))
    case("icp/max_set_size_0", lambda: icp(*four(), max_set_size=0, **P))
    case("icp/stop_if_empty", lambda: icp(*empty_data(), stop_if_empty=True, **P))
    case("icp/gof_and_alpha", lambda: icp(*four(), alpha=0.2, gof=0.3, **P))
    case("icp/covariates_array", lambda: (lambda X, y, e: icp(
        X[:, [0, 2, 3]], y, e, covariates=X[:, [1]], **P))(*four()))
    case("icp/error_covariates_1d", lambda: (lambda X, y, e: icp(
        X[:, [0, 2, 3]], y, e, covariates=X[:, 1], **P))(*four()))
    case("icp/candidates_names", lambda: icp(*wide(), candidates=["X1", "X2", "X3"], **P))
    case("icp/candidates_indices", lambda: icp(*wide(), candidates=[0, 3, 4], **P))
    case("icp/preselection_lasso", lambda: icp(*wide(), preselection="lasso",
                                                max_preselected=4, **P))
    case("icp/preselection_boosting", lambda: icp(*wide(), preselection="boosting",
                                                   max_preselected=4, **P))
    case("icp/preselection_stability", lambda: icp(*wide(), preselection="stability",
                                                    max_preselected=4, seed=3, **P))
    case("icp/family_gaussian_on_binary", lambda: icp(*binary(), family="gaussian", **P))
    case("icp/binary_auto_logistic", lambda: icp(*binary(), **P))

    # --- hostile numerics
    def offset():
        X, y, env = four()
        return icp(X + 1e13, y + 1e13, env, **P)
    case("icp/hostile_offset_1e13", offset)

    def tiny():
        X, y, env = four()
        return icp(X * 1e-160, y * 1e-160, env, **P)
    case("icp/hostile_scale_1e-160", tiny)

    def huge():
        X, y, env = four()
        return icp(X * 1e155, y * 1e155, env, **P)
    case("icp/hostile_scale_1e155", huge)

    def mixed_scales():
        X, y, env = four()
        return icp(X * np.array([1e-160, 1.0, 1e155, 1e13]), y, env, **P)
    case("icp/hostile_mixed_column_scales", mixed_scales)

    def collinear():
        g = rng(11)
        env = np.repeat([0, 1, 2], 200)
        x1 = g.normal(size=600) + env
        x2 = x1 + 1e-8 * g.normal(size=600)  # cond(X) ~ 1e8
        y = x1 + g.normal(size=600)
        x3 = y + g.normal(size=600) + (env == 1)
        return icp(np.column_stack([x1, x2, x3]), y, env, **P)
    case("icp/hostile_near_collinear_1e8", collinear)

    def imbalanced():
        g = rng(12)
        env = np.r_[np.zeros(5, int), np.ones(10000, int)]
        x1 = g.normal(size=10005) + 2 * env
        y = x1 + g.normal(size=10005)
        x2 = y + g.normal(size=10005)
        return icp(np.column_stack([x1, x2]), y, env, **P)
    case("icp/hostile_5_rows_vs_10000", imbalanced)

    def heavy(test):
        def run():
            g = rng(13)
            env = np.repeat([0, 1, 2], 300)
            x1 = g.standard_t(1.5, size=900) + env
            y = x1 + g.standard_t(1.5, size=900)
            x2 = y + g.standard_t(1.5, size=900) + (env == 2)
            return icp(np.column_stack([x1, x2]), y, env, test=test, **P)
        return run
    case("icp/hostile_heavy_tails_approximate", heavy("approximate"))
    case("icp/hostile_heavy_tails_robust", heavy("robust"))

    def near_exact():
        g = rng(14)
        env = np.repeat([0, 1, 2], 100)
        x1 = g.normal(size=300) + env
        y = 3 * x1 + 1e-12 * g.normal(size=300)
        return icp(np.column_stack([x1, g.normal(size=300)]), y, env, **P)
    case("icp/hostile_near_exact_fit", near_exact)

    # --- bad input
    def nan_in_X():
        X, y, env = basic()
        X = X.copy()
        X[5, 1] = np.nan
        return icp(X, y, env, **P)
    case("icp/error_nan_in_X", nan_in_X)

    def inf_in_y():
        X, y, env = basic()
        y = y.copy()
        y[3] = np.inf
        return icp(X, y, env, **P)
    case("icp/error_inf_in_y", inf_in_y)
    case("icp/error_y_length", lambda: (lambda X, y, e: icp(X, y[:-1], e, **P))(*basic()))
    case("icp/error_env_length", lambda: (lambda X, y, e: icp(X, y, e[:-2], **P))(*basic()))
    case("icp/error_X_3d", lambda: (lambda X, y, e: icp(X.reshape(-1, 1, 2), y, e, **P))(
        *basic()))
    case("icp/error_y_2d", lambda: (lambda X, y, e: icp(X, np.c_[y, y], e, **P))(*basic()))
    case("icp/error_one_environment", lambda: (lambda X, y, e: icp(
        X, y, np.zeros(len(y), int), **P))(*basic()))
    case("icp/error_env_too_small", lambda: (lambda X, y, e: icp(
        X, y, np.r_[np.zeros(len(y) - 2, int), [1, 1]], **P))(*basic()))
    case("icp/error_env_nan_label", lambda: (lambda X, y, e: icp(
        X, y, np.where(np.arange(len(y)) == 7, np.nan, e.astype(float)), **P))(*basic()))
    case("icp/error_alpha_1.5", lambda: icp(*basic(), alpha=1.5, **P))
    case("icp/error_alpha_string", lambda: icp(*basic(), alpha="0.05", **P))
    case("icp/error_alpha_zero", lambda: icp(*basic(), alpha=0.0, **P))
    case("icp/error_bad_test", lambda: icp(*basic(), test="bogus", **P))
    case("icp/error_max_set_size_negative", lambda: icp(*basic(), max_set_size=-1, **P))
    case("icp/error_bad_preselection", lambda: icp(*wide(), preselection="bogus", **P))
    case("icp/error_bad_family", lambda: icp(*basic(), family="poisson", **P))
    case("icp/error_constant_y", lambda: (lambda X, y, e: icp(X, np.ones(len(y)), e, **P))(
        *basic()))
    case("icp/error_complex_X", lambda: (lambda X, y, e: icp(X + 1j, y, e, **P))(*basic()))
    case("icp/numeric_strings_X", lambda: (lambda X, y, e: icp(X.astype(str), y, e, **P))(
        *basic()))
    case("icp/error_duplicate_columns", lambda: (lambda X, y, e: icp(
        pd.DataFrame(X, columns=["a", "a"]), y, e, **P))(*basic()))
    case("icp/error_no_columns", lambda: (lambda X, y, e: icp(
        np.zeros((len(y), 0)), y, e, **P))(*basic()))
    case("icp/error_unknown_candidate", lambda: icp(*wide(), candidates=["X99"], **P))
    case("icp/error_covariates_rows", lambda: (lambda X, y, e: icp(
        X, y, e, covariates=np.ones((5, 1)), **P))(*basic()))
    case("icp/error_binary_with_covariates", lambda: (lambda X, y, e: icp(
        X, y, e, covariates=X[:, 0], **P))(*binary()))
    case("icp/error_table_unknown_target", lambda: icp(frame(), target="nope",
                                                        environment="env", **P))
    case("icp/error_table_unknown_env", lambda: icp(frame(), target="y",
                                                     environment="nope", **P))
    case("icp/error_table_unknown_predictor", lambda: icp(
        frame(), target="y", environment="env", predictors=["x1", "zz"], **P))
    case("icp/error_table_missing_environment", lambda: icp(frame(), target="y", **P))
    case("icp/error_table_with_y", lambda: icp(parquet_file(), np.zeros(3), target="y",
                                                environment="env", **P))
    case("icp/error_table_unsupported_option", lambda: icp(
        frame(), target="y", environment="env", seed=3, **P))
    case("icp/error_table_binomial", lambda: icp(frame(), target="y", environment="env",
                                                  family="binomial", **P))
    case("icp/error_table_robust", lambda: icp(frame(), target="y", environment="env",
                                                test="robust", **P))
    case("icp/error_table_text_column", lambda: icp(
        frame().assign(x4=lambda d: d["x4"].astype(str)), target="y", environment="env",
        **P))

    def pq_nan():
        df = frame()
        df.loc[17, "x2"] = np.nan
        path = tmp() / "with_nan.parquet"
        df.to_parquet(path, index=False)
        return icp(str(path), target="y", environment="env", **P)
    case("icp/error_parquet_nan", pq_nan)
    case("icp/error_parquet_missing_file", lambda: icp(
        str(tmp() / "absent.parquet"), target="y", environment="env", **P))

    def dask_bad_option():
        import dask.array as da

        X, y, env = basic()
        return icp(da.from_array(X, chunks=(250, 2)), da.from_array(y, chunks=250), env,
                   covariates=X[:, 0], **P)
    case("icp/error_dask_arrays_option", dask_bad_option)


def define_causal_cases() -> None:
    from icp_rl import causal
    from icp_rl.causal import EnvironmentMoments

    P = {"progress": False}
    case("causal.icp/numpy_four", lambda: causal.icp_from_arrays(*four(), **P))
    case("causal.icp/pandas_exact", lambda: (lambda X, y, e: causal.icp_from_arrays(
        pd.DataFrame(X, columns=list("abcd")), y, e, test="exact", **P))(*four()))
    case("causal.icp/rejected", lambda: causal.icp_from_arrays(*rejected_data(), **P))

    def moments_of(X, y, env):
        labels, codes = np.unique(env, return_inverse=True)
        return EnvironmentMoments.from_arrays(X, y, codes, len(labels)), labels, codes

    def from_moments(**kw):
        def run():
            X, y, env = four()
            mom, labels, codes = moments_of(X, y, env)
            rows = (X, y, codes) if kw.pop("with_rows", False) else None
            return causal.icp_from_moments(mom, ["X1", "X2", "X3", "X4"], list(labels),
                                           rows=rows, **P, **kw)
        return run
    case("icp_from_moments/basic", from_moments())
    case("icp_from_moments/exact", from_moments(test="exact"))
    case("icp_from_moments/robust_with_rows", from_moments(test="robust", with_rows=True))
    case("icp_from_moments/error_robust_without_rows", from_moments(test="robust"))
    case("icp_from_moments/max_set_size_stop_if_empty", from_moments(
        max_set_size=2, stop_if_empty=True))

    def from_moments_covariate():
        X, y, env = four()
        mom, labels, codes = moments_of(X[:, [0, 2, 3, 1]], y, env)
        return causal.icp_from_moments(mom, ["X1", "X3", "X4"], list(labels),
                                       n_covariates=1, **P)
    case("icp_from_moments/n_covariates", from_moments_covariate)

    def from_moments_hostile():
        X, y, env = four()
        mom, labels, _ = moments_of(X * 1e155, y * 1e155, env)
        return causal.icp_from_moments(mom, ["X1", "X2", "X3", "X4"], list(labels), **P)
    case("icp_from_moments/hostile_1e155_no_rows", from_moments_hostile)

    def from_moments_collinear():
        g = rng(11)
        env = np.repeat([0, 1, 2], 200)
        x1 = g.normal(size=600) + env
        x2 = x1 + 1e-8 * g.normal(size=600)
        y = x1 + g.normal(size=600)
        mom, labels, _ = moments_of(np.column_stack([x1, x2]), y, env)
        return causal.icp_from_moments(mom, ["X1", "X2"], list(labels), **P)
    case("icp_from_moments/hostile_collinear_no_rows", from_moments_collinear)
    case("icp_from_moments/error_names_length", lambda: (lambda X, y, e: causal.icp_from_moments(
        moments_of(X, y, e)[0], ["X1"], [0, 1, 2], **P))(*basic()))

    # --- classification ICP (binary y)
    case("classification_icp/approximate", lambda: causal.classification_icp(*binary(), **P))
    case("classification_icp/bootstrap", lambda: causal.classification_icp(
        *binary(n=80), test="bootstrap", n_bootstrap=40, seed=5, **P))
    case("classification_icp/bool_y_max_set_size", lambda: (lambda X, y, e: causal.
        classification_icp(X, y.astype(bool), e, max_set_size=1, **P))(*binary()))
    case("classification_icp/string_y", lambda: (lambda X, y, e: causal.classification_icp(
        X, np.where(y == 1, "yes", "no"), e, **P))(*binary()))
    case("classification_icp/error_not_binary", lambda: causal.classification_icp(
        *basic(), **P))

    # --- hidden ICP
    case("hidden_icp/basic", lambda: icp_rl.hidden_icp(*hidden_data()))
    case("hidden_icp/intercept_alpha", lambda: icp_rl.hidden_icp(*hidden_data(), alpha=0.05,
                                                                  intercept=True))
    case("hidden_icp/two_environments", lambda: (lambda X, y, e: icp_rl.hidden_icp(
        X[e < 2], y[e < 2], e[e < 2]))(*hidden_data()))
    case("hidden_icp/error_one_environment", lambda: (lambda X, y, e: icp_rl.hidden_icp(
        X, y, np.zeros(len(y))))(*hidden_data()))
    case("hidden_icp/error_nan", lambda: (lambda X, y, e: icp_rl.hidden_icp(
        np.where(np.arange(len(y))[:, None] == 4, np.nan, X), y, e))(*hidden_data()))

    # --- nonlinear ICP (small forests, few rows)
    def nl(test, **kw):
        def run():
            extra = {} if test == "target_prediction" else {"n_folds": 3}
            extra.update(kw)
            reg = extra.pop("regressor", small_forest())
            return icp_rl.nonlinear_icp(*nonlinear_data(), test=test, regressor=reg,
                                        progress=False, **extra)
        return run
    case("nonlinear_icp/residual_distribution", nl("residual_distribution"))
    case("nonlinear_icp/ks", nl("ks"))
    case("nonlinear_icp/target_prediction", nl("target_prediction"))
    case("nonlinear_icp/prediction_gain", nl("prediction_gain"))
    case("nonlinear_icp/no_stop_if_empty_max_set_size", nl(
        "residual_distribution", stop_if_empty=False, max_set_size=2))

    def nl_linear_regressor():
        from sklearn.linear_model import LinearRegression

        return icp_rl.nonlinear_icp(*four(n=60), regressor=LinearRegression(), n_folds=3,
                                    progress=False)
    case("nonlinear_icp/linear_regressor", nl_linear_regressor)

    def nl_covariates():
        X, y, env = nonlinear_data()
        return icp_rl.nonlinear_icp(X[:, :2], y, env, covariates=X[:, 2:], n_folds=3,
                                    regressor=small_forest(), progress=False)
    case("nonlinear_icp/covariates", nl_covariates)

    def nl_preselection():
        X, y, env = wide(n=50, p=6)
        return icp_rl.nonlinear_icp(X, y, env, preselection="random_forest",
                                    max_preselected=2, n_folds=3, regressor=small_forest(),
                                    progress=False)
    case("nonlinear_icp/preselection_random_forest", nl_preselection)
    case("nonlinear_icp/error_n_folds_with_target_prediction",
         nl("target_prediction", n_folds=3))
    case("nonlinear_icp/error_bad_test", nl("bogus"))
    case("nonlinear_icp/error_rejected_regressor", nl("ks", regressor="forest"))

    # --- invariant ancestry search
    ias = icp_rl.invariant_ancestry_search
    case("ias/four", lambda: ias(*four(), **P))
    case("ias/basic_max_set_size", lambda: ias(*basic(), max_set_size=1, **P))
    case("ias/alpha0_max_minimal_sets", lambda: ias(*four(), alpha0=0.01, max_minimal_sets=3,
                                                    **P))
    case("ias/empty_set_not_rejected", lambda: ias(*empty_data(), **P))
    case("ias/rejected_data", lambda: ias(*rejected_data(), **P))
    case("ias/candidates", lambda: ias(*wide(), candidates=["X1", "X2", "X3", "X4"], **P))
    case("ias/covariates_exact", lambda: (lambda X, y, e: ias(
        X[:, [0, 2, 3]], y, e, covariates=X[:, [1]], test="exact", **P))(*four()))
    case("ias/error_bad_alpha", lambda: ias(*four(), alpha=2, **P))

    def ias_moments(**kw):
        def run():
            X, y, env = four()
            mom, labels, codes = moments_of(X, y, env)
            rows = (X, y, codes) if kw.pop("with_rows", False) else None
            return causal.invariant_ancestry_search_from_moments(
                mom, ["X1", "X2", "X3", "X4"], list(labels), rows=rows, **P, **kw)
        return run
    case("ias_from_moments/basic", ias_moments())
    case("ias_from_moments/robust_with_rows", ias_moments(test="robust", with_rows=True))
    case("ias_from_moments/max_set_size", ias_moments(max_set_size=2))

    # --- scikit-learn selector
    def sk(X, y, env, **kw):
        est = icp_rl.ICP(**kw).fit(X, y, environments=env)
        Xa = np.asarray(X)
        return {"support": est.get_support().tolist(),
                "support_indices": est.get_support(indices=True).tolist(),
                "transform": est.transform(Xa if not hasattr(X, "columns") else X).tolist(),
                "feature_names_out": [str(c) for c in est.get_feature_names_out()],
                "pvalues_": est.pvalues_, "conf_int_": est.conf_int_,
                "model_rejected_": bool(est.model_rejected_),
                "causal_set_": sorted(est.causal_set_),
                "n_features_in_": int(est.n_features_in_),
                "result_": None if est.result_ is None else est.result_.to_dict()}
    case("sklearn_ICP/numpy", lambda: sk(*basic(n=40)))
    case("sklearn_ICP/dataframe_exact", lambda: (lambda X, y, e: sk(
        pd.DataFrame(X, columns=["a", "b", "c", "d"]), y, e, test="exact"))(*four(n=30)))
    case("sklearn_ICP/rejected", lambda: sk(*rejected_data(n=30)))
    case("sklearn_ICP/no_environments_warning", lambda: (lambda X, y, e: sk(
        X, y, None))(*basic(n=30)))
    case("sklearn_ICP/error_alpha_type", lambda: sk(*basic(n=30), alpha="x"))
    case("sklearn_ICP/error_nan", lambda: (lambda X, y, e: sk(
        np.where(np.arange(len(y))[:, None] == 2, np.nan, X), y, e))(*basic(n=30)))


def define_rl_cases() -> None:
    from icp_rl.rl import (
        TransitionLayout,
        TransitionTable,
        from_d4rl,
        from_dataframe,
        transition_moments,
    )

    sel = icp_rl.select_causal_state
    P = {"progress": False}

    # --- data in
    case("rl/collect_transitions_paper", lambda: {k: table_digest(t) for k, t in
                                                   paper_buffers().items()})
    case("rl/from_d4rl_no_next", lambda: table_digest(from_d4rl(
        {"observations": rng(0).normal(size=(6, 2)), "actions": rng(1).normal(size=(6, 1)),
         "rewards": rng(2).normal(size=6), "terminals": np.array([0, 0, 1, 0, 0, 1]),
         "timeouts": np.zeros(6)}, environment="lab")))
    case("rl/from_dataframe_episodes", lambda: table_digest(from_dataframe(
        pd.DataFrame({"pos": [0.0, 0.1, 0.3, 1.0, 1.2], "push": [1, 0, 1, 1, 0],
                      "reward": [0.0, 0.0, 1.0, 0.0, 1.0], "ep": [0, 0, 0, 1, 1],
                      "env": ["a", "a", "a", "b", "b"]}),
        state_columns=["pos"], action_columns=["push"], reward_column="reward",
        episode_column="ep", environment_column="env")))

    def moments_digest():
        tm = transition_moments(logged())
        return {"columns": list(tm.stats.columns), "labels": list(tm.labels), "n": tm.n,
                "accounting": tm.accounting,
                "sizes": tm.stats.moments.sizes,
                "pooled_raw_comoment": tm.stats.moments.pooled().raw_comoment()}
    case("rl/transition_moments_table", moments_digest)

    # --- select_causal_state: the README example and its variants
    case("select_state/paper_mapping", lambda: sel(paper_buffers(), alpha=0.05, **P))
    case("select_state/paper_faithful", lambda: sel(paper_buffers(faithful=True), **P))
    case("select_state/paper_list", lambda: sel(list(paper_buffers().values()), **P))

    def concatenated():
        return sel(TransitionTable.concatenate(list(paper_buffers().values())), **P)
    case("select_state/transition_table", concatenated)

    def single_with_envs():
        t = TransitionTable.concatenate(list(paper_buffers().values()))
        return sel(t.with_environment("_"), environments=np.asarray(t.environment), **P)
    case("select_state/single_source_environments", single_with_envs)
    case("select_state/ias", lambda: sel(paper_buffers(), method="ias", **P))
    case("select_state/on_rejected_keep_all", lambda: sel(paper_buffers(),
                                                          on_rejected="keep_all", **P))
    case("select_state/on_rejected_skip", lambda: sel(paper_buffers(), on_rejected="skip",
                                                      **P))
    case("select_state/on_rejected_raise", lambda: sel(paper_buffers(), on_rejected="raise",
                                                       **P))
    case("select_state/bonferroni_paper_no_check", lambda: sel(
        paper_buffers(), bonferroni="paper", check=False, **P))
    case("select_state/test_exact_max_set_size", lambda: sel(
        paper_buffers(), test="exact", max_set_size=2, **P))
    case("select_state/test_robust", lambda: sel(logged(), test="robust", **P))
    case("select_state/logged_actions_covariate", lambda: sel(logged(), **P))
    case("select_state/logged_actions_candidate", lambda: sel(logged(), actions="candidate",
                                                              **P))
    case("select_state/logged_actions_ignore_every_2", lambda: sel(
        logged(), actions="ignore", every=2, **P))
    case("select_state/forward_step", lambda: sel(forward_tables(), **P))
    case("select_state/dataframe_layout", lambda: sel(logged_df(), **P))
    case("select_state/parquet_file", lambda: sel(logged_parquet(), **P))
    case("select_state/parquet_dir", lambda: sel(logged_parquet_dir(), **P))
    case("select_state/parquet_glob_ias", lambda: sel(logged_parquet_dir() + "/t-*.parquet",
                                                      method="ias", **P))

    def pa_dataset():
        import pyarrow.dataset as ds

        return sel(ds.dataset(logged_parquet_dir(), format="parquet"), **P)
    case("select_state/pyarrow_dataset", pa_dataset)

    def dask_frame():
        import dask.dataframe as dd

        return sel(dd.from_pandas(logged_df(), npartitions=5), **P)
    case("select_state/dask_dataframe", dask_frame)
    case("select_state/transition_moments", lambda: sel(transition_moments(logged()), **P))

    def custom_layout():
        df = logged_df().rename(columns=lambda c: c.replace("obs_", "s_").replace(
            "environment", "domain"))
        tm = transition_moments(df, layout=TransitionLayout(obs_prefix="s_",
                                                            next_prefix="next_s_",
                                                            environment="domain"))
        return sel(tm, **P)
    case("select_state/transition_moments_custom_layout", custom_layout)
    case("select_state/nonlinear_small", lambda: sel(pendulum_like_tables(), model="nonlinear",
                                                     **P))

    def nonlinear_regressor():
        from sklearn.linear_model import LinearRegression

        return sel(pendulum_like_tables(100), model=LinearRegression(), on_rejected="skip",
                   check=False, **P)
    case("select_state/nonlinear_regressor_linear", nonlinear_regressor)

    # --- errors
    case("select_state/error_single_without_environments", lambda: sel(
        logged().with_environment("_").observations, **P))
    case("select_state/error_environments_length", lambda: sel(
        logged(), environments=np.zeros(5), **P))
    case("select_state/error_environments_with_mapping", lambda: sel(
        paper_buffers(), environments=np.zeros(5), **P))
    case("select_state/error_empty_mapping", lambda: sel({}, **P))
    case("select_state/error_bad_on_rejected", lambda: sel(logged(), on_rejected="bogus",
                                                           **P))
    case("select_state/error_bad_method", lambda: sel(logged(), method="bogus", **P))
    case("select_state/error_bad_alpha", lambda: sel(logged(), alpha=-1, **P))
    case("select_state/error_ias_preselection", lambda: sel(
        logged(), method="ias", preselection="lasso", **P))
    case("select_state/error_state_named_reward", lambda: sel(TransitionTable(
        rng(0).normal(size=(30, 2)), np.zeros((30, 0)), rng(1).normal(size=30),
        rng(2).normal(size=(30, 2)), environment=np.repeat([0, 1], 15),
        state_names=("reward", "x")), **P))
    case("select_state/error_parquet_nonlinear", lambda: sel(logged_parquet(),
                                                             model="nonlinear", **P))
    case("select_state/error_parquet_robust", lambda: sel(logged_parquet(), test="robust",
                                                          **P))
    case("select_state/error_dataframe_missing_next", lambda: sel(
        logged_df().drop(columns="next_obs_x2"), **P))

    def hostile_logged():
        t = logged()
        return sel(TransitionTable(t.observations + 1e13, t.actions, t.rewards,
                                   t.next_observations + 1e13,
                                   environment=t.environment, episode=t.episode), **P)
    case("select_state/hostile_offset_1e13", hostile_logged)

    def pq_missing_next():
        path = tmp() / "missing_next.parquet"
        logged_df().drop(columns="next_obs_x2").to_parquet(path, index=False)
        return sel(str(path), **P)
    case("select_state/error_parquet_missing_next", pq_missing_next)

    def dask_nan():
        import dask
        import dask.dataframe as dd

        bad = logged_df().copy()
        bad.loc[bad.index[-3], "obs_x3"] = np.nan
        with dask.config.set(scheduler="threads"):
            return sel(dd.from_pandas(bad, npartitions=3), **P)
    case("select_state/error_dask_nan", dask_nan)

    def dask_text():
        import dask.dataframe as dd

        return sel(dd.from_pandas(logged_df().astype({"obs_x1": str}), npartitions=2), **P)
    case("select_state/error_dask_text_column", dask_text)

    def transform_and_frame():
        r = sel(paper_buffers(), **P)
        frame_ = r.summary_frame().reset_index()
        return {"transform_first_rows": r.transform(paper_buffers()["train_0"])[:4],
                "transform_array": r.transform(np.arange(6.0).reshape(2, 3)),
                "summary_frame": frame_.to_dict(orient="list"),
                "graph_nodes": list(r.graph.nodes(data=True)),
                "graph_edges": [[u, v, {k: a[k] for k in sorted(a)}]
                                for u, v, a in r.graph.edges(data=True)]}
    case("select_state/transform_summary_frame_graph", transform_and_frame)
    case("select_state/error_transform_shape", lambda: sel(paper_buffers(), **P).transform(
        np.zeros((3, 2))))

    def report():
        from icp_rl.rl import collect_transitions
        from icp_rl.rl.envs import paper_linear_test_env

        r = sel(paper_buffers(), **P)
        heldout = [collect_transitions(paper_linear_test_env(v), None, 300, seed=10 + i,
                                       environment=f"x3={v}")
                   for i, v in enumerate((0.0, 100.0))]
        return r.generalization_report(list(paper_buffers().values()), heldout)
    case("select_state/generalization_report", report)

    # --- model irrelevance
    mi = icp_rl.model_irrelevance_test
    case("model_irrelevance/rejected", lambda: mi(irrelevance_tables(), ["x1", "x2"]))
    case("model_irrelevance/not_rejected", lambda: mi(irrelevance_tables(), ["x1", "x2", "x3"]))
    case("model_irrelevance/indices_ignore_actions", lambda: mi(logged(), [0, 1],
                                                                actions="ignore", alpha=0.01))
    case("model_irrelevance/empty_state", lambda: mi(irrelevance_tables(), []))
    case("model_irrelevance/nonlinear", lambda: mi(pendulum_like_tables(100),
                                                   ["theta", "omega"], model="nonlinear"))
    case("model_irrelevance/error_unknown_name", lambda: mi(irrelevance_tables(), ["x9"]))
    case("model_irrelevance/error_repeated", lambda: mi(irrelevance_tables(), [0, 0]))
    case("model_irrelevance/error_out_of_range", lambda: mi(irrelevance_tables(), [5]))


def define_bounds_cases() -> None:
    def exact(phi):
        def run():
            from icp_rl.abstractions.bounds import exact_bounds
            from icp_rl.rl.envs.finite import FiniteBlockMDP

            mdp = FiniteBlockMDP.random_factored(n_variables=2, n_noise=1, seed=0)
            return exact_bounds(mdp, phi, ["train1", "train2"], "test", method="auto")
        return run
    case("bounds/exact_causal", exact([0, 1]))
    case("bounds/exact_missing_s2", exact([0]))
    case("bounds/exact_spurious", exact([0, 2]))

    def estimated():
        from icp_rl.abstractions.bounds import generalization_report
        from icp_rl.rl import TransitionTable

        g = rng(0)

        def env(label, factor, n=300):
            x1 = g.normal(size=n)
            a = g.normal(size=(n, 1))
            nxt1 = 0.5 * x1 + a[:, 0]
            obs = np.column_stack([x1, factor * x1])
            nxt = np.column_stack([nxt1, factor * nxt1])
            return TransitionTable(obs, a, 2 * x1, nxt, environment=label)
        train = [env("1x", 1.0), env("2x", 2.0)]
        return generalization_report([1], train, [env("3x", 3.0)])
    case("bounds/generalization_report_spurious", estimated)


def define_cli_cases() -> None:
    # --- icp-rl icp
    case("cli/icp_csv", lambda: run_cli(["icp", csv_file(), "--target", "y", "--env", "env",
                                         "--quiet"]))

    def icp_json():
        out = out_path("icp.json")
        return run_cli(["icp", csv_file(), "--target", "y", "--env", "env", "--json", out,
                        "--test", "exact", "--max-set-size", "2", "--alpha", "0.1"], (out,))
    case("cli/icp_csv_json_exact", icp_json)

    def icp_plot():
        out = out_path("icp.png")
        return run_cli(["icp", csv_file(), "--target", "y", "--env", "env", "--plot", out,
                        "--predictors", "x1", "x2", "--test", "robust"], (out,))
    case("cli/icp_csv_plot_predictors_robust", icp_plot)
    case("cli/icp_csv_preselection", lambda: run_cli(
        ["icp", csv_file(), "--target", "y", "--env", "env", "--preselection", "lasso",
         "--max-preselected", "2"]))
    case("cli/icp_parquet_file", lambda: run_cli(["icp", parquet_file(), "--target", "y",
                                                  "--env", "env", "--batch-rows", "50"]))

    def icp_pq_dir_json():
        out = out_path("icp_dir.json")
        return run_cli(["icp", parquet_dir(), "--target", "y", "--env", "env", "--json", out],
                       (out,))
    case("cli/icp_parquet_dir_json", icp_pq_dir_json)
    case("cli/icp_parquet_glob", lambda: run_cli(["icp", parquet_dir() + "/*.parquet",
                                                  "--target", "y", "--env", "env"]))
    case("cli/icp_error_missing_file", lambda: run_cli(
        ["icp", str(tmp() / "nope.csv"), "--target", "y", "--env", "env"]))
    case("cli/icp_error_missing_column", lambda: run_cli(
        ["icp", csv_file(), "--target", "Y", "--env", "env"]))
    case("cli/icp_error_target_is_env", lambda: run_cli(
        ["icp", csv_file(), "--target", "env", "--env", "env"]))
    case("cli/icp_error_predictor_is_target", lambda: run_cli(
        ["icp", csv_file(), "--target", "y", "--env", "env", "--predictors", "x1", "y"]))
    case("cli/icp_error_bad_alpha", lambda: run_cli(
        ["icp", csv_file(), "--target", "y", "--env", "env", "--alpha", "1.5"]))
    case("cli/icp_error_alpha_not_finite", lambda: run_cli(
        ["icp", csv_file(), "--target", "y", "--env", "env", "--alpha", "nan"]))
    case("cli/icp_error_usage_missing_target", lambda: run_cli(["icp", csv_file(), "--env",
                                                                "env"]))
    case("cli/icp_error_max_preselected_alone", lambda: run_cli(
        ["icp", csv_file(), "--target", "y", "--env", "env", "--max-preselected", "3"]))

    def icp_text_column():
        path = tmp() / "text.csv"
        frame().assign(x4=lambda d: np.where(d["x4"] > 0, "hi", "lo")).to_csv(path,
                                                                            index=False)
        return run_cli(["icp", str(path), "--target", "y", "--env", "env"])
    case("cli/icp_error_text_column", icp_text_column)

    def icp_unknown_format():
        path = tmp() / "data.xlsx"
        path.write_text("x")
        return run_cli(["icp", str(path), "--target", "y", "--env", "env"])
    case("cli/icp_error_unknown_format", icp_unknown_format)

    def icp_empty_csv():
        path = tmp() / "empty.csv"
        path.write_text("x1,y,env\n")
        return run_cli(["icp", str(path), "--target", "y", "--env", "env"])
    case("cli/icp_error_header_only_csv", icp_empty_csv)

    # --- icp-rl select-state
    def ss_csv_json():
        out = out_path("state.json")
        return run_cli(["select-state", logged_csv(), "--env", "environment", "--json", out,
                        "--quiet"], (out,))
    case("cli/select_state_csv_json", ss_csv_json)
    case("cli/select_state_parquet_streamed", lambda: run_cli(
        ["select-state", logged_parquet(), "--env", "environment", "--batch-rows", "128"]))
    case("cli/select_state_parquet_dir_ias", lambda: run_cli(
        ["select-state", logged_parquet_dir(), "--env", "environment", "--method", "ias"]))
    case("cli/select_state_parquet_every_2", lambda: run_cli(
        ["select-state", logged_parquet(), "--env", "environment", "--every", "2",
         "--actions", "candidate", "--bonferroni", "paper", "--on-rejected", "keep_all"]))

    def ss_plot():
        out = out_path("graph.png")
        return run_cli(["select-state", logged_csv(), "--env", "environment", "--plot", out,
                        "--test", "exact", "--max-set-size", "2"], (out,))
    case("cli/select_state_csv_plot_exact", ss_plot)

    def ss_no_next():
        path = tmp() / "no_next.csv"
        df = logged_df()
        df.drop(columns=[c for c in df.columns if c.startswith("next_obs_")]).to_csv(
            path, index=False)
        return run_cli(["select-state", str(path), "--env", "environment", "--no-next"])
    case("cli/select_state_no_next", ss_no_next)

    def paper_table():
        from icp_rl.rl import TransitionTable

        return cached("paper_table", lambda: TransitionTable.concatenate(
            list(paper_buffers().values())))
    case("cli/select_state_npz_labelled", lambda: run_cli(
        ["select-state", npz_file("paper.npz", paper_table())]))

    def ss_npz_sources():
        paths = [npz_file(f"{k}.npz", t, with_env=False) for k, t in paper_buffers().items()]
        return run_cli(["select-state", *paths, "--on-rejected", "skip"])
    case("cli/select_state_npz_one_per_environment", ss_npz_sources)

    def ss_npz_env_labels():
        paths = [npz_file(f"{k}.npz", t, with_env=False) for k, t in paper_buffers().items()]
        return run_cli(["select-state", *paths, "--env-label", "a", "--env-label", "b",
                        "--env-label", "c"])
    case("cli/select_state_npz_env_labels", ss_npz_env_labels)
    case("cli/select_state_error_npz_without_labels", lambda: run_cli(
        ["select-state", npz_file("train_0.npz", paper_buffers()["train_0"],
                                  with_env=False)]))
    case("cli/select_state_error_npz_missing_array", lambda: run_cli(
        ["select-state", npz_file("broken.npz", paper_table(), drop=("rewards",))]))
    case("cli/select_state_error_csv_without_env", lambda: run_cli(
        ["select-state", logged_csv()]))
    case("cli/select_state_error_table_option_on_npz", lambda: run_cli(
        ["select-state", npz_file("paper.npz", paper_table()), "--reward", "r"]))
    case("cli/select_state_error_two_tables", lambda: run_cli(
        ["select-state", logged_csv(), logged_csv(), "--env", "environment"]))
    def sb3_buffer(name, label_offset):
        def write(p: Path) -> None:
            import gymnasium as gym
            from stable_baselines3.common.buffers import ReplayBuffer
            from stable_baselines3.common.save_util import save_to_pkl

            g = rng(30 + label_offset)
            space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
            buffer = ReplayBuffer(64, space, gym.spaces.Box(-1, 1, shape=(1,)),
                                  device="cpu")
            obs = g.normal(size=(1, 2)).astype(np.float32)
            for t in range(50):
                a = g.uniform(-1, 1, size=(1, 1)).astype(np.float32)
                nxt = (np.array([[0.9, 0.0], [0.5, 0.5]], np.float32) @ obs.T).T \
                    + a * (1 + label_offset) + g.normal(size=(1, 2)).astype(np.float32)
                buffer.add(obs, nxt, a, np.array([float(obs[0, 1])]),
                           np.array([t % 25 == 24]), [{}])
                obs = nxt
            save_to_pkl(p, buffer, verbose=0)
        return file_once(f"sb3-{name}", write, name)
    case("cli/select_state_sb3_pickles", lambda: run_cli(
        ["select-state", sb3_buffer("b0.pkl", 0), sb3_buffer("b1.pkl", 1), "--trust-pickle",
         "--env-label", "slow", "--env-label", "fast"]))
    case("cli/select_state_error_pickle_untrusted", lambda: run_cli(
        ["select-state", str(tmp() / "buffer.pkl")]))
    case("cli/select_state_error_unknown_source", lambda: run_cli(
        ["select-state", "no-such-dataset-id-for-snapshot/v0"]))
    case("cli/select_state_on_rejected_raise", lambda: run_cli(
        ["select-state", logged_csv(), "--env", "environment", "--on-rejected", "raise"]))
    case("cli/select_state_error_bad_every", lambda: run_cli(
        ["select-state", logged_csv(), "--env", "environment", "--every", "0"]))

    # --- demo, help, usage
    def demo():
        out = str(tmp() / "demo_out")
        return run_cli(["demo", "--seeds", "1", "--quiet", "--out", out], (out,))
    case("cli/demo_one_seed", demo)
    case("cli/help", lambda: run_cli(["--help"]))
    case("cli/icp_help", lambda: run_cli(["icp", "--help"]))
    case("cli/select_state_help", lambda: run_cli(["select-state", "--help"]))
    case("cli/error_no_command", lambda: run_cli([]))
    case("cli/error_unknown_command", lambda: run_cli(["fit"]))

    def demo_icp(argv):
        from icp_rl.demo import main

        return lambda: run_cli(argv, main=main)
    case("demo_main/icp_example", demo_icp(["--icp", "--n", "100", "--seed", "2"]))
    case("demo_main/error_mixed_options", demo_icp(["--icp", "--seeds", "2"]))


def define_kernel_cases() -> None:
    """Last: loading the compiled kernels changes the engine of every later search."""
    from icp_rl.causal import load_compiled_kernels

    P = {"progress": False}

    def compiled(fn):
        def run():
            active = load_compiled_kernels()
            rec = as_record(fn())
            rec["_kernels_active"] = active
            return rec
        return run
    case("kernels/icp_four", compiled(lambda: icp_rl.icp(*four(), **P)))
    case("kernels/icp_wide", compiled(lambda: icp_rl.icp(*wide(), **P)))
    case("kernels/icp_hostile_1e155", compiled(lambda: (lambda X, y, e: icp_rl.icp(
        X * 1e155, y * 1e155, e, **P))(*four())))
    case("kernels/select_state_logged", compiled(lambda: icp_rl.select_causal_state(
        logged(), **P)))


define_icp_cases()
define_causal_cases()
define_rl_cases()
define_bounds_cases()
define_cli_cases()
define_kernel_cases()


# --------------------------------------------------------------------------- record/compare
def meta() -> dict:
    import importlib.metadata as md

    versions = {}
    for pkg in ("numpy", "scipy", "pandas", "pyarrow", "dask", "scikit-learn", "numba",
                "gymnasium", "networkx", "statsmodels", "POT", "matplotlib",
                "stable-baselines3"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {"python": sys.version.split()[0], "versions": versions,
            "icp_rl": icp_rl.__version__, "n_cases": len(CASES)}


def select(pattern: str | None) -> list[str]:
    names = [n for n in CASES if pattern is None or fnmatch.fnmatchcase(n, pattern)]
    if not names:
        raise SystemExit(f"no case matches {pattern!r}")
    return names


def compute(names: list[str], verbose: bool = False) -> dict[str, Any]:
    out = {}
    try:
        for name in names:
            start = time.perf_counter()
            out[name] = run_case(CASES[name])
            if verbose:
                print(f"  {time.perf_counter() - start:6.2f} s  {name}", file=sys.stderr)
    finally:
        cleanup_tmp()
        _FILES.clear()
        _CACHE.clear()
    return out


def dump(data: dict) -> str:
    return json.dumps(data, sort_keys=True, indent=1, allow_nan=False) + "\n"


def differences(old: Any, new: Any, path: str = "", limit: int = 3) -> list[str]:
    """The first ``limit`` differences between two JSON values, as 'path: old -> new'."""
    found: list[str] = []

    def short(v: Any) -> str:
        text = json.dumps(v, sort_keys=True)
        return text if len(text) <= 160 else text[:157] + "..."

    def walk(a: Any, b: Any, p: str) -> None:
        if len(found) >= limit:
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if k not in a:
                    found.append(f"{p}/{k}: (absent) -> {short(b[k])}")
                elif k not in b:
                    found.append(f"{p}/{k}: {short(a[k])} -> (absent)")
                else:
                    walk(a[k], b[k], f"{p}/{k}")
                if len(found) >= limit:
                    return
        elif isinstance(a, list) and isinstance(b, list):
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"{p}[{i}]")
                if len(found) >= limit:
                    return
            if len(a) != len(b):
                found.append(f"{p}: length {len(a)} -> {len(b)}")
        elif isinstance(a, str) and isinstance(b, str) and a != b and "\n" in a + b:
            la, lb = a.splitlines(), b.splitlines()
            k = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y),
                     min(len(la), len(lb)))
            found.append(f"{p} line {k + 1}: {short(la[k] if k < len(la) else None)} -> "
                         f"{short(lb[k] if k < len(lb) else None)}")
        elif type(a) is not type(b) or a != b:
            found.append(f"{p or '/'}: {short(a)} -> {short(b)}")

    walk(old, new, path)
    return found


def cmd_record(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    names = select(args.cases)
    data = compute(names, args.verbose)
    data["_meta"] = meta()
    text = dump(data)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"recorded {len(names)} cases into {out} ({len(text.encode()) / 1e6:.2f} MB) in "
          f"{time.perf_counter() - start:.1f} s")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    baseline = json.loads(Path(args.baseline).read_text())
    old_meta = baseline.pop("_meta", {})
    names = select(args.cases)
    if args.cases is not None:
        baseline = {k: v for k, v in baseline.items() if fnmatch.fnmatchcase(k, args.cases)}
    new = compute(names, args.verbose)
    new_meta = meta()
    if old_meta.get("versions") != new_meta["versions"] or \
            old_meta.get("python") != new_meta["python"]:
        print("warning: library versions differ from the baseline's; floating-point "
              "differences may come from them:")
        for d in differences({"python": old_meta.get("python"),
                              "versions": old_meta.get("versions")},
                             {"python": new_meta["python"],
                              "versions": new_meta["versions"]}, limit=20):
            print(f"  {d}")
    same = different = missing = 0
    for name in names + sorted(set(baseline) - set(names)):
        if name not in baseline:
            print(f"{name}: NEW (not in the baseline)")
            missing += 1
        elif name not in new:
            print(f"{name}: MISSING (in the baseline, no longer a case)")
            missing += 1
        elif baseline[name] == new[name] and dump(baseline[name]) == dump(new[name]):
            print(f"{name}: same")
            same += 1
        else:
            different += 1
            print(f"{name}: DIFFERENT")
            for d in differences(baseline[name], new[name]):
                print(f"    {d}")
    print(f"{same} same, {different} different, {missing} missing/new "
          f"({time.perf_counter() - start:.1f} s)")
    return 0 if different == 0 and missing == 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="behaviour_snapshot.py",
                                     description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="run every case and write the snapshot")
    r.add_argument("--out", default=str(DEFAULT_BASELINE))
    c = sub.add_parser("compare", help="run every case and compare with the snapshot")
    c.add_argument("--baseline", default=str(DEFAULT_BASELINE))
    for p in (r, c):
        p.add_argument("--cases", help="only the cases matching this fnmatch pattern")
        p.add_argument("--verbose", action="store_true", help="time of each case on stderr")
    sub.add_parser("list", help="print the case names")
    args = parser.parse_args(argv)
    if args.command == "list":
        print("\n".join(CASES))
        return 0
    return cmd_record(args) if args.command == "record" else cmd_compare(args)


if __name__ == "__main__":
    raise SystemExit(main())
