"""Replay buffers, transition tables and episode files as table sources of ``icp_rl.io``.

Importing ``icp_rl.rl`` registers these kinds with
[`icp_rl.io.register_source_kind`][icp_rl.io.register_source_kind], after the
built-in kinds and in this order, so that
[`icp_rl.io.open_source`][icp_rl.io.open_source] recognises every input of every
entry point (``icp_rl.icp``, ``select_causal_state``, ``model_irrelevance_test``,
``invariant_ancestry_search``, the command line) in one place:

1. ``transition_table``: a [`TransitionTable`][icp_rl.rl.TransitionTable];
2. the buffers of ``BUFFER_KINDS`` (``icp_rl.rl.adapters.dispatch``):
   ``sb3_buffer``, ``tianshou_buffer``, ``torchrl``, ``d4rl``, ``minari``, ``d3rlpy``;
3. ``hdf5_episodes``: an HDF5 file in Minari's layout (a path ending ``.h5``/``.hdf5``);
4. ``gymnasium``: an environment, recognised only to say that transitions are collected
   from it first (``collect_transitions``).

Each opens as a source in the transition layout
([`TransitionLayout`][icp_rl.rl.TransitionLayout]: ``obs_<name>``, ``action_<name>``,
``reward``, ``next_obs_<name>``, the environment column, ``episode``, ``terminated``,
``truncated``): a [`TransitionSource`][icp_rl.rl.TransitionSource] (rows in memory;
a buffer is converted by its adapter on first use) or an
[`EpisodeSource`][icp_rl.rl.EpisodeSource] (a Minari dataset or an HDF5 file, read
episode by episode). The moments of ``[state, actions, reward, next state]`` are those of
[`table_moments`][icp_rl.rl.sources.table_moments] and
[`episode_moments`][icp_rl.rl.episodes.episode_moments], bit for bit. A buffer carries no
environment labels of its own: it is labelled by its key in a mapping ``{label: buffer}``
(or by ``environments=``); a ``TransitionTable`` carries its own, and in a mapping takes its
key's.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd

from ..io.accumulate import CHUNK_ROWS, FROM_COLUMN, Accumulation, SourceMoments
from ..io.frame_source import FrameSource
from ..io.kinds import register_source_kind
from ..io.source import DataSource
from .adapters.dispatch import BUFFER_KINDS, BufferKind
from .adapters.minari_data import from_minari
from .episodes import episode_moments, hdf5_episodes
from .layout import TransitionLayout
from .moments import TransitionMoments
from .table_io import table_to_dataframe
from .transitions import TransitionTable

__all__ = ["TransitionSource", "EpisodeSource", "BufferSource", "table_moments",
           "is_hdf5_path", "register_rl_kinds", "UNLABELLED"]

_HDF5_SUFFIXES = (".h5", ".hdf5")
_NAMES = {"sb3_buffer": "the Stable-Baselines3 replay buffer",
          "tianshou_buffer": "the Tianshou replay buffer", "torchrl": "the TorchRL data",
          "d4rl": "the D4RL-style mapping", "minari": "the Minari episodes",
          "d3rlpy": "the d3rlpy dataset"}


class _Unlabelled:
    def __repr__(self) -> str:
        return "UNLABELLED"


#: The label of a buffer that carries none (it needs a key in a mapping, or environments=).
UNLABELLED: Any = _Unlabelled()


def table_moments(table: TransitionTable, chunk_rows: int = CHUNK_ROWS) -> TransitionMoments:
    """One chunked pass over a table's arrays (one chunk copied at a time).

    Examples
    --------
    >>> import numpy as np
    >>> t = TransitionTable(np.arange(8.0).reshape(4, 2), np.zeros((4, 0)), np.ones(4),
    ...                     np.ones((4, 2)), environment=["a", "b", "a", "b"])
    >>> tm = table_moments(t)
    >>> tm.labels, tm.stats.moments.sizes.tolist(), tm.table is t
    (('a', 'b'), [2, 2], True)
    """
    d, a = table.state_dim, table.action_dim
    cols = TransitionLayout().moment_columns(table.state_names, table.action_names)
    acc = Accumulation(cols)
    remap = acc.labels.codes_of(table.environment_labels)
    Z = np.empty((min(len(table), chunk_rows), 2 * d + a + 1))
    for start in range(0, len(table), chunk_rows):
        stop = min(start + chunk_rows, len(table))
        block = Z[:stop - start]
        block[:, :d] = table.observations[start:stop]
        block[:, d:d + a] = table.actions[start:stop]
        block[:, d + a] = table.rewards[start:stop]
        block[:, d + a + 1:] = table.next_observations[start:stop]
        # values were checked when the table was built
        acc.add(block, remap[table.environment_codes[start:stop]], "the table", checked=True)
    stats = acc.result()
    return TransitionMoments(
        SourceMoments(stats.moments, stats.columns, stats.labels, dict(table.accounting)),
        table.state_names, table.action_names, table)


class BufferSource(DataSource):
    """Transitions of one buffer in the transition layout (the base of
    [`TransitionSource`][icp_rl.rl.TransitionSource] and
    [`EpisodeSource`][icp_rl.rl.EpisodeSource]).

    Parameters
    ----------
    obj : object
        The buffer, table, dataset or path.
    kind, name : str
        The kind's name and the source in messages.
    label : label, optional
        The environment of every row (its key in a mapping); ``UNLABELLED`` for none.
    layout : TransitionLayout, optional
        The column names the source presents (default: the transition layout).
    environment : str, optional
        The name of the environment column (default: the layout's).
    """

    #: Whether moments of some of the transition columns come from one streamed pass over
    #: all of them (episodes) rather than from the rows' frame (tables in memory).
    streams_subsets = False

    def __init__(self, obj: Any, *, kind: str, name: str, label: Any = UNLABELLED,
                 layout: TransitionLayout | None = None, environment: str | None = None):
        layout = layout if isinstance(layout, TransitionLayout) else TransitionLayout()
        super().__init__(environment=environment or layout.environment)
        self.obj = obj
        self.kind = kind
        self.name = name
        self.label = label
        self.layout = layout

    # ------------------------------------------------------------- labels and names
    @property
    def labelled(self) -> bool:
        """Whether every row has an environment label."""
        return self.label is not UNLABELLED

    @property
    def lay(self) -> TransitionLayout:
        """The layout with this source's environment column."""
        return replace(self.layout, environment=self.environment)

    def names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(state_names, action_names)``."""
        table = self.table()
        return table.state_names, table.action_names

    def table(self) -> TransitionTable:
        """The rows, in memory (labelled ``"_"`` when the source carries no labels)."""
        raise NotImplementedError

    def transition_moments(self, batch_rows: int | None = None) -> TransitionMoments:
        """Per-environment moments of ``[state, actions, reward, next state]``."""
        raise NotImplementedError

    def as_member(self, label: Any) -> BufferSource:
        """The rows as the environment ``label`` (its key in a mapping)."""
        out = copy.copy(self)
        out.label, out._table = label, None
        return out

    def with_labels(self, environments: Any) -> TransitionSource:
        """The rows in memory with one label, or one label per row (``environments=``)."""
        table = self.table()
        labels = np.asarray(environments)
        if labels.ndim == 0:
            table = table.with_environment(labels.item())
        elif labels.shape != (len(table),):
            raise ValueError(
                f"environments has {labels.size} labels but the buffer holds {len(table)} "
                "transitions; pass one label per transition")
        else:
            table = table.with_environment(labels)
        return TransitionSource(table, kind=self.kind, name=self.name, layout=self.layout,
                                environment=self._environment)

    # ------------------------------------------------------------ the DataSource API
    @property
    def column_names(self) -> tuple[str, ...]:
        lay = self.lay
        states, actions = self.names()
        own = (lay.environment,) if self.labelled else ()
        return (*lay.moment_columns(states, actions), *own, lay.episode, lay.terminated,
                lay.truncated)

    def describe(self) -> str:
        return self.name

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The rows in the layout (``to_dataframe``), read into memory."""
        frame = table_to_dataframe(self.table(), self.lay)
        if not self.labelled:
            frame = frame.drop(columns=self.environment)
        if columns is None:
            return frame
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            raise ValueError(f"{self.name} has no column(s) {missing}; its columns are "
                             f"{list(frame.columns)[:30]}")
        return frame[list(columns)]

    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        src = self if label is FROM_COLUMN else self.as_member(label)
        if label is FROM_COLUMN and environment not in self.column_names:
            why = "" if self.labelled else (": it carries no environment labels; key it by "
                                            "its environment in a mapping {label: buffer}")
            raise ValueError(f"{self.name} has no environment column {environment!r}{why}")
        full = self.lay.moment_columns(*self.names())
        if list(columns) == list(full):
            return src.transition_moments(batch_rows).stats
        if not (self.streams_subsets and set(columns) <= set(full)):
            # the rows' own columns, read as the DataFrame of the same rows would be
            frame = FrameSource(src.to_frame(), name=src.name, where=src.name)
            return frame.source_moments(columns, src.environment, batch_rows, FROM_COLUMN)
        stats = src.transition_moments(batch_rows).stats
        index = np.asarray([full.index(c) for c in columns])
        return SourceMoments(stats.moments.select(index), tuple(columns), stats.labels,
                             dict(stats.accounting))


class TransitionSource(BufferSource):
    """Transitions in memory: a ``TransitionTable``, or a replay buffer that ``convert``
    (its adapter, ``convert(obj, environment=label)``) turns into one on first use.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.io import open_source
    >>> t = TransitionTable(np.zeros((4, 1)), np.zeros((4, 0)), np.arange(4.0),
    ...                     np.ones((4, 1)), environment=["a", "a", "b", "b"])
    >>> src = open_source(t)
    >>> src.kind, src.column_names[:4]
    ('transition_table', ('obs_x1', 'reward', 'next_obs_x1', 'environment'))
    >>> src.moments(["reward"]).labels, [float(m.mean[0]) for m in
    ...                                  src.moments(["reward"]).moments.per_environment]
    (('a', 'b'), [0.5, 2.5])
    """

    in_memory = True

    def __init__(self, obj: Any, *, kind: str = "transition_table",
                 name: str = "the TransitionTable", label: Any = UNLABELLED,
                 layout: TransitionLayout | None = None, environment: str | None = None,
                 convert: Any = None):
        super().__init__(obj, kind=kind, name=name, label=label, layout=layout,
                         environment=environment)
        self.convert = convert
        self._table: TransitionTable | None = None

    @property
    def labelled(self) -> bool:
        return self.convert is None or self.label is not UNLABELLED

    def table(self) -> TransitionTable:
        if self._table is None:
            if self.convert is None:
                self._table = (self.obj if self.label is UNLABELLED
                               else self.obj.with_environment(self.label))
            else:
                self._table = self.convert(
                    self.obj, environment="_" if self.label is UNLABELLED else self.label)
        return self._table

    def transition_moments(self, batch_rows: int | None = None) -> TransitionMoments:
        return table_moments(self.table(), batch_rows or CHUNK_ROWS)


class EpisodeSource(BufferSource):
    """Episodes read one at a time: a Minari dataset (``iterate_episodes``), its
    ``EpisodeData`` (one or a list; in memory), or an HDF5 file in Minari's layout.

    Moments stream episode by episode
    ([`episode_moments`][icp_rl.rl.episodes.episode_moments]); ``table()`` reads every
    episode into memory ([`from_minari`][icp_rl.rl.from_minari]).
    """

    streams_subsets = True

    def __init__(self, obj: Any, *, kind: str = "minari", name: str = "the Minari dataset",
                 label: Any = UNLABELLED, layout: TransitionLayout | None = None,
                 environment: str | None = None):
        super().__init__(obj, kind=kind, name=name, label=label, layout=layout,
                         environment=environment)
        self._names: tuple[tuple[str, ...], tuple[str, ...]] | None = None
        self._table = None

    @property
    def in_memory(self) -> bool:  # type: ignore[override]
        return not (is_hdf5_path(self.obj) or hasattr(self.obj, "iterate_episodes"))

    def _episodes(self) -> Any:
        return hdf5_episodes(self.obj) if is_hdf5_path(self.obj) else self.obj

    def names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The names of the first episode's variables (the others must match)."""
        if self._names is None:
            if is_hdf5_path(self.obj):
                episodes = hdf5_episodes(self.obj)
                first = [next(episodes)]
                episodes.close()
                peek: Any = first
            elif hasattr(self.obj, "iterate_episodes"):
                first = [next(iter(self.obj.iterate_episodes()))]
                peek = SimpleNamespace(iterate_episodes=lambda: iter(first),
                                       action_space=getattr(self.obj, "action_space", None))
            else:
                peek = self.obj[:1] if isinstance(self.obj, (list, tuple)) else self.obj
            tm = episode_moments(peek, environment="_")
            self._names = (tm.state_names, tm.action_names)
        return self._names

    def table(self) -> TransitionTable:
        return from_minari(self._episodes(),
                           environment="_" if self.label is UNLABELLED else self.label)

    def transition_moments(self, batch_rows: int | None = None) -> TransitionMoments:
        if self.label is UNLABELLED:
            raise TypeError(f"{self.name} carries no environment labels: give it one")
        return episode_moments(self.obj, environment=self.label)


def is_hdf5_path(obj: Any) -> bool:
    """A path (str or Path) ending ``.h5`` or ``.hdf5`` (nothing is read)."""
    return isinstance(obj, (str, os.PathLike)) and os.fspath(obj).lower().endswith(
        _HDF5_SUFFIXES)


def _open_table(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    return TransitionSource(obj, layout=layout, environment=environment)


def _buffer_opener(kind: BufferKind):
    def opener(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
        if kind.name == "minari":
            name = ("the Minari dataset" if hasattr(obj, "iterate_episodes")
                    else _NAMES["minari"])
            return EpisodeSource(obj, name=name, layout=layout, environment=environment)
        return TransitionSource(obj, kind=kind.name, name=_NAMES[kind.name], layout=layout,
                                environment=environment, convert=kind.adapter)
    return opener


def _open_hdf5(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    return EpisodeSource(obj, kind="hdf5_episodes", name=os.fspath(obj), layout=layout,
                         environment=environment)


def _refuse_environment(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    raise TypeError("a gymnasium environment is not data: collect transitions from it "
                    "first, with icp_rl.rl.collect_transitions(env, policy, n_steps, "
                    "seed=..., environment=label)")


def register_rl_kinds() -> None:
    """Register the kinds of this module with ``icp_rl.io`` (again: replaced in place)."""
    register_source_kind("transition_table", lambda obj: isinstance(obj, TransitionTable),
                         _open_table, description="icp_rl.rl.TransitionTable", replace=True,
                         types=(TransitionTable,))
    for kind in BUFFER_KINDS:
        if kind.name == "gymnasium":
            register_source_kind("hdf5_episodes", is_hdf5_path, _open_hdf5,
                                 description="HDF5 episode file (.h5, .hdf5; Minari's "
                                 "layout)", replace=True)
            opener = _refuse_environment
        else:
            opener = _buffer_opener(kind)
        register_source_kind(kind.name, kind.predicate, opener,
                             description=kind.description, replace=True)


register_rl_kinds()
