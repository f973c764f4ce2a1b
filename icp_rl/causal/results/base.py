"""The results contract: the base class every result object follows, and the JSON helpers.

A ground-floor module: it imports nothing from ``icp_rl.causal`` (nor from anything above
it), so every floor of the package, and the abstractions and experiments above it, can
build on it.

- [`ResultBase`][icp_rl.causal.results.base.ResultBase]: the contract (``summary``,
  ``to_dict``, ``to_frame``, ``summary_frame``, ``notes``; ``plot`` where a plot makes
  sense) and the machinery it shares (``to_json``, ``str()``);
- [`json_float`][icp_rl.causal.results.base.json_float] and
  [`json_label`][icp_rl.causal.results.base.json_label]: numbers and environment labels as
  strict JSON, the helpers behind every ``to_dict``.
"""

from __future__ import annotations

import json
import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

__all__ = ["ResultBase", "json_float", "json_label"]


def json_float(x: Any) -> float | str:
    """A number as strict JSON: a finite float as it is, else ``"inf"``, ``"-inf"`` or
    ``"nan"``.

    ``json.dumps(..., allow_nan=False)`` refuses non-finite floats (plain ``json.dumps``
    writes ``Infinity`` and ``NaN``, which are not JSON); every result's ``to_dict`` passes
    its numbers through this function.

    Parameters
    ----------
    x : float-like
        Anything ``float()`` accepts (Python and numpy numbers).

    Returns
    -------
    float or str

    Examples
    --------
    >>> import numpy as np
    >>> [json_float(v) for v in (np.float32(0.5), 3, np.inf, -np.inf, np.nan)]
    [0.5, 3.0, 'inf', '-inf', 'nan']
    """
    x = float(x)
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def json_label(label: Any) -> Any:
    """An environment label as strict JSON.

    Numbers and strings stay as they are (numpy scalars unwrapped, non-finite floats as
    ``"inf"``/``"-inf"``/``"nan"``, see [`json_float`][icp_rl.causal.results.base.json_float]);
    anything else (a tuple, ``None``, an object) becomes its ``str()``.

    Parameters
    ----------
    label : object
        One environment label.

    Returns
    -------
    bool, int, float or str

    Examples
    --------
    >>> import numpy as np
    >>> [json_label(v) for v in (np.int64(2), np.inf, "a", None, ("lab", 1))]
    [2, 'inf', 'a', 'None', "('lab', 1)"]
    """
    if isinstance(label, np.generic):
        label = label.item()
    if isinstance(label, float):
        return json_float(label)
    return label if isinstance(label, (bool, int, str)) else str(label)


