"""Gaussian building blocks of the combined loss l~ (Eq. twisted_cost).

Shapes: ``...`` is any batch shape (typically (N, M) for N states and M actions), D the
dimension of the state.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def kl_gaussian(
    mu_p: ArrayLike, cov_p: ArrayLike, mu_q: ArrayLike, cov_q: ArrayLike
) -> FloatArray:
    """KL(N(mu_p, cov_p) || N(mu_q, cov_q)) in closed form, batched.

    Parameters
    ----------
    mu_p, mu_q : array (..., D)
        Means.
    cov_p, cov_q : array (..., D, D)
        Symmetric positive-definite covariances (broadcast against the means' batch shape).

    Returns
    -------
    array (...)
        0.5 [tr(S_q^-1 S_p) + (mu_q - mu_p)^T S_q^-1 (mu_q - mu_p) - D + log det S_q - log det S_p].
    """
    mu_p = np.asarray(mu_p, dtype=np.float64)
    mu_q = np.asarray(mu_q, dtype=np.float64)
    cov_p = np.asarray(cov_p, dtype=np.float64)
    cov_q = np.asarray(cov_q, dtype=np.float64)
    D = mu_p.shape[-1]
    if mu_q.shape[-1] != D or cov_p.shape[-2:] != (D, D) or cov_q.shape[-2:] != (D, D):
        raise ValueError(
            f"shape mismatch: mu_p {mu_p.shape}, mu_q {mu_q.shape}, cov_p {cov_p.shape}, "
            f"cov_q {cov_q.shape}; expected (..., D) means and (..., D, D) covariances"
        )
    L_q = np.linalg.cholesky(cov_q)
    L_p = np.linalg.cholesky(cov_p)
    diff = (mu_q - mu_p)[..., None]
    # Solve with the Cholesky factor: S_q^-1 = L_q^-T L_q^-1.
    L_q_b = np.broadcast_to(L_q, np.broadcast_shapes(L_q.shape, (*diff.shape[:-2], D, D)))
    z = np.linalg.solve(L_q_b, np.broadcast_to(diff, (*L_q_b.shape[:-1], 1)))
    mahalanobis = np.sum(z[..., 0] ** 2, axis=-1)
    L_q_p = np.broadcast_to(L_q, np.broadcast_shapes(L_q.shape, L_p.shape))
    A = np.linalg.solve(L_q_p, np.broadcast_to(L_p, L_q_p.shape))
    trace = np.sum(A**2, axis=(-2, -1))  # tr(S_q^-1 S_p) = ||L_q^-1 L_p||_F^2
    logdet_q = 2.0 * np.sum(np.log(np.diagonal(L_q, axis1=-2, axis2=-1)), axis=-1)
    logdet_p = 2.0 * np.sum(np.log(np.diagonal(L_p, axis1=-2, axis2=-1)), axis=-1)
    return np.asarray(0.5 * (trace + mahalanobis - D + logdet_q - logdet_p), dtype=np.float64)


def kl_isotropic(
    mu_p: ArrayLike, mu_q: ArrayLike, sigma_p: float, sigma_q: float | None = None
) -> FloatArray:
    """KL(N(mu_p, sigma_p^2 I) || N(mu_q, sigma_q^2 I)), the fast isotropic path, batched.

    With sigma_p = sigma_q = sigma this is ||mu_p - mu_q||^2 / (2 sigma^2), the expression the
    paper uses (Sec. "Control Pipeline").

    Parameters
    ----------
    mu_p, mu_q : array (..., D)
    sigma_p, sigma_q : float
        Standard deviations; ``sigma_q`` defaults to ``sigma_p``.
    """
    mu_p = np.asarray(mu_p, dtype=np.float64)
    mu_q = np.asarray(mu_q, dtype=np.float64)
    sigma_q = sigma_p if sigma_q is None else sigma_q
    if not (sigma_p > 0 and sigma_q > 0):
        raise ValueError(f"standard deviations must be positive, got {sigma_p}, {sigma_q}")
    D = mu_p.shape[-1]
    sq = np.sum((mu_p - mu_q) ** 2, axis=-1)
    ratio = (sigma_p / sigma_q) ** 2
    # KL of isotropic Gaussians: 0.5 [D r + ||dmu||^2 / s_q^2 - D - D log r], r = s_p^2 / s_q^2.
    return np.asarray(
        0.5 * (D * ratio + sq / sigma_q**2 - D - D * np.log(ratio)), dtype=np.float64
    )


@lru_cache(maxsize=32)
def _hermite_rule(order: int, dim: int) -> tuple[FloatArray, FloatArray]:
    """Tensor Gauss-Hermite nodes (K^dim, dim) and weights (K^dim,) for E over N(0, I)."""
    t, w = np.polynomial.hermite.hermgauss(order)
    # Change of variables x = sqrt(2) t turns the physicists' weight exp(-t^2) into N(0, 1).
    nodes_1d = np.sqrt(2.0) * t
    weights_1d = w / np.sqrt(np.pi)
    grids = np.meshgrid(*([nodes_1d] * dim), indexing="ij")
    nodes = np.stack([g.ravel() for g in grids], axis=-1)
    wgrids = np.meshgrid(*([weights_1d] * dim), indexing="ij")
    weights = np.prod(np.stack([g.ravel() for g in wgrids], axis=-1), axis=-1)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


def gauss_hermite_expectation(
    f: Callable[[FloatArray], FloatArray],
    mu: ArrayLike,
    sigma: ArrayLike,
    order: int = 7,
) -> FloatArray:
    """E_{X ~ N(mu, diag(sigma^2))}[f(X)] by a tensor Gauss-Hermite rule, batched.

    Exact for polynomials of degree up to 2 * order - 1 in each coordinate.

    Parameters
    ----------
    f : callable
        Vectorized over leading axes: maps (..., D) points to (...) values.
    mu : array (..., D)
        Means.
    sigma : float or array (D,) or (..., D)
        Standard deviations per coordinate.
    order : int
        Nodes per dimension (K); the rule evaluates f at K^D points per mean.

    Returns
    -------
    array (...)
    """
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    mu = np.asarray(mu, dtype=np.float64)
    sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), mu.shape)
    nodes, weights = _hermite_rule(order, mu.shape[-1])
    points = mu[..., None, :] + sigma[..., None, :] * nodes  # (..., K^D, D)
    values = np.asarray(f(points), dtype=np.float64)  # (..., K^D)
    return np.asarray(values @ weights, dtype=np.float64)


def kl_gaussian_2d(
    mu_p: ArrayLike, cov_p: ArrayLike, mu_q: ArrayLike, cov_q: ArrayLike
) -> FloatArray:
    """KL(N(mu_p, cov_p) || N(mu_q, cov_q)) for D = 2 with explicit 2 x 2 algebra, batched.

    The same value as :func:`kl_gaussian` (up to rounding), without ``np.linalg``: the inverse
    and the determinants of 2 x 2 matrices are written out, so it is cheap on (N, M) batches.

    Parameters
    ----------
    mu_p, mu_q : array (..., 2)
    cov_p, cov_q : array (..., 2, 2)
        Symmetric positive-definite covariances; all four broadcast against each other.

    Returns
    -------
    array (...)

    Raises
    ------
    ValueError
        On a shape other than (..., 2) / (..., 2, 2), or a covariance whose determinant or
        diagonal is not positive.
    """
    mu_p = np.asarray(mu_p, dtype=np.float64)
    mu_q = np.asarray(mu_q, dtype=np.float64)
    cov_p = np.asarray(cov_p, dtype=np.float64)
    cov_q = np.asarray(cov_q, dtype=np.float64)
    if mu_p.shape[-1:] != (2,) or mu_q.shape[-1:] != (2,) or cov_p.shape[-2:] != (2, 2) or (
        cov_q.shape[-2:] != (2, 2)
    ):
        raise ValueError(
            f"kl_gaussian_2d needs (..., 2) means and (..., 2, 2) covariances, got mu_p "
            f"{mu_p.shape}, cov_p {cov_p.shape}, mu_q {mu_q.shape}, cov_q {cov_q.shape}"
        )
    p00, p01, p10, p11 = cov_p[..., 0, 0], cov_p[..., 0, 1], cov_p[..., 1, 0], cov_p[..., 1, 1]
    a, b, c, d = cov_q[..., 0, 0], cov_q[..., 0, 1], cov_q[..., 1, 0], cov_q[..., 1, 1]
    det_p = p00 * p11 - p01 * p10
    det_q = a * d - b * c
    if not (np.all(det_p > 0) and np.all(det_q > 0) and np.all(p00 > 0) and np.all(a > 0)):
        raise ValueError("kl_gaussian_2d: a covariance is not positive definite")
    x0, x1 = mu_q[..., 0] - mu_p[..., 0], mu_q[..., 1] - mu_p[..., 1]
    # S_q^-1 = [[d, -b], [-c, a]] / det_q
    trace = (d * p00 - b * p10 - c * p01 + a * p11) / det_q  # tr(S_q^-1 S_p)
    mahalanobis = (d * x0 * x0 - (b + c) * x0 * x1 + a * x1 * x1) / det_q
    # KL of Gaussians: 0.5 [tr + mahalanobis - D + log det S_q - log det S_p], D = 2
    return np.asarray(
        0.5 * (trace + mahalanobis - 2.0 + np.log(det_q) - np.log(det_p)), dtype=np.float64
    )


def gauss_hermite_expectation_cov(
    f: Callable[[FloatArray], FloatArray],
    mu: ArrayLike,
    cov: ArrayLike,
    order: int = 7,
) -> FloatArray:
    """E_{X ~ N(mu, cov)}[f(X)] with a full covariance, by a tensor Gauss-Hermite rule.

    The standard-normal nodes z are mapped through the Cholesky factor, X = mu + L z with
    L L^T = cov; exact for polynomials of degree up to 2 * order - 1 in z.

    Parameters
    ----------
    f : callable
        Vectorized over leading axes: maps (..., D) points to (...) values.
    mu : array (..., D)
        Means.
    cov : array (D, D) or (..., D, D)
        Symmetric positive-definite covariances, broadcast against ``mu``'s batch shape.
    order : int
        Nodes per dimension (K); f is evaluated at K^D points per mean.

    Returns
    -------
    array (...)
    """
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    mu = np.asarray(mu, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    D = mu.shape[-1]
    if cov.shape[-2:] != (D, D):
        raise ValueError(f"cov must be (..., {D}, {D}) for mu {mu.shape}, got {cov.shape}")
    L = np.linalg.cholesky(cov)  # (..., D, D)
    nodes, weights = _hermite_rule(order, D)  # (K^D, D), (K^D,)
    offsets = np.einsum("...ij,kj->...ki", L, nodes)  # L z for every node, (..., K^D, D)
    points = mu[..., None, :] + offsets  # (..., K^D, D)
    values = np.asarray(f(points), dtype=np.float64)  # (..., K^D)
    return np.asarray(values @ weights, dtype=np.float64)
