"""The combined loss l~(x, u) of Eq. twisted_cost, for Gaussian transition models.

l~(x, u) = KL(p(x'|x,u) || q(x'|x,u)) + E_p[c(X')] + c_u(u). The expectation is either taken at
the predicted mean (what the authors' code does) or computed by Gauss-Hermite quadrature under
p (what the equation writes); ``expectation`` selects which.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fepilot.core.gaussian import (
    gauss_hermite_expectation,
    gauss_hermite_expectation_cov,
    kl_gaussian,
    kl_gaussian_2d,
    kl_isotropic,
)
from fepilot.core.protocols import StateCost

FloatArray = NDArray[np.float64]
Expectation = Literal["mean", "gauss-hermite"]
EXPECTATIONS: tuple[str, ...] = ("mean", "gauss-hermite")


@dataclass(frozen=True)
class LossTerms:
    """The terms of l~(x, u), each (..., M).

    ``exploration`` is the optional term -explore * IG(x, u) of docs/learning.md
    ("The KL with full covariance, and exploration"); zero by default, broadcast to ``kl``.
    """

    kl: FloatArray
    expected_cost: FloatArray
    action_cost: FloatArray
    exploration: FloatArray = field(default_factory=lambda: np.zeros(()))

    def __post_init__(self) -> None:
        exploration = np.asarray(self.exploration, dtype=np.float64)
        object.__setattr__(self, "exploration", np.broadcast_to(exploration, np.shape(self.kl)))

    @property
    def loss(self) -> FloatArray:
        """l~ = KL + E_p[c] + c_u (Eq. twisted_cost), minus explore * IG when given."""
        loss = self.kl + self.expected_cost + self.action_cost
        if np.any(self.exploration):  # l~_explore = l~ - explore IG (docs/learning.md)
            loss = loss + self.exploration
        return np.asarray(loss, dtype=np.float64)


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


def combined_loss_cov(
    mu_p: FloatArray,
    cov_p: FloatArray,
    mu_q: FloatArray,
    sigma_q: float,
    cost: StateCost,
    action_cost: FloatArray | None = None,
    expectation: Expectation = "mean",
    order: int = 7,
) -> LossTerms:
    """The combined loss l~(x, u) (Eq. twisted_cost) for p with a full covariance.

    The full-covariance counterpart of :func:`combined_loss`: p(x'|x,u) = N(mu_p, cov_p) (for
    example the moment-matched predictive of a learned model, docs/learning.md) and
    q(x'|x,u) = N(mu_q, sigma_q^2 I).

    Parameters
    ----------
    mu_p, mu_q : array (..., M, n)
        Means of p(x'|x,u) and q(x'|x,u) for each state and action.
    cov_p : array (..., M, n, n)
        Covariances of p (anything that broadcasts, e.g. (n, n)).
    sigma_q : float
        Standard deviation of q.
    cost : StateCost
        c(x'), vectorized.
    action_cost : array (M,) or (..., M), optional
        c_u(u); zero by default. The exploration term -explore * IG(x, u) goes into
        ``LossTerms.exploration`` (``dataclasses.replace``), docs/learning.md.
    expectation : {"mean", "gauss-hermite"}
        c(mu_p) (authors' code) or E_p[c(X')] under the full covariance.
    order : int
        Gauss-Hermite nodes per dimension.
    """
    if not sigma_q > 0:
        raise ValueError(f"sigma_q must be positive, got {sigma_q}")
    mu_p = np.asarray(mu_p, dtype=np.float64)
    cov_p = np.asarray(cov_p, dtype=np.float64)
    n = mu_p.shape[-1]
    cov_q = sigma_q**2 * np.eye(n)
    if n == 2:
        kl = kl_gaussian_2d(mu_p, cov_p, mu_q, cov_q)  # KL(p || q), explicit 2 x 2
    else:
        kl = kl_gaussian(mu_p, cov_p, mu_q, cov_q)  # KL(p || q), Cholesky
    kl = np.broadcast_to(kl, np.broadcast_shapes(kl.shape, mu_p.shape[:-1]))
    if expectation == "mean":
        ec = np.asarray(cost(mu_p), dtype=np.float64)  # c(mu_p)
    elif expectation == "gauss-hermite":
        ec = gauss_hermite_expectation_cov(cost, mu_p, cov_p, order=order)  # E_p[c(X')]
    else:
        raise ValueError(f"unknown expectation {expectation!r}: expected one of {EXPECTATIONS}")
    cu = np.zeros_like(kl) if action_cost is None else np.broadcast_to(action_cost, kl.shape)
    return LossTerms(
        kl=np.asarray(kl, dtype=np.float64),
        expected_cost=ec,
        action_cost=np.asarray(cu, dtype=np.float64),
    )