class ResultBase(ABC):
    """The contract of every result object of ``icp_rl``, and the machinery it shares.

    A small abstract mixin rather than a ``typing.Protocol``: the result classes are frozen
    dataclasses whose fields differ from class to class, and what they have in common is
    behaviour, part of which is the same code everywhere (``to_json``, ``str()``, the
    default ``summary_frame``); a base class holds that code once, makes a missing method
    an error when the class is instantiated rather than when a caller reaches for it, and
    lets ``isinstance(r, ResultBase)`` say that ``r`` is a result. The base has no fields and
    no ``__init__``, so the dataclasses keep their constructors, and no state
    (``__slots__ = ()``).

    Every result has
    ----------------
    ``summary() -> str``
        A readable account (what ``str(result)`` prints and the command line shows).
    ``to_dict() -> dict``
        Plain JSON types only: ``json.dumps(result.to_dict(), allow_nan=False)`` works
        (non-finite numbers are written as ``"inf"``/``"-inf"``/``"nan"`` by
        [`json_float`][icp_rl.causal.results.base.json_float]). Some take keyword arguments
        that bound the output (``include_set_pvalues=...``).
    ``to_json(**kwargs) -> str``
        ``to_dict()`` as strict JSON (``kwargs`` go to ``json.dumps``, e.g. ``indent=1``).
    ``to_frame() -> pandas.DataFrame``
        The result's natural table, one row per variable (ICP-type results, indexed by
        ``variable``), per target (``ModelIrrelevanceResult``; ``CausalStateResult``: per
        ``(target, variable)``), per environment (``GeneralizationReport``), per tested
        block (``FTestResult``: one row) or per ``(seed, abstraction, x3)``
        (``LinearExperimentResult``).
    ``summary_frame() -> pandas.DataFrame``
        The statsmodels-style table of estimates and p-values where the result has one
        (ICP, hidden ICP: estimate, p-value, interval per variable); otherwise each class's
        docstring says what it holds (by default the same table as ``to_frame``).
    ``notes : tuple of str``
        What the method wants the reader to know about this run (constant columns dropped,
        fallbacks taken, estimators used); empty when there is nothing to say.

    Where a plot makes sense
    ------------------------
    ``plot(ax=None, path=None)`` draws the result with matplotlib and returns the Axes;
    ``ax`` (the Axes to draw on, an array of Axes where the figure has several panels) and
    ``path`` (save the figure there) are best passed by keyword. It exists on
    ``ICPResult``, ``HiddenICPResult``, ``NonlinearICPResult``, ``CausalStateResult``
    and ``LinearExperimentResult``. ``IASResult``, ``ModelIrrelevanceResult``,
    ``FTestResult`` and ``GeneralizationReport`` have none: a few numbers per variable,
    target or environment that their summary and table already show in full.

    Shared attributes, where a result has them
    ------------------------------------------
    ``causal_set : frozenset of int`` and ``causal_names : tuple of str``
        The estimated causal predictors (0-based columns) and their names, in column order:
        on ``ICPResult`` and ``NonlinearICPResult`` (the intersection of the accepted sets)
        and ``HiddenICPResult`` (the variables with p-value <= alpha). Invariant ancestry
        search estimates ancestors instead (``IASResult.ancestors``) and linear MISA a state
        (``CausalStateResult.state_indices``).
    ``model_rejected : bool``
        True when no set of predictors fits invariantly (no set is accepted): on
        ``ICPResult`` and ``NonlinearICPResult``.

    Examples
    --------
    >>> import json
    >>> import numpy as np, icp_rl
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1], 200)
    >>> x = rng.normal(size=400) + env
    >>> res = icp_rl.icp(x[:, None], 2 * x + rng.normal(size=400), env)
    >>> isinstance(res, ResultBase), str(res) == res.summary()
    (True, True)
    >>> json.loads(res.to_json())["causal_names"], res.to_frame().shape[0], res.notes
    (['X1'], 1, ())
    """

    __slots__ = ()

    notes: tuple[str, ...]

    @abstractmethod
    def summary(self) -> str:
        """A readable account of the result."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """A dictionary of plain JSON types (strict: no NaN or infinity)."""

    @abstractmethod
    def to_frame(self) -> Any:
        """The result's natural table (a pandas DataFrame)."""

    def summary_frame(self) -> Any:
        """The table of estimates and p-values; by default the same as ``to_frame()``."""
        return self.to_frame()

    def to_json(self, **kwargs: Any) -> str:
        """``to_dict()`` as strict JSON text; ``kwargs`` go to ``json.dumps`` (``indent``,
        ``sort_keys``, ...).

        Examples
        --------
        >>> import numpy as np
        >>> from icp_rl.causal.invariance.regression import nested_f_test
        >>> rng = np.random.default_rng(2)
        >>> a, b = rng.normal(size=200), rng.normal(size=200)
        >>> nested_f_test(a, b, a + rng.normal(size=200), np.repeat([0, 1], 100)).to_json()[:8]
        '{"F": 0.'
        """
        return json.dumps(self.to_dict(), allow_nan=False, **kwargs)

    def __str__(self) -> str:
        return self.summary()
