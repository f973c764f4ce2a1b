"""Hypothesis strategies for property-based tests of invariance-based methods.

Requires the optional ``hypothesis`` dependency (``pip install icp_rl[dev]``);
nothing else in ``icp_rl`` imports this module. Each strategy draws a seed
(and a few sizes) with hypothesis and uses numpy for everything else, so that
examples stay small, fast and reproducible.

Examples
--------
>>> from hypothesis import given, settings
>>> from icp_rl.testing import multi_environment_data
>>> @settings(max_examples=5, deadline=None)
... @given(multi_environment_data(max_variables=4))
... def test_shapes(data):
...     assert len(data.X) == len(data.y) == len(data.environments)
>>> test_shapes()
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

try:
    from hypothesis import strategies as st
except ImportError as exc:  # pragma: no cover - exercised by a test with hypothesis hidden
    raise ImportError(
        "icp_rl.testing needs the optional dependency 'hypothesis'; "
        "install it with `pip install icp_rl[dev]`"
    ) from exc

from icp_rl.causal.scm import (
    INTERVENTION_KINDS,
    NOISE_KINDS,
    SCM,
    Intervention,
    random_interventions,
    random_scm,
)

__all__ = ["MultiEnvironmentData", "multi_environment_data", "scms"]

_SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


@dataclass(frozen=True)
class MultiEnvironmentData:
    """A dataset drawn from a known SCM under several environments.

    Attributes
    ----------
    X : pandas.DataFrame
        Predictors (columns ``scm.predictors``; the target is excluded).
    y : numpy.ndarray
        Target values.
    environments : numpy.ndarray
        Integer environment label per row (``0 .. n_environments - 1``).
    scm : SCM
        The generating model.
    interventions : dict
        ``{label: [Intervention, ...]}``; never on the target.
    parents : frozenset of str
        True parents of the target (always an invariant set here).
    seed : int
        The numpy seed used for the draw.
    """

    X: pd.DataFrame
    y: np.ndarray
    environments: np.ndarray
    scm: SCM
    interventions: dict[Hashable, list[Intervention]]
    parents: frozenset[str]
    seed: int = field(default=0)

    @property
    def parent_indices(self) -> list[int]:
        """Sorted column indices of ``parents`` in ``X``."""
        return self.scm.feature_indices(self.parents)

    @property
    def n_environments(self) -> int:
        """Number of distinct environments."""
        return len(np.unique(self.environments))


def _check_bounds(low: int, high: int, name_low: str, name_high: str, minimum: int) -> None:
    for name, v in ((name_low, low), (name_high, high)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise TypeError(f"{name} must be an int, got {type(v).__name__}")
    if low < minimum or high < low:
        raise ValueError(f"need {minimum} <= {name_low} <= {name_high}, got {low} and {high}")


def scms(max_variables: int = 6, *, min_variables: int = 3, max_expected_degree: float = 2.5,
         nonlinear: bool | None = False,
         noise: str | None = "gaussian") -> st.SearchStrategy[SCM]:
    """Strategy for random SCMs from [`random_scm`][icp_rl.causal.scm.random_scm].

    Parameters
    ----------
    max_variables, min_variables : int
        Bounds on the number of variables, target included (``min_variables >= 2``).
    max_expected_degree : float
        Expected degree is drawn uniformly from ``[0.5, max_expected_degree]``.
    nonlinear : bool or None
        ``None`` lets hypothesis choose.
    noise : str or None
        Noise kind (or ``"mixed"``); ``None`` lets hypothesis choose one.

    Returns
    -------
    hypothesis.strategies.SearchStrategy of SCM
        Target ``"Y"`` with at least one parent (and one child if >= 3 variables).
    """
    _check_bounds(min_variables, max_variables, "min_variables", "max_variables", 2)
    if not 0.5 <= max_expected_degree < float("inf"):
        raise ValueError(f"max_expected_degree must be finite and >= 0.5, "
                         f"got {max_expected_degree}")
    if noise is not None and noise not in (*NOISE_KINDS, "mixed"):
        raise ValueError(f"noise must be None or one of {(*NOISE_KINDS, 'mixed')}, got {noise!r}")
    return _scms(min_variables, max_variables, max_expected_degree, nonlinear, noise)


@st.composite
def _scms(draw: st.DrawFn, min_variables: int, max_variables: int, max_degree: float,
          nonlinear: bool | None, noise: str | None) -> SCM:
    n = draw(st.integers(min_variables, max_variables))
    if nonlinear is None:
        nonlinear = draw(st.booleans())
    if noise is None:
        noise = draw(st.sampled_from((*NOISE_KINDS, "mixed")))
    rng = np.random.default_rng(draw(_SEEDS))
    degree = float(rng.uniform(0.5, max_degree))
    return random_scm(n, degree, nonlinear=bool(nonlinear), noise=noise, rng=rng)


def multi_environment_data(max_variables: int = 6, min_environments: int = 2,
                           max_environments: int = 4, min_rows: int = 50, max_rows: int = 300, *,
                           min_variables: int = 3, max_intervened: int = 2,
                           kinds: tuple[str, ...] = INTERVENTION_KINDS,
                           include_observational: bool = True, nonlinear: bool | None = False,
                           noise: str | None = "gaussian"
                           ) -> st.SearchStrategy[MultiEnvironmentData]:
    """Strategy for a multi-environment dataset with known causal truth.

    Draws an SCM (see [`scms`][icp_rl.testing.scms]), a number of environments, random
    interventions per environment (never on the target, so the parents of the
    target are invariant) and ``min_rows..max_rows`` rows per environment.

    Parameters
    ----------
    max_variables, min_variables : int
        Bounds on the number of variables, target included.
    min_environments, max_environments : int
        Bounds on the number of environments (>= 1).
    min_rows, max_rows : int
        Bounds on the number of rows *per environment* (>= 1).
    max_intervened : int
        At most this many variables are intervened on per environment.
    kinds : tuple of str
        Intervention kinds to draw from (see ``random_interventions``).
    include_observational : bool
        Make environment 0 observational (no interventions).
    nonlinear, noise
        Passed to [`scms`][icp_rl.testing.scms].

    Returns
    -------
    hypothesis.strategies.SearchStrategy of MultiEnvironmentData
    """
    _check_bounds(min_environments, max_environments, "min_environments", "max_environments", 1)
    _check_bounds(min_rows, max_rows, "min_rows", "max_rows", 1)
    if isinstance(max_intervened, bool) or not isinstance(max_intervened, int) \
            or max_intervened < 1:
        raise ValueError(f"max_intervened must be an int >= 1, got {max_intervened!r}")
    kinds = tuple(kinds)
    if not kinds or any(k not in INTERVENTION_KINDS for k in kinds):
        raise ValueError(f"kinds must be a non-empty subset of {INTERVENTION_KINDS}, got {kinds}")
    scm_strategy = scms(max_variables, min_variables=min_variables, nonlinear=nonlinear,
                        noise=noise)
    return _multi_environment_data(scm_strategy, min_environments, max_environments, min_rows,
                                   max_rows, max_intervened, kinds, include_observational)


@st.composite
def _multi_environment_data(draw: st.DrawFn, scm_strategy: st.SearchStrategy[SCM],
                            min_environments: int, max_environments: int, min_rows: int,
                            max_rows: int, max_intervened: int, kinds: tuple[str, ...],
                            include_observational: bool) -> MultiEnvironmentData:
    scm = draw(scm_strategy)
    n_env = draw(st.integers(min_environments, max_environments))
    sizes = {e: draw(st.integers(min_rows, max_rows)) for e in range(n_env)}
    seed = draw(_SEEDS)
    rng = np.random.default_rng(seed)
    cap = min(max_intervened, len(scm.predictors))
    interventions = {
        e: [] if include_observational and e == 0 else random_interventions(
            scm, n_variables=int(rng.integers(1, cap + 1)), kinds=kinds, rng=rng)
        for e in range(n_env)
    }
    X, y, env = scm.sample_environments(sizes, interventions, rng=rng)
    return MultiEnvironmentData(X=X, y=y, environments=env, scm=scm, interventions=interventions,
                                parents=frozenset(scm.parents()), seed=seed)
