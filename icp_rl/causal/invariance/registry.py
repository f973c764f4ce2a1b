"""The ``test=`` argument of every ICP: which tests each model offers, and one resolver.

Each model (the linear ICP, the logistic ICP of a binary target, nonlinear ICP) offers
named tests and accepts any callable instead;
[`resolve_test`][icp_rl.causal.invariance.registry.resolve_test] turns the argument into the
canonical name (or the callable) or raises an error that lists the valid names. Names are
read case-insensitively, with ``-`` as ``_``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

__all__ = ["ModelTests", "MODEL_TESTS", "resolve_test", "accepted_tests"]


@dataclass(frozen=True)
class ModelTests:
    """The tests one model accepts for ``test=``.

    Attributes
    ----------
    canonical : mapping of str to str
        Accepted name -> canonical name (aliases map to the name they stand for).
    signature : str
        The signature a callable test must have, as the error messages show it.
    listing : str or None
        How the error messages list the names (default: the list of accepted names).
    context : str
        Said after the unknown name in the error message (e.g. " for a binary target").
    type_error : bool
        Whether an argument that is neither a string nor a callable raises a TypeError
        (else the ValueError of an unknown name).
    """

    canonical: Mapping[str, str]
    signature: str
    listing: str | None = None
    context: str = ""
    type_error: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        """The accepted names, aliases included."""
        return tuple(self.canonical)

    def valid(self) -> str:
        """The valid tests, as the error messages list them."""
        return self.listing if self.listing is not None else str(list(self.names))


_TWO_SAMPLE = "f(residuals_in, residuals_out) -> p-value"

#: The tests of each model: ``"linear"`` (``icp``, ``icp_from_moments``,
#: ``icp_from_block``), ``"logistic"`` (``classification_icp``) and ``"nonlinear"``
#: (``nonlinear_icp``).
MODEL_TESTS: dict[str, ModelTests] = {
    "linear": ModelTests(
        {"approximate": "approximate", "normal": "approximate", "exact": "exact",
         "robust": "robust"}, _TWO_SAMPLE),
    "logistic": ModelTests(
        {"approximate": "approximate", "normal": "approximate", "bootstrap": "bootstrap"},
        _TWO_SAMPLE, listing="'approximate' (alias 'normal'), 'bootstrap'",
        context=" for a binary target", type_error=False),
    "nonlinear": ModelTests(
        {name: name for name in ("residual_distribution", "ks", "target_prediction",
                                 "prediction_gain")},
        "f(residuals, environments) -> p-value"),
}


def accepted_tests(model: str = "linear") -> tuple[str, ...]:
    """The names ``test=`` accepts for ``model`` (aliases included).

    Examples
    --------
    >>> accepted_tests("logistic")
    ('approximate', 'normal', 'bootstrap')
    """
    return MODEL_TESTS[model].names


def resolve_test(test: object, model: str = "linear") -> str | Callable:
    """The canonical name of ``test`` (or the callable itself) among ``model``'s tests.

    Parameters
    ----------
    test : str or callable
        A test name (any case, ``-`` read as ``_``) or a callable test.
    model : {"linear", "logistic", "nonlinear"}, default "linear"
        Whose tests (see ``MODEL_TESTS``).

    Returns
    -------
    str or callable

    Raises
    ------
    ValueError
        For an unknown name (and, for the logistic model, any other non-callable).
    TypeError
        For an argument that is neither a string nor a callable.

    Examples
    --------
    >>> resolve_test("Normal"), resolve_test("target-prediction", "nonlinear")
    ('approximate', 'target_prediction')
    """
    tests = MODEL_TESTS[model]
    if callable(test):
        return test
    if isinstance(test, str):
        key = test.lower().replace("-", "_")
        if key in tests.canonical:
            return tests.canonical[key]
    elif tests.type_error:
        raise TypeError(f"test must be one of {tests.valid()} or a callable "
                        f"{tests.signature}, got {type(test).__name__}")
    raise ValueError(f"unknown test {test!r}{tests.context}; valid tests are "
                     f"{tests.valid()} or a callable {tests.signature}")
