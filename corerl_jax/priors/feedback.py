"""The linear state-feedback protocol: what a robust certificate needs to know of a prior.

A prior that is ``u = clip(u0 + K (obs - obs0), low, high)`` says so by a method
``linear_feedback() -> LinearFeedback`` (docs/stability.md shows one); ``model_error``
is the design model's ``(mass_error, length_error)``. A prior without it is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["LinearFeedback", "NotLinearFeedbackError", "linear_feedback"]


class NotLinearFeedbackError(ValueError):
    """The prior is not a linear state-feedback law about an equilibrium."""


@dataclasses.dataclass(frozen=True, eq=False)
class LinearFeedback:
    """``u = clip(u0 + K (obs - obs0), low, high)`` in float64: ``K [m, o]``, ``obs0 [o]``."""

    K: np.ndarray
    obs0: np.ndarray
    u0: np.ndarray
    low: np.ndarray
    high: np.ndarray
    model_error: tuple[float, float] | None = None

    def __post_init__(self):
        K = np.atleast_2d(np.asarray(self.K, np.float64))
        m, o = K.shape
        fields = {"K": K}
        for name, size in (("obs0", o), ("u0", m), ("low", m), ("high", m)):
            v = np.asarray(getattr(self, name), np.float64).reshape(-1)
            if v.size == 1 and size > 1:
                v = np.full(size, float(v[0]))
            if v.shape != (size,) or not np.all(np.isfinite(v)):
                raise ValueError(f"LinearFeedback.{name}: expected {size} finite numbers,"
                                 f" got {getattr(self, name)!r}")
            fields[name] = v
        if not np.all(np.isfinite(K)):
            raise ValueError("LinearFeedback.K must be finite")
        if not np.all(fields["low"] < fields["high"]):
            raise ValueError("LinearFeedback: low must be < high")
        if not np.all((fields["low"] <= fields["u0"]) & (fields["u0"] <= fields["high"])):
            raise ValueError("LinearFeedback.u0 must lie within [low, high]")
        for k, v in fields.items():
            object.__setattr__(self, k, v)
        if self.model_error is not None:
            me = tuple(float(v) for v in self.model_error)
            if len(me) != 2 or not all(np.isfinite(v) and v > -1 for v in me):
                raise ValueError("LinearFeedback.model_error: expected (mass_error,"
                                 f" length_error), each > -1, got {self.model_error!r}")
            object.__setattr__(self, "model_error", me)

    def __call__(self, obs) -> np.ndarray:
        """The law itself, in float64 NumPy (``obs [o] -> u [m]``)."""
        return np.clip(self.u0 + self.K @ (np.asarray(obs, np.float64) - self.obs0),
                       self.low, self.high)


def linear_feedback(prior) -> LinearFeedback:
    """``prior.linear_feedback()``, else :class:`NotLinearFeedbackError`."""
    fn = getattr(prior, "linear_feedback", None)
    if not callable(fn):
        raise NotLinearFeedbackError(
            f"prior {type(prior).__name__} is not a linear state-feedback law (no"
            " linear_feedback() method, corerl_jax/priors/feedback.py): the robust"
            " certificate needs u = clip(u0 + K (obs - obs0), low, high), not a bang-bang,"
            " PID or learned prior")
    fb = fn()
    if not isinstance(fb, LinearFeedback):
        raise NotLinearFeedbackError(f"prior {type(prior).__name__}.linear_feedback() returned"
                                f" {type(fb).__name__}, expected a LinearFeedback")
    return fb
