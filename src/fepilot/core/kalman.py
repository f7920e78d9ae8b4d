"""Joint state-parameter filtering: a latent state seen through noise, for a bank of models.

The augmented state xi = (x, theta) stacks a latent state x in R^D, observed as z = x + n with
n ~ N(0, R), and static parameters theta. Its dynamics xi' = f(xi, u) + w, w ~ N(0, Q), are
linearized at the filtered mean (the extended Kalman filter). Every operation is batched over
B models: means (B, n), covariances (B, n, n). ``noise_split`` turns a one-step residual
variance into process and measurement noise hypotheses. Derivations, and the
equation tags cited below: docs/learning.md, "The joint filter".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.bayes import RejectedUpdate

FloatArray = NDArray[np.float64]

__all__ = ["FilterBank", "noise_split"]


def _inverse(S: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Inverses and determinants of a stack (B, D, D); closed form for D <= 2."""
    D = S.shape[-1]
    if D == 1:
        return 1.0 / S, S[:, 0, 0]
    if D == 2:
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.stack([np.stack([S[:, 1, 1], -S[:, 0, 1]], -1),
                            np.stack([-S[:, 1, 0], S[:, 0, 0]], -1)], -2) / det[:, None, None]
        return inv, det
    sign, logdet = np.linalg.slogdet(S)
    return np.linalg.inv(S), sign * np.exp(logdet)


