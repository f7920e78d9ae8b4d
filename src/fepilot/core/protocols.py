"""Plug-in points of the framework (Problem 1, items 1-3), as small protocols.

Shapes: x (N, n) states, u (M, m) actions; the models return (N, M, n) means.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class GaussianTransitionModel(Protocol):
    """A state-transition model N(mu(x, u), sigma^2 I): p(x'|x,u) or q(x'|x,u)."""

    sigma: float

    def mean(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Predicted mean, (N, n) x (M, m) -> (N, M, n)."""
        ...


class StateCost(Protocol):
    """The agent's state cost c(x'), vectorized over leading axes: (..., n) -> (...)."""

    def __call__(self, x: FloatArray) -> FloatArray: ...


class ActionCost(Protocol):
    """The agent's action cost c_u(u): (M, m) -> (M,)."""

    def __call__(self, u: FloatArray) -> FloatArray: ...


class PreferenceModel(Protocol):
    """The preference-encoding action prior: log q(u|x) over an action set, (M,) per state."""

    def log_q_u(self, u: FloatArray, u_ref: FloatArray | None) -> FloatArray: ...
