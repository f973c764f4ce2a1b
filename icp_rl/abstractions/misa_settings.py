"""The settings of linear MISA: the arguments of
[`select_causal_state`][icp_rl.select_causal_state] checked once,
before any data are read, and the level of each of its searches."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..causal._validation import check_alpha, check_regressor
from ..causal.invariance.nonlinear import GAIN_TOLERANCE
from ..causal.options import check_options
from ._misa_design import SearchOptions
from .misa_data import needs_rows

__all__ = ["MisaSettings", "default_nonlinear_regressor", "per_test_level"]

ACTION_MODES = ("covariate", "candidate", "ignore")
ON_REJECTED = ("significant", "keep_all", "skip", "raise")
MODELS = ("linear", "nonlinear")
METHODS = ("icp", "ias")
BONFERRONI = ("calls", "paper")


def default_nonlinear_regressor(seed: int = 0):
    """The regressor of ``model="nonlinear"``: ``RandomForestRegressor(n_estimators=30,
    min_samples_leaf=5, n_jobs=1)``: untuned, deterministic given ``seed``, single-threaded
    (see ``benchmarks/misa_real_envs.py`` for its cost). Extremely randomised trees are
    faster but unsuitable: their random thresholds fit much better once a binary
    environment column is added, which the prediction-gain test would read as a gain.

    Examples
    --------
    >>> default_nonlinear_regressor().get_params()["n_estimators"]
    30
    """
    from sklearn.ensemble import RandomForestRegressor

    return RandomForestRegressor(n_estimators=30, min_samples_leaf=5, n_jobs=1,
                                 random_state=seed)


def _model_kind(model: Any) -> str:
    """``"linear"`` or ``"nonlinear"``: whose tests and preselections ``model=`` takes."""
    if isinstance(model, str) and model not in MODELS:
        raise ValueError(f"model must be one of {list(MODELS)} or a scikit-learn "
                         f"regressor, got {model!r}")
    return "linear" if isinstance(model, str) and model == "linear" else "nonlinear"


def _regressor_of(model: Any, seed: int) -> tuple[Any, str]:
    """``(regressor, name)`` of ``model=``: None for ``"linear"``."""
    if isinstance(model, str):
        return (None if model == "linear" else default_nonlinear_regressor(seed)), model
    return check_regressor(model, seed), repr(model)


@dataclass(frozen=True)
class MisaSettings:
    """The checked arguments of ``select_causal_state`` that do not depend on the data.

    Attributes
    ----------
    alpha : float
        The overall level: of the union bound over the searches and of the
        model-irrelevance self-check. No search runs at ``alpha`` itself; each takes its
        level explicitly (``alpha_per_test`` and its shares, see
        [`per_test_level`][icp_rl.abstractions.misa_settings.per_test_level]).
    actions : {"covariate", "candidate", "ignore"}
    on_rejected : {"significant", "keep_all", "skip", "raise"}
    check : bool
        Whether the model-irrelevance self-check runs.
    model_name : str
        ``"linear"``, ``"nonlinear"`` or the regressor's ``repr``.
    search : SearchOptions
        How each target is searched (method, test, regressor, ...), without a level.
    """

    alpha: float
    actions: str = "covariate"
    on_rejected: str = "significant"
    check: bool = True
    model_name: str = "linear"
    search: SearchOptions = field(default_factory=SearchOptions)

    @property
    def method(self) -> str:
        return self.search.method

    @property
    def regressor(self) -> Any:
        return self.search.regressor

    @property
    def needs_rows(self) -> bool:
        """Whether the searches need the rows rather than their moments."""
        return self.regressor is not None or needs_rows(self.search.test,
                                                        self.search.preselection)

    @classmethod
    def from_arguments(cls, alpha: float = 0.05, *, max_set_size: int | None = None,
                       test: Any = None, actions: str = "covariate",
                       on_rejected: str = "significant", model: Any = "linear",
                       method: str = "icp", check: bool = True,
                       progress: bool | None = None, preselection: str | None = None,
                       max_preselected: int = 8, tolerance: float = GAIN_TOLERANCE,
                       n_folds: int = 2, seed: int = 0) -> MisaSettings:
        """Check the arguments of ``select_causal_state`` (the same names and defaults),
        and resolve ``model`` to a regressor and ``test`` to its default.

        The ICP options are checked by
        [`check_options`][icp_rl.causal.options.check_options], with the messages of
        every ICP entry point; ``test`` is stored as its canonical name. Two defaults
        differ from those of ``icp`` and ``nonlinear_icp`` (docs/icp_more.md): ``test``
        (None: the model's own test, ``"approximate"`` for ``model="linear"``,
        ``"prediction_gain"`` for a nonlinear model) and ``n_folds`` (2; the reason is
        given in ``select_causal_state``).

        Parameters
        ----------
        alpha, max_set_size, test, actions, on_rejected, model, method, check, progress,
        preselection, max_preselected, tolerance, n_folds, seed
            As in [`select_causal_state`][icp_rl.select_causal_state].

        Returns
        -------
        MisaSettings

        Raises
        ------
        ValueError, TypeError
            Naming the first argument that is not valid.

        Examples
        --------
        >>> s = MisaSettings.from_arguments(0.1, on_rejected="keep_all")
        >>> s.alpha, s.on_rejected, s.search.test, s.needs_rows
        (0.1, 'keep_all', 'approximate', False)
        """
        alpha = check_alpha(alpha)
        for name, value, valid in (("actions", actions, ACTION_MODES),
                                   ("on_rejected", on_rejected, ON_REJECTED),
                                   ("method", method, METHODS)):
            if value not in valid:
                raise ValueError(f"{name} must be one of {list(valid)}, got {value!r}")
        kind = _model_kind(model)
        if test is None:
            test = "approximate" if kind == "linear" else "prediction_gain"
        _, o = check_options(
            "select_causal_state", model=kind, alpha=alpha, max_set_size=max_set_size,
            test=test, progress=progress, preselection=preselection,
            max_preselected=max_preselected, tolerance=tolerance, n_folds=n_folds, seed=seed)
        regressor, model_name = _regressor_of(model, o.seed)
        if method == "ias" and regressor is not None:
            raise ValueError("method='ias' needs model='linear' (Invariant Ancestry Search "
                             "runs on the linear ICP tests)")
        if method == "ias" and preselection is not None:
            raise ValueError("preselection is not available with method='ias' (the "
                             "Bonferroni level counts the sets searched); pass max_set_size "
                             "instead")
        search = SearchOptions(method=method, test=o.test, max_set_size=o.max_set_size,
                               progress=o.progress, preselection=o.preselection,
                               max_preselected=o.max_preselected, regressor=regressor,
                               n_folds=o.n_folds, seed=o.seed, tolerance=o.tolerance)
        return cls(alpha=alpha, actions=actions, on_rejected=on_rejected, check=check,
                   model_name=model_name, search=search)


def per_test_level(alpha: float, state_dim: int, bonferroni: str, method: str) -> float:
    """``alpha_per_test``, the level of each target's search: one share of ``alpha`` for each
    possible target, the reward and every state variable, ``alpha / (state_dim + 1)``;
    with ``bonferroni="paper"`` and ``method="icp"`` the paper's ``alpha / state_dim``
    (which misses one).

    Examples
    --------
    >>> per_test_level(0.05, 4, "calls", "icp"), per_test_level(0.05, 4, "paper", "icp")
    (0.01, 0.0125)
    >>> per_test_level(0.05, 4, "paper", "ias")
    0.01
    """
    if bonferroni not in BONFERRONI:
        raise ValueError(f"bonferroni must be 'calls' or 'paper', got {bonferroni!r}")
    paper = bonferroni == "paper" and method == "icp"
    return alpha / state_dim if paper else alpha / (state_dim + 1)
