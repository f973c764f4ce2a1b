"""The options of the ICP entry points, declared once and checked by one function.

``OPTIONS`` declares every option that the entry points share or take as a setting (not
data): its default, its numpydoc type, what a valid value is and the one check that
raises its error message. ``ENTRY_POINTS`` says which options each entry point takes,
which tests and preselections it offers, and where its default differs from the
common one, with the reason. [`check_options`][icp_rl.causal.options.check_options] is
the validation that every entry point runs first, before it reads any data; it returns
the level and the checked [`ICPOptions`][icp_rl.causal.options.ICPOptions]. The level
(``alpha``) is returned apart and never stored in the options: every call states the
level it runs at.

This module imports the ground floor (``_validation``), the registry of tests (the one
resolver of ``test=``, which imports nothing), the default margin of the nonlinear
prediction-gain test and the leaf ``preselection``; every front door and engine imports
it. The docs table of defaults (``docs/icp_more.md``) is checked against this module and
against the signatures by ``tests/causal/test_options.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from numbers import Integral, Real
from typing import Any, NamedTuple

import numpy as np

from ._validation import check_alpha, check_flag, check_int, check_max_set_size
from .invariance.nonlinear import GAIN_TOLERANCE
from .invariance.registry import resolve_test
from .preselection import PRESELECTION_METHODS

__all__ = ["ICPOptions", "CheckedOptions", "Option", "EntryPoint", "OPTIONS",
           "ENTRY_POINTS", "check_options", "FAMILIES", "ROW_PRESELECTION",
           "MOMENT_PRESELECTION", "NONLINEAR_PRESELECTION"]

#: ``family=`` of ``icp`` and ``invariant_ancestry_search``.
FAMILIES = ("auto", "gaussian", "binomial")
#: The preselections of linear ICP on rows (R's methods).
ROW_PRESELECTION = tuple(PRESELECTION_METHODS)
#: Those that run from moments alone (``"stability"`` resamples the rows).
MOMENT_PRESELECTION = ("lasso", "boosting")
#: The preselection of nonlinear ICP (R's ``varSelectionRF``).
NONLINEAR_PRESELECTION = ("random_forest",)
_ALL_PRESELECTION = ROW_PRESELECTION + NONLINEAR_PRESELECTION


@dataclass(frozen=True)
class EntryPoint:
    """One entry point's share of the options contract.

    Attributes
    ----------
    name : str
        The public name (``"icp"``, ``"ICP"`` for the scikit-learn estimator, ...).
    options : tuple of str
        The options its signature takes, in the order they are checked.
    model : {"linear", "logistic", "nonlinear"}
        Whose tests ``test=`` names (``invariance.registry``); a call may override it
        (``icp`` on a binary target, ``select_causal_state`` with a nonlinear model).
    preselection : tuple of (model, methods, context)
        The preselection methods per model (the first row serves any other model) and
        how the error message says where a known method is not available.
    numpy_seed : bool
        Whether ``seed`` may also be a numpy Generator or None (it seeds numpy only).
    differences : tuple of (option, default, reason)
        Where its default differs from the option's common one, and why.
    """

    name: str
    options: tuple[str, ...]
    model: str = "linear"
    preselection: tuple[tuple[str, tuple[str, ...], str], ...] = ()
    numpy_seed: bool = False
    differences: tuple[tuple[str, Any, str], ...] = ()

    def default(self, option: str) -> Any:
        """The default of ``option`` in this entry point's signature."""
        for name, value, _ in self.differences:
            if name == option:
                return value
        return OPTIONS[option].default

    def reason(self, option: str) -> str | None:
        """Why this entry point's default of ``option`` differs (None: it does not)."""
        return next((why for name, _, why in self.differences if name == option), None)

    def preselection_methods(self, model: str) -> tuple[tuple[str, ...], str]:
        """The preselection methods of ``model`` here, and the context of the message."""
        for row_model, methods, context in self.preselection:
            if row_model == model:
                return methods, context
        _, methods, context = self.preselection[0]
        return methods, context


