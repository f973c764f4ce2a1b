"""Readers behind the ``icp-rl`` command line: tables (CSV read here; Parquet files,
directories and globs recognised and streamed by
[`icp_rl.io.open_source`][icp_rl.io.open_source]), and for ``select-state`` .npz
archives, local Minari datasets and Stable-Baselines3 replay-buffer files, each turned into
a TransitionTable (and, where the source carries them, one environment label per
transition).

Several tables on one command line are one table per environment
([`table_members`][icp_rl.cli_sources.table_members]): the mapping ``{label: table}`` that
every entry point reads, labelled by ``--env-label`` or the file names.

Every failure is an [`InputError`][icp_rl.cli_sources.InputError] naming the source and what
to do, never a traceback from numpy, zipfile or pickle.
"""

from __future__ import annotations

import pickle
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .io.kinds import open_source, recognise

__all__ = ["InputError", "load_npz", "local_minari_dataset", "load_sb3_buffer",
           "PICKLE_SUFFIXES", "is_parquet", "is_table", "read_table", "table_label",
           "table_members"]

#: Suffixes of Stable-Baselines3's ``save_replay_buffer`` files (pickles).
PICKLE_SUFFIXES = (".pkl", ".pickle")

_SAVEZ_HINT = ("write it with numpy.savez(path, observations=..., actions=..., rewards=..., "
               "next_observations=..., terminals=..., timeouts=..., environment=...)")


class InputError(Exception):
    """Bad input: reported as one line with exit status 2."""


def is_parquet(path: str) -> bool:
    """A Parquet file, directory or glob: what ``icp_rl.io.open_source`` streams.

    Examples
    --------
    >>> is_parquet("logs/*.parquet"), is_parquet("data.csv")
    (True, False)
    """
    kind = recognise(path, nested=False)
    return kind is not None and kind.name == "parquet"


def is_table(path: str) -> bool:
    """A CSV or Parquet table (a file, a directory or a glob of Parquet files)."""
    return "".join(Path(path).suffixes[-2:]).lower().endswith(
        (".csv", ".csv.gz", ".txt", ".parquet", ".pq")) or is_parquet(path)


def read_table(path: str) -> pd.DataFrame:
    """A CSV file, or every row of a Parquet file / directory / glob, in memory."""
    p = Path(path)
    if is_parquet(path):  # a file, directory or glob, read batch by batch
        try:
            return open_source(path).to_frame()
        except ImportError as exc:
            raise InputError("reading Parquet needs pyarrow: pip install icp_rl[io]") from exc
    if not p.exists():
        raise InputError(f"{path}: no such file")
    suffix = "".join(p.suffixes[-2:]).lower()
    if suffix.endswith((".parquet", ".pq")):
        try:
            return pd.read_parquet(p)
        except ImportError as exc:
            raise InputError("reading Parquet needs pyarrow: pip install icp_rl[io]") from exc
    if suffix.endswith((".csv", ".csv.gz", ".txt")):
        try:
            df = pd.read_csv(p)
        except pd.errors.EmptyDataError:
            raise InputError(f"{path} is empty: expected a header row and data rows") from None
        if df.empty:
            raise InputError(f"{path} has a header but no data rows")
        return df
    raise InputError(f"{path}: unknown format (use .csv, .csv.gz, .parquet or .npz)")


def table_label(path: str) -> str:
    """The environment label of a table named on the command line: its file (or
    directory) name without suffixes.

    Examples
    --------
    >>> table_label("logs/g8.parquet"), table_label("runs/h1/"), table_label("b.csv.gz")
    ('g8', 'h1', 'b')
    """
    stem = Path(path).name.split(".")[0]
    if not stem or set("*?[") & set(stem):
        raise InputError(f"{path}: a glob has no name to label its environment by; give "
                         "one --env-label per table")
    return stem


def table_members(paths: list[str], env_labels: list[str] | None) -> dict[str, Any]:
    """``{label: table}`` for several tables, one per environment: a Parquet path stays a
    path (``open_source`` streams it), a CSV file is read into a DataFrame. The labels are
    ``env_labels`` (one per table, in order) or the file names."""
    labels = list(env_labels or [])
    if labels and len(labels) != len(paths):
        raise InputError(f"--env-label was given {len(labels)} time(s) for {len(paths)} "
                         "tables; give one label per table, in order (or none: the file "
                         "names label them)")
    labels = labels or [table_label(p) for p in paths]
    if len(set(labels)) < len(labels):
        raise InputError(f"sources would share an environment label ({labels}); give each "
                         "its own with --env-label")
    return {label: path if is_parquet(path) else read_table(path)
            for label, path in zip(labels, paths)}


