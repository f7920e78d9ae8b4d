"""The combined loss l~(x, u) of Eq. twisted_cost, for Gaussian transition models.

l~(x, u) = KL(p(x'|x,u) || q(x'|x,u)) + E_p[c(X')] + c_u(u). The expectation is either taken at
the predicted mean (what the authors' code does) or computed by Gauss-Hermite quadrature under
p (what the equation writes); ``expectation`` selects which.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fepilot.core.gaussian import gauss_hermite_expectation, kl_isotropic
from fepilot.core.protocols import StateCost

FloatArray = NDArray[np.float64]
Expectation = Literal["mean", "gauss-hermite"]
EXPECTATIONS: tuple[str, ...] = ("mean", "gauss-hermite")


@dataclass(frozen=True)
class LossTerms:
    """The three terms of l~(x, u), each (..., M)."""

    kl: FloatArray
    expected_cost: FloatArray
    action_cost: FloatArray

    @property
    def loss(self) -> FloatArray:
        """l~ = KL + E_p[c] + c_u (Eq. twisted_cost)."""
        return np.asarray(self.kl + self.expected_cost + self.action_cost, dtype=np.float64)


def expected_state_cost(
    cost: StateCost,
    mu_p: FloatArray,
    sigma_p: float,
    expectation: Expectation = "mean",
    order: int = 7,
) -> FloatArray:
    """E_{X' ~ N(mu_p, sigma_p^2 I)}[c(X')], or c(mu_p) for ``expectation="mean"``.

    Parameters
    ----------
    cost : StateCost
        Vectorized state cost, (..., n) -> (...).
    mu_p : array (..., n)
        Mean of the environment model.
    sigma_p : float
        Its standard deviation.
    expectation : {"mean", "gauss-hermite"}
        Point estimate at the mean (authors' code) or the expectation of Eq. twisted_cost.
    order : int
        Gauss-Hermite nodes per dimension.
    """
    if expectation == "mean":
        return np.asarray(cost(mu_p), dtype=np.float64)
    if expectation == "gauss-hermite":
        return gauss_hermite_expectation(cost, mu_p, sigma_p, order=order)
    raise ValueError(f"unknown expectation {expectation!r}: expected one of {EXPECTATIONS}")


def combined_loss(
    mu_p: FloatArray,
    sigma_p: float,
    mu_q: FloatArray,
    sigma_q: float,
    cost: StateCost,
    action_cost: FloatArray | None = None,
    expectation: Expectation = "mean",
    order: int = 7,
) -> LossTerms:
    """The combined loss l~(x, u) (Eq. twisted_cost) for isotropic Gaussian models.

    Parameters
    ----------
    mu_p, mu_q : array (..., M, n)
        Means of p(x'|x,u) and q(x'|x,u) for each state and action.
    sigma_p, sigma_q : float
        Their standard deviations.
    cost : StateCost
        c(x'), vectorized.
    action_cost : array (M,), optional
        c_u(u); zero by default, as in the paper's experiments.
    """
    kl = kl_isotropic(mu_p, mu_q, sigma_p, sigma_q)  # KL(p || q) of isotropic Gaussians
    ec = expected_state_cost(cost, mu_p, sigma_p, expectation, order)  # E_p[c(X')]
    cu = np.zeros_like(kl) if action_cost is None else np.broadcast_to(action_cost, kl.shape)
    return LossTerms(kl=kl, expected_cost=ec, action_cost=np.asarray(cu, dtype=np.float64))
