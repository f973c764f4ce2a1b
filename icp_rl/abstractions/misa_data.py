"""The data of linear MISA: per-environment moments computed once, or the rows.

Every linear ICP call of Algorithm 1 (the reward, then each next-state variable, on the
current state and actions) runs from a sub-block of the moments of ``[state, actions,
reward, next state]``, computed in one pass over any source. The input is opened by
[`open_transitions`][icp_rl.rl.logged.open_transitions] (that is,
[`icp_rl.io.open_source`][icp_rl.io.open_source]); buffers in memory are concatenated
into one table ([`load_transitions`][icp_rl.rl.logged.load_transitions]), everything else
streams ([`stream_transitions`][icp_rl.rl.logged.stream_transitions]). Only what needs the
rows themselves (the nonlinear model, a callable or robust ``test``,
``preselection="stability"``, ``every=``) keeps an in-memory table, which a Parquet or
Dask source cannot give.
"""

from __future__ import annotations

from typing import Any

from ..causal.invariance.registry import resolve_test
from ..rl.layout import TransitionLayout
from ..rl.logged import (
    TransitionMoments,
    can_load,
    holds_buffers,
    load_transitions,
    open_transitions,
    stream_transitions,
    table_moments,
)
from ..rl.transitions import TransitionTable
from .causal_state import REWARD

__all__ = ["MisaData", "check_misa_data", "misa_data", "irrelevance_data", "needs_rows"]

MisaData = TransitionMoments | TransitionTable

_EVERY_NEEDS_ROWS = ("every= thins episodes in memory; for a streamed source, thin the rows "
                     "when writing the files, or load them with TransitionTable.read_parquet "
                     "first")
_OPTIONS_NEED_ROWS = ("a callable or 'robust' test and preselection='stability' need the rows "
                      "in memory; load them with TransitionTable.read_parquet, or use "
                      "test='approximate'/'exact' and preselection='lasso'/'boosting'")


def needs_rows(test: Any, preselection: str | None) -> bool:
    """Whether the ICP options need the rows rather than their moments."""
    spec = resolve_test(test)
    return callable(spec) or spec == "robust" or preselection == "stability"


def misa_data(buffer: Any, environments: Any, every: int, rows: bool, convert: Any = None,
              *, layout: TransitionLayout | None = None) -> MisaData:
    """Moments (one pass) or, when ``rows``, the thinned table.

    ``buffer`` is anything [`open_transitions`][icp_rl.rl.logged.open_transitions] opens,
    or precomputed ``TransitionMoments``; ``convert`` is accepted for older callers and not
    used (every input is recognised by ``icp_rl.io.open_source``).
    """
    if isinstance(buffer, TransitionMoments):
        if environments is not None or every != 1 or rows:
            raise ValueError("precomputed TransitionMoments take no environments= or every=, "
                             "and no test or preselection that needs the rows")
        return buffer
    src = open_transitions(buffer, environments=environments, layout=layout)
    if holds_buffers(src):  # transitions in memory: one table, as they always were
        table = load_transitions(src).thin(every)
        return table if rows else table_moments(table)
    if rows or every != 1:
        if not can_load(src):
            raise ValueError(_EVERY_NEEDS_ROWS if every != 1 else _OPTIONS_NEED_ROWS)
        table = load_transitions(src, layout).thin(every)
        return table if rows else table_moments(table)
    return stream_transitions(src, layout)


def irrelevance_data(buffer: Any, environments: Any, rows: bool, *,
                     layout: TransitionLayout | None = None) -> MisaData:
    """The data of ``model_irrelevance_test``: replay buffers, tables and episodes as one
    table (as they always were), and any source that can be loaded when ``rows`` (a
    nonlinear model); the moments of other tables (DataFrames, Parquet, Dask), in one pass.
    """
    if isinstance(buffer, TransitionMoments):
        if environments is not None or rows:
            raise ValueError("precomputed TransitionMoments take no environments=, and no "
                             "model that needs the rows")
        return buffer
    src = open_transitions(buffer, environments=environments, layout=layout)
    if rows or holds_buffers(src, in_memory=False):
        if not can_load(src):
            raise ValueError("a nonlinear model (model='nonlinear' or a regressor) needs the "
                             "rows in memory; load them with TransitionTable.read_parquet, "
                             "or use model='linear'")
        return load_transitions(src, layout)
    return stream_transitions(src, layout)


def check_misa_data(data: MisaData, actions: str) -> None:
    """Refuse data linear MISA cannot search: fewer than two environments, a state (or,
    with ``actions="candidate"``, action) variable named like the reward node, or no
    state variables."""
    labels = labels_of(data)
    if len(labels) < 2:
        raise ValueError(
            f"the buffer holds {len(labels)} environment(s); ICP needs transitions from at "
            "least 2 environments")
    clash = [n for n in data.state_names if n == REWARD]
    if actions == "candidate":
        clash += [n for n in data.action_names if n == REWARD]
    if clash:
        raise ValueError(
            f"buffer has a state or action variable named {REWARD!r}, the name of the reward "
            "node in the graph and in per_target; rename it (e.g. TransitionTable(..., "
            "state_names=...) or the obs_ column)")
    if data.state_dim == 0:
        raise ValueError("the transitions have no state variables (observations of shape "
                         f"({n_transitions(data)}, 0)); linear MISA selects among state "
                         "variables, so pass observations with at least one column")


def labels_of(data: MisaData) -> tuple:
    return data.labels if isinstance(data, TransitionMoments) else data.environment_labels


def n_transitions(data: MisaData) -> int:
    return data.n if isinstance(data, TransitionMoments) else len(data)


def accounting_of(data: MisaData) -> dict[str, int]:
    return dict(data.accounting)