class _Call(NamedTuple):
    entry: EntryPoint
    model: str


def _check_family(value: object, call: _Call) -> str:
    if not (isinstance(value, str) and value in FAMILIES):
        raise ValueError(f"family must be 'auto', 'gaussian' or 'binomial', got {value!r}")
    return value


def _check_preselection(value: object, call: _Call) -> str | None:
    if value is None:
        return None
    methods, context = call.entry.preselection_methods(call.model)
    if isinstance(value, str) and value in methods:
        return value
    if isinstance(value, str) and value in _ALL_PRESELECTION:
        raise ValueError(f"preselection {value!r} is not available {context}; valid: "
                         f"{list(methods)} or None")
    raise ValueError(f"unknown preselection {value!r}; valid: {list(methods)} or None")


def _check_seed(value: object, call: _Call) -> object:
    if call.entry.numpy_seed and (value is None or isinstance(value, np.random.Generator)):
        return value
    if isinstance(value, bool) or not isinstance(value, Integral):
        kinds = "an integer, a numpy Generator or None" if call.entry.numpy_seed \
            else "an integer"
        raise TypeError(f"seed must be {kinds}, got {type(value).__name__}")
    return check_int(value, "seed", 0)


def _check_n_folds(value: object, call: _Call) -> int | None:
    if value is None and call.entry.default("n_folds") is None:
        return None
    return check_int(value, "n_folds", 2)


def _check_tolerance(value: object, call: _Call) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"tolerance must be a finite number >= 0, got {type(value).__name__}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Option:
    """One option: its common default, how the docstrings type it, what a valid value is,
    the shared text of its numpydoc entry (empty where its meaning is the method's own)
    and its one check ``check(value, call) -> checked value``."""

    name: str
    default: Any
    type: str
    rule: str
    doc: str
    check: Callable[[Any, _Call], Any]


_PROGRESS_DOC = ("Show a progress bar (tqdm, on stderr): True always, False never, None "
                 "only for large searches.")

#: Every option, in the order ``check_options`` checks them.
OPTIONS: dict[str, Option] = {o.name: o for o in (
    Option("alpha", 0.05, "float", "a real number strictly between 0 and 1", "",
           lambda v, call: check_alpha(v)),
    Option("family", "auto", '{"auto", "gaussian", "binomial"}',
           "`'auto'`, `'gaussian'` or `'binomial'`", "",
           _check_family),
    Option("test", "approximate", "str or callable",
           "a test of the model (`invariance.registry`) or a callable", "",
           lambda v, call: resolve_test(v, call.model)),
    Option("max_set_size", None, "int, optional", "an integer >= 0 or None",
           "Largest set size to test (default: all sizes).",
           lambda v, call: check_max_set_size(v)),
    Option("gof", None, "float, optional", "None or a real number strictly between 0 and 1",
           "The model is rejected when the best set's p-value is <= ``gof``; default "
           "``max(0.01, alpha)``.",
           lambda v, call: None if v is None else check_alpha(v, "gof")),
    Option("stop_if_empty", False, "bool", "True or False", "",
           lambda v, call: check_flag(v, "stop_if_empty")),
    Option("progress", None, "bool, optional", "True, False or None", _PROGRESS_DOC,
           lambda v, call: check_flag(v, "progress", allow_none=True)),
    Option("preselection", None, "str, optional", "a method of the entry point or None", "",
           _check_preselection),
    Option("max_preselected", 8, "int", "an integer >= 1",
           "How many candidates a preselection keeps (it runs only when there are more "
           "candidates than this).",
           lambda v, call: check_int(v, "max_preselected", 1)),
    Option("seed", 0, "int", "an integer >= 0", "", _check_seed),
    Option("n_folds", None, "int, optional", "an integer >= 2", "", _check_n_folds),
    Option("tolerance", GAIN_TOLERANCE, "float", "a finite number >= 0", "",
           _check_tolerance),
    Option("n_bootstrap", 500, "int", "an integer >= 2", "",
           lambda v, call: check_int(v, "n_bootstrap", 2)),
    Option("intercept", False, "bool", "True or False", "",
           lambda v, call: check_flag(v, "intercept")),
)}