def load_npz(path: str) -> dict[str, np.ndarray]:
    """The named arrays of an .npz archive, read with ``allow_pickle=False``.

    Examples
    --------
    >>> import io, numpy as np
    >>> buf = io.BytesIO(); np.savez(buf, rewards=np.ones(2)); _ = buf.seek(0)
    >>> load_npz(buf)["rewards"].tolist()
    [1.0, 1.0]
    """
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (EOFError, zipfile.BadZipFile, zlib.error, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npz archive (empty or truncated? "
                         f"{_reason(exc)}); {_SAVEZ_HINT}") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise InputError(f"{path} holds a single array of shape {np.shape(data)} (.npy "
                         f"format), not named arrays; {_SAVEZ_HINT}")
    arrays: dict[str, np.ndarray] = {}
    with data:
        for key in data.files:
            try:
                arrays[key] = data[key]
            except ValueError as exc:
                if "allow_pickle" in str(exc):
                    raise InputError(
                        f"{path}: array {key!r} holds Python objects, which can only be read "
                        "by unpickling (never done for .npz); save numbers, or strings as a "
                        "fixed-width array (numpy.asarray(labels, dtype=str))") from None
                raise InputError(f"{path}: array {key!r} is damaged ({_reason(exc)})") from None
            except (EOFError, zipfile.BadZipFile, zlib.error, OSError) as exc:
                raise InputError(f"{path}: array {key!r} is damaged or truncated "
                                 f"({_reason(exc)})") from None
    if not arrays:
        raise InputError(f"{path} holds no arrays; {_SAVEZ_HINT}")
    return arrays


def _reason(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def local_minari_dataset(dataset_id: str) -> Any | None:
    """The local Minari dataset ``dataset_id``, or None when minari or the dataset is absent.

    Only datasets already on disk (``minari.list_local_datasets()``, under
    ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``) are opened; nothing is downloaded.
    """
    try:
        import minari
    except ImportError:
        return None
    try:
        local = minari.list_local_datasets()
    except Exception:  # an unreadable dataset folder is reported by load_dataset below
        local = {}
    if dataset_id not in local:
        return None
    try:
        return minari.load_dataset(dataset_id, download=False)
    except Exception as exc:  # minari raises plain Exceptions for broken datasets
        raise InputError(f"Minari dataset {dataset_id!r} could not be opened "
                         f"({_reason(exc)})") from None


def load_sb3_buffer(path: str, trust_pickle: bool) -> Any:
    """A Stable-Baselines3 replay buffer saved with ``model.save_replay_buffer(path)``.

    That file is a pickle, and unpickling runs whatever code the file names; so it is read
    only with ``trust_pickle=True`` (``--trust-pickle``), for files of your own.
    """
    if not trust_pickle:
        raise InputError(
            f"{path} is a pickle (Stable-Baselines3's save_replay_buffer format); unpickling "
            "can run arbitrary code, so it is read only with --trust-pickle, for files you "
            "made yourself (or export the buffer's arrays with numpy.savez and pass the .npz)")
    if not Path(path).is_file():
        raise InputError(f"{path}: no such file")
    try:
        from stable_baselines3.common.save_util import load_from_pkl
    except ImportError:
        raise InputError("reading a Stable-Baselines3 replay buffer needs stable-baselines3 "
                         "(pip install stable-baselines3)") from None
    try:
        buffer = load_from_pkl(path)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError,
            zlib.error, OSError) as exc:
        raise InputError(f"{path}: not a readable replay-buffer pickle ({_reason(exc)})") \
            from None
    from .rl.adapters.sb3_buffer import is_sb3_buffer

    if not is_sb3_buffer(buffer):
        raise InputError(f"{path} holds a {type(buffer).__name__}, not a Stable-Baselines3 "
                         "replay buffer (observations, actions, rewards, dones, pos, full)")
    return buffer
