"""Minari datasets and HDF5 episode files reduced to moments episode by episode.

Only one episode is in memory at a time. An HDF5 file in Minari's layout holds one group
per episode (``episode_<id>``) with the datasets ``observations`` (T + 1 rows),
``actions``, ``rewards``, ``terminations`` and ``truncations`` (T rows); it is read with
h5py (the ``minari`` extra) group by group.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from ..io.accumulate import Accumulation
from .adapters._common import encode_actions, rows2d, space_categories, to_numpy
from .adapters.minari_data import _EPISODE_ATTRS, is_minari_source
from .layout import TransitionLayout
from .moments import TransitionMoments

__all__ = ["episode_moments", "hdf5_episodes"]


class _Episode:
    def __init__(self, group: Any, name: str):
        self.id = int(name.rsplit("_", 1)[-1]) if name.rsplit("_", 1)[-1].isdigit() else None
        for key in _EPISODE_ATTRS:
            if key not in group:
                raise ValueError(f"HDF5 group {name!r} has no dataset {key!r}; an episode "
                                 f"group holds {list(_EPISODE_ATTRS)}")
            value = group[key]
            if not hasattr(value, "shape"):
                raise TypeError(f"HDF5 group {name!r}: {key!r} is a group (dict "
                                "observations or actions are not supported)")
            setattr(self, key, value[()])


def hdf5_episodes(path: str | os.PathLike) -> Iterator[Any]:
    """The episodes of an HDF5 file in Minari's layout, read one group at a time."""
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("reading HDF5 needs h5py: pip install 'icp_rl[minari]'") from exc
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{os.fspath(path)}: not a readable HDF5 file ({exc})") from exc
    with fh:
        names = sorted((k for k in fh.keys() if k.startswith("episode_")),
                       key=lambda k: (len(k), k))
        if not names:
            raise ValueError(f"{os.fspath(path)}: no episode_<id> groups (Minari's layout)")
        for name in names:
            yield _Episode(fh[name], name)


def episode_moments(source: Any, *, environment: Any, n_actions: int | None = None,
                    discrete_actions: bool | None = None):
    """Moments of the transitions of a Minari dataset, its episodes, or an HDF5 file.

    Discrete actions are one-hot encoded with ``n_actions`` categories (default: the
    dataset's ``Discrete`` action space); the accounting counts steps and episodes.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> rng = np.random.default_rng(0)
    >>> eps = [SimpleNamespace(id=i, observations=rng.normal(size=(5, 2)),
    ...        actions=rng.normal(size=(4, 1)), rewards=rng.normal(size=4),
    ...        terminations=np.zeros(4, bool), truncations=np.zeros(4, bool))
    ...        for i in range(3)]
    >>> tm = episode_moments(eps, environment="expert")
    >>> tm.n, tm.labels, tm.accounting
    (12, ('expert',), {'read': 12, 'kept': 12, 'episodes': 3})
    """
    if isinstance(source, (str, os.PathLike)):
        episodes: Iterable[Any] = hdf5_episodes(source)
        space = None
    elif hasattr(source, "iterate_episodes"):
        episodes, space = source.iterate_episodes(), getattr(source, "action_space", None)
    elif is_minari_source(source):
        episodes = [source] if not isinstance(source, (list, tuple)) else source
        space = None
    else:
        raise TypeError("source must be a Minari dataset, EpisodeData, a list of them or an "
                        f"HDF5 file path, got {type(source).__name__}")
    cats = space_categories(space)
    acc: Accumulation | None = None
    code = None
    count = 0
    for i, ep in enumerate(episodes):
        where = f"episode {getattr(ep, 'id', i)}"
        if isinstance(ep.observations, Mapping) or isinstance(ep.actions, Mapping):
            raise TypeError(f"{where} has dict observations or actions, which are not "
                            "supported; flatten them first")
        obs = rows2d(to_numpy(ep.observations, f"{where} observations"))
        rew = to_numpy(ep.rewards, f"{where} rewards").reshape(-1)
        steps = rew.shape[0]
        if obs.shape[0] != steps + 1:
            raise ValueError(f"{where} has {obs.shape[0]} observations for {steps} rewards; "
                             "Minari episodes hold T + 1 observations")
        raw = to_numpy(ep.actions, f"{where} actions")
        single = raw.ndim == 1 or (raw.ndim == 2 and raw.shape[1] == 1)
        wants_onehot = discrete_actions or (discrete_actions is None and single and (
            cats is not None or raw.dtype.kind in "iu"))
        if wants_onehot and n_actions is None and cats is None:
            raise ValueError(f"{where} has discrete actions but the number of categories is "
                             "unknown while streaming; pass n_actions")
        act, _ = encode_actions(raw if raw.ndim <= 2 else rows2d(raw), name=f"{where} actions",
                                discrete_actions=discrete_actions, n_actions=n_actions,
                                space=space)
        if act.shape[0] != steps:
            raise ValueError(f"{where} has {act.shape[0]} actions for {steps} rewards")
        if acc is None:
            d, a = obs.shape[1], act.shape[1]
            cols = TransitionLayout().moment_columns([f"x{j + 1}" for j in range(d)],
                                                     [f"a{j + 1}" for j in range(a)])
            acc = Accumulation(cols)
            code = acc.labels.codes_of([environment])[0]
        if obs.shape[1] != d or act.shape[1] != a:
            raise ValueError(f"{where} has {obs.shape[1]} state and {act.shape[1]} action "
                             f"dimensions; the first episode had {d} and {a}")
        Z = np.column_stack([obs[:-1], act, rew, obs[1:]]).astype(np.float64, copy=False)
        acc.add(Z, np.full(steps, code), where)
        count += 1
    if acc is None:
        raise ValueError("the source holds no episodes")
    stats = acc.result(episodes=count)
    return TransitionMoments(stats, tuple(f"x{j + 1}" for j in range(d)),
                             tuple(f"a{j + 1}" for j in range(a)))