_LINEAR_SEARCH = ("alpha", "test", "max_set_size", "gof", "stop_if_empty", "progress")
_ON_ROWS = (("linear", ROW_PRESELECTION, "with linear ICP"),)

#: Every entry point's options, tests, preselections and differing defaults.
ENTRY_POINTS: dict[str, EntryPoint] = {e.name: e for e in (
    EntryPoint("icp", ("alpha", "family") + _LINEAR_SEARCH[1:]
               + ("preselection", "max_preselected", "seed"),
               preselection=_ON_ROWS, numpy_seed=True),
    EntryPoint("icp_from_moments", _LINEAR_SEARCH),
    EntryPoint("icp_from_block", _LINEAR_SEARCH + ("preselection", "max_preselected"),
               preselection=(("linear", MOMENT_PRESELECTION,
                              "from moments (it resamples the rows, which moments do not "
                              "keep: run icp_rl.icp on the rows)"),)),
    EntryPoint("classification_icp", _LINEAR_SEARCH + ("n_bootstrap", "seed"),
               model="logistic", numpy_seed=True),
    EntryPoint("hidden_icp", ("alpha", "intercept"), differences=(
        ("alpha", 0.1,
         "The default 0.1 is R's ``hiddenICP`` default, kept so that a call without "
         "``alpha`` gives R's numbers; the statistics do not ask for it (``alpha`` is the "
         "level of each variable's test here): pass ``alpha=0.05`` for the level of the "
         "other methods."),)),
    EntryPoint("nonlinear_icp", ("alpha", "test", "max_set_size", "stop_if_empty",
                                 "preselection", "max_preselected", "n_folds", "seed",
                                 "progress", "tolerance"),
               model="nonlinear",
               preselection=(("nonlinear", NONLINEAR_PRESELECTION, "with nonlinear ICP"),),
               differences=(
                   ("test", "residual_distribution",
                    "Nonlinear ICP has tests of its own; the default is R's "
                    "``nonlinearICP`` default."),
                   ("stop_if_empty", True,
                    "The default True (R's ``stopIfEmpty = TRUE``; linear ICP: False) because "
                    "every set costs ``n_folds`` regression fits here, not microseconds; the "
                    "estimate is the same either way, the rest of the result partial."),
               )),
    EntryPoint("invariant_ancestry_search", ("alpha", "family", "test", "max_set_size",
                                             "progress", "seed"), numpy_seed=True),
    EntryPoint("invariant_ancestry_search_from_moments",
               ("alpha", "test", "max_set_size", "progress")),
    EntryPoint("ICP", _LINEAR_SEARCH + ("preselection", "max_preselected"),
               preselection=_ON_ROWS, differences=(
                   ("progress", False,
                    "The default False (``icp``: None) because scikit-learn estimators are "
                    "silent unless asked: a grid search or a pipeline fits many of them."),)),
    EntryPoint("select_causal_state", ("alpha", "max_set_size", "test", "progress",
                                       "preselection", "max_preselected", "tolerance",
                                       "n_folds", "seed"),
               preselection=(("linear", ROW_PRESELECTION, "with model='linear'"),
                             ("nonlinear", NONLINEAR_PRESELECTION, "with a nonlinear model")),
               differences=(
                   ("test", None,
                    "The default None is the model's own test: ``\"approximate\"`` for "
                    "``model=\"linear\"``, ``\"prediction_gain\"`` for a nonlinear model."),
                   ("n_folds", 2,
                    "The default 2 (``nonlinear_icp``: 5) because MISA runs a nonlinear "
                    "search per target and every set costs ``2 * n_folds`` forest fits: "
                    "two folds cost least."),
               )),
)}


