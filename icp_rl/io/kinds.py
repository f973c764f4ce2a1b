"""Recognising table inputs, in one place: ``open_source`` and the registry of kinds.

Every table input of icp_rl is recognised here, once, by the first kind in
[`source_kinds()`][icp_rl.io.source_kinds] whose predicate accepts it:

1. ``dataframe``: a pandas DataFrame;
2. ``parquet``: a Parquet file, directory or glob (str or Path; ``key=value``
   directories are Hive partition columns);
3. ``dataset``: a ``pyarrow.dataset.Dataset`` (its partitioning gives partition columns);
4. ``dask``: a ``dask.dataframe.DataFrame``;
5. ``mapping``: a mapping ``{environment label: table}`` whose every value is one of the
   other kinds (the label is the environment of the table's rows);
6. the kinds registered with [`register_source_kind`][icp_rl.io.register_source_kind],
   in order of registration (packages above ``icp_rl.io``, e.g. replay buffers of RL
   libraries, add theirs so).

An already open [`DataSource`][icp_rl.io.DataSource] is returned as it is. No
predicate imports pyarrow or dask; an input no kind accepts is one ``TypeError`` listing
the kinds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from .dask_source import DaskSource, is_dask_dataframe
from .frame_source import FrameSource
from .mapping_source import MappingSource
from .parquet import ParquetSource, is_parquet_path, is_pyarrow_dataset
from .source import DataSource

__all__ = ["SourceKind", "open_source", "recognise", "source_kinds", "register_source_kind",
           "unregister_source_kind", "unsupported_message"]


@dataclass(frozen=True)
class SourceKind:
    """A kind of table input: a name, words for messages, a predicate and an opener.

    ``opener(obj, environment=name_or_None, layout=layout_or_None)`` returns a
    [`DataSource`][icp_rl.io.DataSource]; ``environment`` is the name of the
    column of environment labels that the caller asked for.
    """

    name: str
    description: str
    predicate: Callable[[Any], bool]
    opener: Callable[..., DataSource]
    builtin: bool = False
    #: Classes whose instances are this kind and no other: recognised by one dictionary
    #: look-up of ``type(obj)``, before any predicate runs (subclasses take the list).
    types: tuple[type, ...] = ()

    def open(self, obj: Any, *, environment: str | None = None, layout: Any = None
             ) -> DataSource:
        source = self.opener(obj, environment=environment, layout=layout)
        if not isinstance(source, DataSource):
            raise TypeError(f"the opener of source kind {self.name!r} returned a "
                            f"{type(source).__name__}, not an icp_rl.io.DataSource")
        return source


def _is_dataframe(obj: Any) -> bool:
    return isinstance(obj, pd.DataFrame)


def _is_table_mapping(obj: Any) -> bool:
    return isinstance(obj, Mapping) and all(
        isinstance(v, DataSource) or recognise(v, nested=False) is not None
        for v in obj.values())


def _open_frame(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    return FrameSource(obj, environment=environment)


def _open_parquet(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    return ParquetSource(obj, environment=environment)


def _open_dask(obj: Any, *, environment: str | None, layout: Any) -> DataSource:
    return DaskSource(obj, environment=environment)


def _open_mapping(obj: Mapping, *, environment: str | None, layout: Any) -> DataSource:
    members = {}
    for key, value in obj.items():
        if pd.api.types.is_scalar(key) and pd.isna(key):
            raise ValueError(f"mapping key {key!r} is not an environment label; key every "
                             "table by the label of its environment")
        if isinstance(value, DataSource):
            member = value
        else:
            member = recognise(value, nested=False).open(value, layout=layout)
        members[key] = member.as_member(key)
    return MappingSource(members, environment=environment)


_MAPPING = "mapping"
BUILTIN_KINDS: tuple[SourceKind, ...] = (
    SourceKind("dataframe", "pandas DataFrame", _is_dataframe, _open_frame, True,
               (pd.DataFrame,)),
    SourceKind("parquet", "Parquet file, directory or glob (str or Path)", is_parquet_path,
               _open_parquet, True),
    SourceKind("dataset", "pyarrow.dataset.Dataset", is_pyarrow_dataset, _open_parquet, True),
    SourceKind("dask", "dask.dataframe.DataFrame", is_dask_dataframe, _open_dask, True),
    SourceKind(_MAPPING, "mapping {environment label: one of these} (one table per "
               "environment)", _is_table_mapping, _open_mapping, True),
)
_REGISTERED: dict[str, SourceKind] = {}


def _kinds_by_type() -> dict[type, SourceKind]:
    """``type -> kind`` for the kinds that name their classes (the first kind wins)."""
    out: dict[type, SourceKind] = {}
    for kind in source_kinds():
        for cls in kind.types:
            out.setdefault(cls, kind)
    return out


_BY_TYPE: dict[type, SourceKind] = {}


def source_kinds() -> tuple[SourceKind, ...]:
    """The kinds in the order they are tried: the built-in ones, then the registered ones.

    Examples
    --------
    >>> [k.name for k in source_kinds()][:5]
    ['dataframe', 'parquet', 'dataset', 'dask', 'mapping']
    """
    return BUILTIN_KINDS + tuple(_REGISTERED.values())


def recognise(obj: Any, *, nested: bool = True) -> SourceKind | None:
    """The first kind whose predicate accepts ``obj``, or None (nothing is read or
    imported). ``nested=False`` skips the mapping kind (members of a mapping).

    Examples
    --------
    >>> import pandas as pd
    >>> recognise(pd.DataFrame()).name, recognise("logs/*.parquet").name
    ('dataframe', 'parquet')
    >>> recognise({"a": pd.DataFrame(), "b": "b.parquet"}).name, recognise([1, 2])
    ('mapping', None)
    """
    kind = _BY_TYPE.get(type(obj))
    if kind is not None:
        return kind
    for kind in source_kinds():
        if (nested or kind.name != _MAPPING) and kind.predicate(obj):
            return kind
    return None


def unsupported_message(obj: Any) -> str:
    """The one message for an input no kind accepts: what it is and every supported kind."""
    kinds = ", ".join(k.description for k in source_kinds())
    text = f"cannot read a table from a {type(obj).__name__}; supported: {kinds}"
    if isinstance(obj, Mapping):
        bad = [(k, v) for k, v in obj.items()
               if not isinstance(v, DataSource) and recognise(v, nested=False) is None]
        if bad:
            text += (f"; the mapping's value for {bad[0][0]!r} is a "
                     f"{type(bad[0][1]).__name__}, not a table")
    return text


def _environment_name(layout: Any, environment: Any) -> str | None:
    if environment is not None and not isinstance(environment, str):
        raise TypeError("environment must be the name (str) of the column of environment "
                        f"labels, got {type(environment).__name__}")
    if layout is None:
        return environment
    named = getattr(layout, "environment", None)
    if not isinstance(named, str):
        raise TypeError("layout must name its environment column in .environment (e.g. a "
                        f"TransitionLayout), got {type(layout).__name__}")
    if environment is not None and environment != named:
        raise ValueError(f"environment={environment!r} and layout.environment={named!r} "
                         "name different columns; give one of them")
    return named


def open_source(obj: Any, *, layout: Any = None, environment: str | None = None
                ) -> DataSource:
    """Recognise a table input and open it as a [`DataSource`][icp_rl.io.DataSource].

    Parameters
    ----------
    obj : DataFrame, Parquet path / directory / glob, pyarrow Dataset, Dask DataFrame,
        mapping ``{environment label: one of these}``, a registered kind, or a DataSource
    layout : object with an ``environment`` attribute, optional
        E.g. a ``TransitionLayout``: its ``environment`` names the environment column.
    environment : str, optional
        The name of the environment column (default ``"environment"``); for a mapping,
        the name of the column that its keys become.

    Returns
    -------
    DataSource
        Nothing but Parquet footers is read yet.

    Raises
    ------
    TypeError
        For an input that no kind accepts (the message lists the supported kinds).

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> a = pd.DataFrame({"x": [1.0, 2.0, 3.0]})
    >>> b = pd.DataFrame({"x": [10.0, 20.0]})
    >>> src = open_source({"g8": a, "h1": b}, environment="env")
    >>> src.kind, src.column_names
    ('mapping', ('x', 'env'))
    >>> stats = src.moments(["x"])
    >>> stats.labels, [float(m.mean[0]) for m in stats.moments.per_environment]
    (('g8', 'h1'), [2.0, 15.0])
    >>> open_source([1, 2])
    Traceback (most recent call last):
    ...
    TypeError: cannot read a table from a list; supported: pandas DataFrame, ...
    """
    name = _environment_name(layout, environment)
    if isinstance(obj, DataSource):
        return obj.with_environment(name)
    kind = recognise(obj)
    if kind is None:
        raise TypeError(unsupported_message(obj))
    return kind.open(obj, environment=name, layout=layout)


def register_source_kind(name: str, predicate: Callable[[Any], bool],
                         opener: Callable[..., DataSource], *,
                         description: str | None = None, replace: bool = False,
                         types: tuple[type, ...] = ()) -> SourceKind:
    """Add a kind of table input, tried after the built-in kinds (in registration order).

    Parameters
    ----------
    name : str
        Unique; not one of the built-in kinds' names.
    predicate : callable
        ``predicate(obj) -> bool``; cheap, and without importing optional packages.
    opener : callable
        ``opener(obj, environment=..., layout=...) -> DataSource``.
    description : str, optional
        The kind in the message for unsupported inputs (default: ``name``).
    replace : bool
        Replace a registered kind of the same name (else that is a ValueError).
    types : tuple of type, optional
        Classes whose instances are this kind and no earlier one (the predicate must
        accept them): they are recognised by a look-up of ``type(obj)`` before the
        predicates run.

    Returns
    -------
    SourceKind

    Examples
    --------
    >>> import pandas as pd
    >>> from icp_rl.io import FrameSource
    >>> class Logbook:
    ...     rows = {"x": [1.0, 2.0], "e": ["a", "b"]}
    >>> kind = register_source_kind(
    ...     "logbook", lambda obj: isinstance(obj, Logbook),
    ...     lambda obj, environment, layout: FrameSource(pd.DataFrame(obj.rows),
    ...                                                   environment=environment))
    >>> open_source(Logbook(), environment="e").moments(["x"]).labels
    ('a', 'b')
    >>> unregister_source_kind("logbook")
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty str, got {name!r}")
    if any(k.name == name for k in BUILTIN_KINDS):
        raise ValueError(f"{name!r} is a built-in source kind; choose another name")
    if name in _REGISTERED and not replace:
        raise ValueError(f"source kind {name!r} is registered already; pass replace=True "
                         "to replace it")
    for arg, fn in (("predicate", predicate), ("opener", opener)):
        if not callable(fn):
            raise TypeError(f"{arg} must be callable, got {type(fn).__name__}")
    types = tuple(types)
    if not all(isinstance(cls, type) for cls in types):
        raise TypeError(f"types must be a tuple of classes, got {types!r}")
    kind = SourceKind(name, description or name, predicate, opener, types=types)
    _REGISTERED[name] = kind
    _BY_TYPE.clear()
    _BY_TYPE.update(_kinds_by_type())
    return kind


def unregister_source_kind(name: str) -> None:
    """Remove a registered kind (ValueError for a name that is not registered)."""
    if name not in _REGISTERED:
        raise ValueError(f"no registered source kind {name!r}; registered: "
                         f"{sorted(_REGISTERED)}")
    del _REGISTERED[name]
    _BY_TYPE.clear()
    _BY_TYPE.update(_kinds_by_type())


_BY_TYPE.update(_kinds_by_type())
