"""The settings of linear MISA: the arguments of
[`select_causal_state`][icp_rl.abstractions.linear_misa.select_causal_state] checked once,
before any data are read, and the level of each of its searches."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..causal._validation import check_alpha, check_int, check_regressor
from ..causal.invariance.nonlinear import GAIN_TOLERANCE
from ._misa_design import SearchOptions, _check_preselection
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


def _regressor_of(model: Any, seed: int) -> tuple[Any, str]:
    """``(regressor, name)`` of ``model=``: None for ``"linear"``."""
    if isinstance(model, str):
        if model not in MODELS:
            raise ValueError(f"model must be one of {list(MODELS)} or a scikit-learn "
                             f"regressor, got {model!r}")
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
        in its order, and resolve ``model`` to a regressor and ``test`` to its default.

        Parameters
        ----------
        alpha, max_set_size, test, actions, on_rejected, model, method, check, progress,
        preselection, max_preselected, tolerance, n_folds, seed
            As in [`select_causal_state`][icp_rl.abstractions.linear_misa.select_causal_state].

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
        seed = check_int(seed, "seed", 0)
        n_folds = check_int(n_folds, "n_folds", 2)
        regressor, model_name = _regressor_of(model, seed)
        if method == "ias" and regressor is not None:
            raise ValueError("method='ias' needs model='linear' (Invariant Ancestry Search "
                             "runs on the linear ICP tests)")
        if method == "ias" and preselection is not None:
            raise ValueError("preselection is not available with method='ias' (the "
                             "Bonferroni level counts the sets searched); pass max_set_size "
                             "instead")
        _check_preselection(preselection, regressor is not None)
        if test is None:
            test = "approximate" if regressor is None else "prediction_gain"
        search = SearchOptions(method=method, test=test, max_set_size=max_set_size,
                               progress=progress, preselection=preselection,
                               max_preselected=max_preselected, regressor=regressor,
                               n_folds=n_folds, seed=seed, tolerance=tolerance)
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