@dataclass(frozen=True)
class ICPOptions:
    """The checked options of one call. The level ``alpha`` is not among them: every call
    passes it explicitly (``gof``, the threshold of the model check, is).

    Built by [`check_options`][icp_rl.causal.options.check_options]; a field an entry
    point does not take holds that entry point's default. ``test`` is the canonical name
    of the test or the callable; ``max_set_size`` is not yet capped at the number of
    columns. See ``OPTIONS`` for what each field is.

    Examples
    --------
    >>> _, options = check_options("icp", alpha=0.05, test="Normal")
    >>> options.test, options.gof_level(0.05), options.gof_level(0.001)
    ('approximate', 0.05, 0.01)
    """

    family: str = OPTIONS["family"].default
    test: Any = OPTIONS["test"].default
    max_set_size: int | None = OPTIONS["max_set_size"].default
    gof: float | None = OPTIONS["gof"].default
    stop_if_empty: bool = OPTIONS["stop_if_empty"].default
    progress: bool | None = OPTIONS["progress"].default
    preselection: str | None = OPTIONS["preselection"].default
    max_preselected: int = OPTIONS["max_preselected"].default
    seed: Any = OPTIONS["seed"].default
    n_folds: int | None = OPTIONS["n_folds"].default
    tolerance: float = OPTIONS["tolerance"].default
    n_bootstrap: int = OPTIONS["n_bootstrap"].default
    intercept: bool = OPTIONS["intercept"].default

    def gof_level(self, alpha: float) -> float:
        """The level below which the best set's p-value rejects the model: ``gof``, by
        default ``max(0.01, alpha)``."""
        return max(0.01, alpha) if self.gof is None else self.gof


class CheckedOptions(NamedTuple):
    """What [`check_options`][icp_rl.causal.options.check_options] returns."""

    alpha: float
    options: ICPOptions


def check_options(entry: str, *, model: str | None = None, **values: Any) -> CheckedOptions:
    """Check the options of one call of entry point ``entry``; the one validation of
    every ICP entry point.

    Every option given is checked by its one check (in the order of ``OPTIONS``), so a
    bad value gets the same message from every entry point that takes it.

    Parameters
    ----------
    entry : str
        A key of ``ENTRY_POINTS`` (``"icp"``, ``"nonlinear_icp"``, ``"ICP"``, ...).
    model : str, optional
        ``"linear"``, ``"logistic"`` or ``"nonlinear"``: whose tests and preselections
        apply (default: the entry point's own model).
    **values
        The options as the caller passed them; ``alpha`` is required.

    Returns
    -------
    CheckedOptions
        ``alpha`` (a float) and the checked ``ICPOptions`` (the options not given hold the
        entry point's defaults).

    Raises
    ------
    ValueError, TypeError
        Naming the first option that is not valid, what was wrong and what is valid.

    Examples
    --------
    >>> alpha, options = check_options("nonlinear_icp", alpha=0.1, test="ks")
    >>> alpha, options.test, options.stop_if_empty
    (0.1, 'ks', True)
    >>> check_options("icp", alpha=0.05, max_preselected=0)
    Traceback (most recent call last):
    ...
    ValueError: max_preselected must be >= 1, got 0
    """
    spec = ENTRY_POINTS[entry]
    unknown = sorted(set(values) - set(spec.options))
    if unknown or "alpha" not in values:
        raise TypeError(f"check_options({entry!r}) got {unknown} (it takes {spec.options}, "
                        "alpha included)")
    call = _Call(spec, spec.model if model is None else model)
    checked = {name: option.check(values[name], call) for name, option in OPTIONS.items()
               if name in values}
    alpha = checked.pop("alpha")
    defaults = {f.name: spec.default(f.name) for f in fields(ICPOptions)}
    return CheckedOptions(alpha, ICPOptions(**(defaults | checked)))