def _as_stack(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    out = np.asarray(a, dtype=np.float64)
    if out.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {out.shape}")
    return out


@dataclass(frozen=True)
class FilterBank:
    """B Gaussian beliefs N(mean_b, cov_b) over xi = (x, theta); x, the first D, is observed.

    Attributes
    ----------
    mean : array (B, n)
    cov : array (B, n, n)
        Symmetric positive definite.
    D : int
        Number of observed components (the first D of xi).
    """

    mean: FloatArray
    cov: FloatArray
    D: int

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float64)
        if mean.ndim != 2 or not 0 < self.D <= mean.shape[1]:
            raise ValueError(f"mean must be (B, n) with n >= D = {self.D}, got {mean.shape}")
        B, n = mean.shape
        cov = _as_stack(self.cov, (B, n, n), "cov")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)

    @classmethod
    def repeat(cls, mean: ArrayLike, cov: ArrayLike, B: int, D: int) -> FilterBank:
        """B copies of one belief (mean (n,), cov (n, n))."""
        m = np.asarray(mean, dtype=np.float64)
        return cls(np.tile(m, (B, 1)), np.tile(np.asarray(cov, dtype=np.float64), (B, 1, 1)), D)

    def __len__(self) -> int:
        return int(self.mean.shape[0])

    def subset(self, index: NDArray[np.intp]) -> FilterBank:
        """The beliefs of the models ``index`` (copies)."""
        return FilterBank(self.mean[index], self.cov[index], self.D)

    def replaced(self, index: NDArray[np.intp], part: FilterBank) -> FilterBank:
        """This bank with the models ``index`` replaced by ``part``'s beliefs (in order)."""
        mean, cov = self.mean.copy(), self.cov.copy()
        mean[index], cov[index] = part.mean, part.cov
        return FilterBank(mean, cov, self.D)

    def predict(self, x_mean: ArrayLike, J: ArrayLike, Q: ArrayLike) -> FilterBank:
        """The time update of x' = f(x, theta) + w; theta is static (Eq. ekf_predict).

        With F = [[J], [0, I]] the Jacobian of (f, theta) at the current mean: the new mean is
        (x_mean, theta) and the covariance F P F^T + diag(Q, 0), computed block by block.

        Parameters
        ----------
        x_mean : array (B, D)
            f at each model's current mean.
        J : array (B, D, n)
            d f / d xi at the current mean.
        Q : array (D, D) or (B, D, D)
            Process noise of x.
        """
        B, n = self.mean.shape
        D = self.D
        J = _as_stack(J, (B, D, n), "J")
        JP = J @ self.cov  # (B, D, n)
        top = JP @ np.swapaxes(J, 1, 2) + np.asarray(Q, dtype=np.float64)  # J P J^T + Q
        cov = self.cov.copy()
        cov[:, :D, :D] = 0.5 * (top + np.swapaxes(top, 1, 2))
        cov[:, :D, D:] = JP[:, :, D:]
        cov[:, D:, :D] = np.swapaxes(JP[:, :, D:], 1, 2)
        mean = self.mean.copy()
        mean[:, :D] = _as_stack(x_mean, (B, D), "x_mean")
        return FilterBank(mean, cov, D)

    def correct(self, innovation: ArrayLike,
                R: ArrayLike) -> tuple[FilterBank, FloatArray, FloatArray]:
        """The measurement update with z = x + n, n ~ N(0, R) (Eq. ekf_update), and the score.

        Parameters
        ----------
        innovation : array (B, D)
            e_b = z - x_mean,b (the caller wraps angles).
        R : array (D, D) or (B, D, D)

        Returns
        -------
        bank : FilterBank
            The corrected beliefs: mean + K e, P - K S K^T with S = P_xx + R, K = P H^T S^-1.
        log_p : array (B,)
            log N(e_b; 0, S_b); summed along a sequence, each model's evidence (Eq.
            ekf_evidence).
        m2 : array (B,)
            The Mahalanobis^2 e_b^T S_b^-1 e_b.

        Raises
        ------
        RejectedUpdate
            If the innovation is not finite, S is not positive definite, or the result is not
            finite and positive definite.
        """
        B, D = len(self), self.D
        e = _as_stack(innovation, (B, D), "innovation")
        if not np.all(np.isfinite(e)):
            raise RejectedUpdate("non-finite innovation")
        S = self.cov[:, :D, :D] + np.asarray(R, dtype=np.float64)  # (B, D, D)
        S_inv, det = _inverse(S)
        positive = bool(np.all(det > 0) and np.all(np.diagonal(S, axis1=1, axis2=2) > 0))
        if D > 2 and positive:  # det > 0 and S_00 > 0 decide it for D <= 2 only
            try:
                np.linalg.cholesky(S)
            except np.linalg.LinAlgError:
                positive = False
        if not positive or not np.all(np.isfinite(S_inv)):
            raise RejectedUpdate("the innovation covariance is not positive definite")
        Se = np.einsum("bij,bj->bi", S_inv, e)
        m2 = np.einsum("bi,bi->b", e, Se)
        log_p = -0.5 * (m2 + np.log(det) + D * math.log(2.0 * math.pi))
        PHt = self.cov[:, :, :D]  # P H^T with H = [I_D 0], (B, n, D)
        mean = self.mean + np.einsum("bij,bj->bi", PHt, Se)  # + K e, K = P H^T S^-1
        cov = self.cov - PHt @ S_inv @ np.swapaxes(PHt, 1, 2)  # - K S K^T
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise RejectedUpdate("non-finite filter update")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise RejectedUpdate("the updated covariance is not positive definite") from None
        return FilterBank(mean, cov, D), log_p, m2

    def reset_observed(self, z: ArrayLike, R: ArrayLike) -> FilterBank:
        """Every model's x set to the measurement z (D,) with covariance R, uncorrelated with
        theta, which keeps its belief: the start of a new chain of observations."""
        D = self.D
        mean, cov = self.mean.copy(), self.cov.copy()
        mean[:, :D] = _as_stack(z, (D,), "z")
        cov[:, :D, :] = 0.0
        cov[:, :, :D] = 0.0
        cov[:, :D, :D] = np.asarray(R, dtype=np.float64)
        return FilterBank(mean, cov, D)

    def forget_parameters(self, lam: float, trace_max: float) -> FilterBank:
        """Exponential forgetting of theta: P_thth / lam, the rest of P unchanged (Eq.
        ekf_forget); a model whose trace(P_thth) / lam would exceed ``trace_max`` keeps it."""
        if lam == 1.0:
            return self
        D = self.D
        tr = np.trace(self.cov[:, D:, D:], axis1=1, axis2=2)
        g = np.where(tr / lam <= trace_max, 1.0 / math.sqrt(lam), 1.0)  # (B,)
        scale = np.ones(self.mean.shape)
        scale[:, D:] = g[:, None]
        return FilterBank(self.mean, self.cov * scale[:, :, None] * scale[:, None, :], D)


def noise_split(gamma0: ArrayLike, rho: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Process and measurement noise (Q, R) of a one-step residual variance split by rho.

    For a random walk x' = x + w seen as z = x + n (w ~ N(0, Q), n ~ N(0, R), white and
    independent) the one-step residual z' - z = w + n' - n has variance gamma0 = Q + 2R; rho
    in (0, 1) is the measurement noise's share 2R / gamma0 (Eq. noise_split). Broadcasts.
    """
    g, r = np.asarray(gamma0, dtype=np.float64), np.asarray(rho, dtype=np.float64)
    if np.any((r <= 0) | (r >= 1)):
        raise ValueError(f"rho must lie in (0, 1), got {rho!r}")
    return (1.0 - r) * g, 0.5 * r * g
