"""Exceptions of the numerical core."""

from __future__ import annotations


class CoreError(Exception):
    """Base class of every error the numerical core raises."""


class ModelSpecError(CoreError, ValueError):
    """A model description is malformed: names the offending key and why.

    Parameters
    ----------
    key
        Dotted path of the offending key, e.g. ``links[1].stiffness``.
    reason
        Human-readable explanation.
    """

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}" if key else reason)


class UnphysicalModelError(CoreError):
    """The model is physically impossible for the requested computation.

    Raised for a singular mass matrix or for an undamped (or unstable) mode
    when a stationary covariance is asked for: no finite answer exists, so
    none is returned.
    """


class NumericalError(CoreError, ArithmeticError):
    """A computation gave non-finite values or failed numerically.

    What inputs far outside the model's range (a speed of 1e300 m/s, say)
    lead to: no finite answer, so none is returned.
    """


class SingularMassMatrixError(UnphysicalModelError):
    """The mass matrix of the free coordinates is not positive definite."""


class NoStationaryCovarianceError(UnphysicalModelError):
    """A mode is undamped or unstable: the stationary covariance diverges."""
