"""Conjugate Bayesian linear regression: the matrix-normal-inverse-Wishart (MNIW) posterior.

Model y = Theta phi + e, e ~ N(0, Sigma), with y (D,), phi (F,), Theta (D, F) and the prior
Theta | Sigma ~ MN(M0, Sigma, V0) (cov vec Theta = V0 kron Sigma), Sigma ~ IW(Psi0, nu0).
The derivations (batch and recursive update, forgetting, windup guard, predictive,
information gain) are in docs/learning.md; the equation tags below refer to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

FloatArray = NDArray[np.float64]

__all__ = ["MNIWBank", "MNIWPosterior", "RejectedUpdate"]

#: Relative tolerance of the symmetry check of V and Psi.
SYMMETRY_RTOL = 1e-9


class RejectedUpdate(ValueError):  # noqa: N818 (the name the callers catch)
    """An observation the posterior refused (non-finite, or a numerically broken update).

    The posterior that raised it is unchanged (it is immutable); the message says why.
    """


def _frozen(a: FloatArray) -> FloatArray:
    """A read-only contiguous float64 copy."""
    out = np.array(a, dtype=np.float64, order="C", copy=True)
    out.setflags(write=False)
    return out


def _spd(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    """Validate a symmetric positive-definite matrix, or a stack of them (shape (..., n, n));
    return it symmetrized."""
    A = np.asarray(value, dtype=np.float64)
    if A.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} contains NaN or inf")
    At = np.swapaxes(A, -1, -2)
    scale = np.max(np.abs(A), axis=(-2, -1), initial=0.0)
    bad = np.max(np.abs(A - At), axis=(-2, -1), initial=0.0) > SYMMETRY_RTOL * scale
    if np.any(bad):
        which = f" (model {int(np.argmax(bad))})" if A.ndim > 2 else ""
        raise ValueError(f"{name} is not symmetric{which}")
    A = 0.5 * (A + At)  # a no-op, bit for bit, on an exactly symmetric matrix
    try:
        np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} is not positive definite") from None
    return A


@dataclass(frozen=True, eq=False)
class MNIWPosterior:
    """The MNIW posterior over (Theta, Sigma); every method returns a new object.

    Attributes
    ----------
    M : array (D, F)
        Posterior mean of Theta.
    V : array (F, F)
        Column covariance of Theta (the inverse of the accumulated feature precision).
    Psi : array (D, D)
        Inverse-Wishart scale of Sigma.
    nu : float
        Inverse-Wishart degrees of freedom, > D - 1.
    n : int
        Number of accepted observations since the prior.
    trace_V_max : float
        Windup guard bound: forgetting is skipped for a step whose V would have a larger
        trace (Eq. windup). ``prior`` sets it to trace(V0); ``inf`` disables the guard.
    """

    M: FloatArray
    V: FloatArray
    Psi: FloatArray
    nu: float
    n: int = 0
    trace_V_max: float = math.inf

    def __post_init__(self) -> None:
        M = np.asarray(self.M, dtype=np.float64)
        if M.ndim != 2 or M.shape[0] < 1 or M.shape[1] < 1:
            raise ValueError(f"M must have shape (D, F), got {M.shape}")
        if not np.all(np.isfinite(M)):
            raise ValueError("M contains NaN or inf")
        D, F = M.shape
        V = _spd("V", self.V, (F, F))
        Psi = _spd("Psi", self.Psi, (D, D))
        nu = float(self.nu)
        if not (math.isfinite(nu) and nu > D - 1):
            raise ValueError(f"nu must be finite and > D - 1 = {D - 1}, got {self.nu!r}")
        if int(self.n) != self.n or self.n < 0:
            raise ValueError(f"n must be a non-negative integer, got {self.n!r}")
        if not float(self.trace_V_max) > 0:
            raise ValueError(f"trace_V_max must be > 0 (inf disables), got {self.trace_V_max}")
        for name, value in (("M", M), ("V", V), ("Psi", Psi)):
            object.__setattr__(self, name, _frozen(value))
        object.__setattr__(self, "nu", nu)
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "trace_V_max", float(self.trace_V_max))

    @classmethod
    def prior(
        cls, M0: ArrayLike, V0: ArrayLike, Psi0: ArrayLike, nu0: float
    ) -> MNIWPosterior:
        """The prior MN(M0, Sigma, V0) x IW(Psi0, nu0), with the windup bound trace(V0)."""
        V0 = np.asarray(V0, dtype=np.float64)
        return cls(M=np.asarray(M0), V=V0, Psi=np.asarray(Psi0), nu=nu0, n=0,
                   trace_V_max=float(np.trace(V0)) if V0.ndim == 2 else math.inf)

    @property
    def D(self) -> int:
        """Dimension of the target y."""
        return int(self.M.shape[0])

    @property
    def F(self) -> int:
        """Number of features."""
        return int(self.M.shape[1])

    def _vector(self, a: ArrayLike, size: int, name: str) -> FloatArray:
        arr = np.asarray(a, dtype=np.float64)
        if arr.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise RejectedUpdate(f"non-finite {name}: {arr.tolist()}")
        return arr

    def update(self, phi: ArrayLike, y: ArrayLike, forget: float = 1.0) -> MNIWPosterior:
        """One observation (phi, y), after discounting the statistics by ``forget``.

        O(F^2) arithmetic (Sherman-Morrison, no F x F inverse); the new object is validated
        (finite, V and Psi positive definite by Cholesky).

        Parameters
        ----------
        phi : array (F,)
            Features.
        y : array (D,)
            Target.
        forget : float
            Exponential forgetting factor lambda in (0, 1]; 1 is exact Bayes (Eq. forget).
            Skipped (treated as 1) when the step's trace(V) would exceed ``trace_V_max``.

        Raises
        ------
        RejectedUpdate
            For non-finite phi or y, a non-finite or non-positive 1 + phi^T V phi, or an
            updated V or Psi that is not finite and positive definite.
        """
        if not 0.0 < forget <= 1.0:
            raise ValueError(f"forget must be in (0, 1], got {forget}")
        phi = self._vector(phi, self.F, "phi")
        y = self._vector(y, self.D, "y")
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is detected below
            Vphi = self.V @ phi  # (F,)
            quad = float(phi @ Vphi)  # phi^T V phi
            lam = float(forget)
            if lam < 1.0:
                # trace of the discounted-and-updated V (Eq. windup), O(F)
                trace_new = np.trace(self.V) / lam - (Vphi @ Vphi) / (lam * (lam + quad))
                if not trace_new <= self.trace_V_max:
                    lam = 1.0
            c = 1.0 + quad / lam  # 1 + phi^T (V / lambda) phi (Eq. recursive)
            if not (math.isfinite(c) and c > 0.0):
                raise RejectedUpdate(f"1 + phi^T V phi = {c} is not finite and positive")
            k = Vphi / (lam * c)  # gain: V_new phi (Eq. recursive)
            e = y - self.M @ phi  # innovation
            V_new = self.V / lam - np.outer(k, Vphi / lam)  # Sherman-Morrison (Eq. recursive)
            M_new = self.M + np.outer(e, k)  # M + e k^T (Eq. recursive)
            Psi_new = lam * self.Psi + np.outer(e, e) / c  # (Eq. recursive)
            V_new, Psi_new = 0.5 * (V_new + V_new.T), 0.5 * (Psi_new + Psi_new.T)
        try:
            return MNIWPosterior(
                M=M_new, V=V_new, Psi=Psi_new, nu=lam * self.nu + 1.0, n=self.n + 1,
                trace_V_max=self.trace_V_max,
            )
        except ValueError as exc:
            raise RejectedUpdate(f"update rejected: posterior {exc}") from exc

    def update_batch(self, Phi: ArrayLike, Y: ArrayLike) -> MNIWPosterior:
        """All T observations at once, in closed form (Eq. batch); exact Bayes, no forgetting.

        Parameters
        ----------
        Phi : array (T, F)
        Y : array (T, D)
        """
        X: FloatArray = np.asarray(Phi, dtype=np.float64)
        T: FloatArray = np.asarray(Y, dtype=np.float64)
        if X.ndim != 2 or T.ndim != 2 or X.shape[1] != self.F or T.shape != (
            X.shape[0], self.D
        ):
            raise ValueError(
                f"Phi must be (T, {self.F}) and Y (T, {self.D}), got {X.shape} and {T.shape}"
            )
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(T))):
            raise RejectedUpdate("non-finite entries in Phi or Y")
        Lam0 = np.linalg.inv(self.V)  # V0^-1
        Lam = Lam0 + X.T @ X  # V_n^-1 = V0^-1 + Phi^T Phi (Eq. batch)
        V_n = np.linalg.inv(Lam)
        M_n = np.linalg.solve(Lam, (self.M @ Lam0 + T.T @ X).T).T  # (M0 V0^-1 + Y^T Phi) V_n
        R = T - X @ M_n.T  # residuals (T, D)
        dM = M_n - self.M
        Psi_n = self.Psi + R.T @ R + dM @ Lam0 @ dM.T  # the PSD form of Eq. batch's Psi_n
        try:
            return MNIWPosterior(
                M=M_n, V=0.5 * (V_n + V_n.T), Psi=0.5 * (Psi_n + Psi_n.T),
                nu=self.nu + X.shape[0], n=self.n + X.shape[0], trace_V_max=self.trace_V_max,
            )
        except ValueError as exc:
            raise RejectedUpdate(f"batch update rejected: posterior {exc}") from exc

    def _dof_check(self) -> float:
        dof = self.nu - self.D - 1.0
        if not dof > 0:
            raise ValueError(
                f"nu = {self.nu} must exceed D + 1 = {self.D + 1} for E[Sigma] and the "
                "predictive covariance to exist"
            )
        return dof

    def predictive(self, phi: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean and covariance of the posterior predictive of y at phi (Eq. predictive).

        Parameters
        ----------
        phi : array (..., F)

        Returns
        -------
        mean : array (..., D)
            M phi.
        cov : array (..., D, D)
            Psi (1 + phi^T V phi) / (nu - D - 1), the covariance of the matrix Student-t.
        """
        dof = self._dof_check()
        phi = np.asarray(phi, dtype=np.float64)
        mean = np.einsum("df,...f->...d", self.M, phi)  # M phi
        c = 1.0 + np.einsum("...f,...f->...", phi @ self.V, phi)  # 1 + phi^T V phi
        cov = c[..., None, None] * (self.Psi / dof)
        return np.asarray(mean, dtype=np.float64), np.asarray(cov, dtype=np.float64)

    def information_gain(self, phi: ArrayLike) -> FloatArray:
        """Mutual information I(y; Theta | Sigma) of observing y at phi, nats (Eq. info_gain).

        Parameters
        ----------
        phi : array (..., F)

        Returns
        -------
        array (...)
            (D / 2) log(1 + phi^T V phi).
        """
        phi = np.asarray(phi, dtype=np.float64)
        quad = np.einsum("...f,...f->...", phi @ self.V, phi)
        return np.asarray(0.5 * self.D * np.log1p(quad), dtype=np.float64)

    def expected_sigma(self) -> FloatArray:
        """E[Sigma] = Psi / (nu - D - 1), (D, D)."""
        return np.asarray(self.Psi / self._dof_check(), dtype=np.float64)

    def theta_std(self) -> FloatArray:
        """Marginal posterior std of each Theta_ij, sqrt(Psi_ii V_jj / (nu - D - 1)), (D, F)."""
        dof = self._dof_check()
        return np.asarray(
            np.sqrt(np.outer(np.diag(self.Psi), np.diag(self.V)) / dof), dtype=np.float64
        )

    def mahalanobis2(self, phi: ArrayLike, y: ArrayLike) -> float:
        """Squared Mahalanobis distance of y from the predictive at phi (the outlier gate).

        Parameters
        ----------
        phi : array (F,)
        y : array (D,)
        """
        mean, cov = self.predictive(phi)
        r = np.asarray(y, dtype=np.float64) - mean
        return float(r @ np.linalg.solve(cov, r))


@dataclass(frozen=True, eq=False)
class MNIWBank:
    """B MNIW posteriors with the same (D, F), stacked; the methods are batched over B.

    Each model b sees the same targets y but its own features phi_b (B, F). Every method is
    the batched form of the :class:`MNIWPosterior` method of the same name (equal to B calls
    of it, to rounding), and returns a new object.

    Attributes
    ----------
    M : array (B, D, F)
    V : array (B, F, F)
    Psi : array (B, D, D)
    nu : array (B,)
        Each > D - 1.
    n : int
        Accepted observations since the prior (the same for every model).
    trace_V_max : array (B,)
        Windup guard bounds (Eq. windup); inf disables.
    """

    M: FloatArray
    V: FloatArray
    Psi: FloatArray
    nu: FloatArray
    n: int = 0
    trace_V_max: FloatArray | float = math.inf

    def __post_init__(self) -> None:
        M = np.asarray(self.M, dtype=np.float64)
        if M.ndim != 3 or min(M.shape) < 1:
            raise ValueError(f"M must have shape (B, D, F), got {M.shape}")
        if not np.all(np.isfinite(M)):
            raise ValueError("M contains NaN or inf")
        B, D, F = M.shape
        V = _spd("V", self.V, (B, F, F))
        Psi = _spd("Psi", self.Psi, (B, D, D))
        nu = np.broadcast_to(np.asarray(self.nu, dtype=np.float64), (B,))
        if not np.all(np.isfinite(nu) & (nu > D - 1)):
            raise ValueError(f"nu must be finite and > D - 1 = {D - 1}, got {nu.tolist()}")
        if int(self.n) != self.n or self.n < 0:
            raise ValueError(f"n must be a non-negative integer, got {self.n!r}")
        tv = np.broadcast_to(np.asarray(self.trace_V_max, dtype=np.float64), (B,))
        if not np.all(tv > 0):
            raise ValueError("trace_V_max must be > 0 (inf disables)")
        for name, value in (("M", M), ("V", V), ("Psi", Psi), ("nu", nu), ("trace_V_max", tv)):
            object.__setattr__(self, name, _frozen(value))
        object.__setattr__(self, "n", int(self.n))

    @classmethod
    def stack(cls, posteriors: Sequence[MNIWPosterior]) -> MNIWBank:
        """The bank of the given posteriors (same D, F; n is taken from the first)."""
        if not posteriors:
            raise ValueError("a bank needs at least one posterior")
        return cls(
            M=np.stack([p.M for p in posteriors]), V=np.stack([p.V for p in posteriors]),
            Psi=np.stack([p.Psi for p in posteriors]),
            nu=np.array([p.nu for p in posteriors]), n=posteriors[0].n,
            trace_V_max=np.array([p.trace_V_max for p in posteriors]),
        )

    @classmethod
    def repeat(cls, posterior: MNIWPosterior, B: int) -> MNIWBank:
        """B copies of one posterior (a bank whose models share a prior)."""
        return cls.stack([posterior] * int(B))

    def __len__(self) -> int:
        return int(self.M.shape[0])

    def __getitem__(self, b: int) -> MNIWPosterior:
        """Model b as an :class:`MNIWPosterior`."""
        return MNIWPosterior(M=self.M[b], V=self.V[b], Psi=self.Psi[b], nu=float(self.nu[b]),
                             n=self.n, trace_V_max=float(np.asarray(self.trace_V_max)[b]))

    @property
    def D(self) -> int:
        """Dimension of the target y."""
        return int(self.M.shape[1])

    @property
    def F(self) -> int:
        """Number of features."""
        return int(self.M.shape[2])

    def _check(self, phi: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        phi_a = np.asarray(phi, dtype=np.float64)
        y_a = np.asarray(y, dtype=np.float64)
        if phi_a.shape != (len(self), self.F) or y_a.shape != (self.D,):
            raise ValueError(f"phi must be ({len(self)}, {self.F}) and y ({self.D},), got "
                             f"{phi_a.shape} and {y_a.shape}")
        if not np.all(np.isfinite(phi_a)):
            raise RejectedUpdate("non-finite phi")
        if not np.all(np.isfinite(y_a)):
            raise RejectedUpdate(f"non-finite y: {y_a.tolist()}")
        return phi_a, y_a

    def update(self, phi: ArrayLike, y: ArrayLike, forget: float = 1.0) -> MNIWBank:
        """One observation y (D,) with features phi (B, F) for every model (Eq. recursive).

        The windup guard decides per model. Raises :class:`RejectedUpdate` (and changes no
        model) if any model's update is invalid, as :meth:`MNIWPosterior.update` would.
        """
        if not 0.0 < forget <= 1.0:
            raise ValueError(f"forget must be in (0, 1], got {forget}")
        phi, y = self._check(phi, y)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            Vphi = np.einsum("bfg,bg->bf", self.V, phi)  # (B, F)
            quad = np.einsum("bf,bf->b", phi, Vphi)  # phi^T V phi
            lam = np.full(len(self), float(forget))
            if forget < 1.0:  # trace of the discounted-and-updated V (Eq. windup)
                trace_new = (np.einsum("bff->b", self.V) / lam
                             - np.einsum("bf,bf->b", Vphi, Vphi) / (lam * (lam + quad)))
                lam = np.where(trace_new <= self.trace_V_max, lam, 1.0)
            c = 1.0 + quad / lam  # (Eq. recursive)
            if not np.all(np.isfinite(c) & (c > 0.0)):
                raise RejectedUpdate("1 + phi^T V phi is not finite and positive")
            k = Vphi / (lam * c)[:, None]  # gain (B, F)
            e = y - np.einsum("bdf,bf->bd", self.M, phi)  # innovations (B, D)
            V_new = self.V / lam[:, None, None] - k[:, :, None] * (Vphi / lam[:, None])[:, None, :]
            M_new = self.M + e[:, :, None] * k[:, None, :]  # M + e k^T
            Psi_new = (lam[:, None, None] * self.Psi
                       + e[:, :, None] * e[:, None, :] / c[:, None, None])  # + e e^T / c
            V_new = 0.5 * (V_new + np.swapaxes(V_new, 1, 2))
            Psi_new = 0.5 * (Psi_new + np.swapaxes(Psi_new, 1, 2))
        try:
            return MNIWBank(M=M_new, V=V_new, Psi=Psi_new, nu=lam * self.nu + 1.0, n=self.n + 1,
                            trace_V_max=self.trace_V_max)
        except ValueError as exc:
            raise RejectedUpdate(f"update rejected: posterior {exc}") from exc

    def _dof(self) -> FloatArray:
        dof = self.nu - self.D - 1.0
        if not np.all(dof > 0):
            raise ValueError(f"nu = {self.nu.tolist()} must exceed D + 1 = {self.D + 1} for "
                             "E[Sigma] and the predictive covariance to exist")
        return dof

    def predictive(self, phi: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mean (B, ..., D) and covariance (B, ..., D, D) of each model's predictive at phi.

        Parameters
        ----------
        phi : array (B, ..., F)
        """
        dof = self._dof()
        phi = np.asarray(phi, dtype=np.float64)
        flat = self._flat(phi)  # (B, K, F)
        mean = np.matmul(flat, np.swapaxes(self.M, 1, 2)).reshape((*phi.shape[:-1], self.D))
        c = 1.0 + np.sum(np.matmul(flat, self.V) * flat, axis=-1)  # 1 + phi^T V_b phi, (B, K)
        S = self.Psi / dof[:, None, None]  # E[Sigma_b]
        cov = (c[:, :, None, None] * S[:, None]).reshape((*phi.shape[:-1], self.D, self.D))
        return np.asarray(mean, dtype=np.float64), np.asarray(cov, dtype=np.float64)

    def _flat(self, phi: FloatArray) -> FloatArray:
        if phi.ndim < 2 or phi.shape[0] != len(self) or phi.shape[-1] != self.F:
            raise ValueError(f"phi must be ({len(self)}, ..., {self.F}), got {phi.shape}")
        return phi.reshape(len(self), -1, self.F)

    def information_gain(self, phi: ArrayLike) -> FloatArray:
        """I(y; Theta_b | Sigma_b) = (D / 2) log(1 + phi^T V_b phi), nats, (B, ...)."""
        phi = np.asarray(phi, dtype=np.float64)
        flat = self._flat(phi)
        quad = np.sum(np.matmul(flat, self.V) * flat, axis=-1).reshape(phi.shape[:-1])
        return np.asarray(0.5 * self.D * np.log1p(quad), dtype=np.float64)

    def expected_sigma(self) -> FloatArray:
        """E[Sigma_b] = Psi_b / (nu_b - D - 1), (B, D, D)."""
        return np.asarray(self.Psi / self._dof()[:, None, None], dtype=np.float64)

    def theta_var(self) -> FloatArray:
        """Marginal posterior variance of each Theta_b,ij, Psi_ii V_jj / (nu - D - 1), (B, D, F)."""
        diag_psi = np.einsum("bdd->bd", self.Psi) / self._dof()[:, None]
        return np.asarray(diag_psi[:, :, None] * np.einsum("bff->bf", self.V)[:, None, :],
                          dtype=np.float64)

    def predictive_stats(self, phi: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """log p_b(y | phi_b) and the Mahalanobis^2 of y, each (B,) (Eq. evidence).

        The posterior predictive is a multivariate Student-t with k = nu - D + 1 dof,
        location M phi and scale c Psi / k, c = 1 + phi^T V phi, so that

        log p = lgamma((nu + 1)/2) - lgamma(k/2) - (D/2) log(pi c) - (1/2) log det Psi
                - ((nu + 1)/2) log(1 + r^T Psi^-1 r / c),  r = y - M phi;

        the Mahalanobis^2 under the predictive covariance c Psi / (nu - D - 1) is
        (nu - D - 1) r^T Psi^-1 r / c (as :meth:`MNIWPosterior.mahalanobis2`).

        Parameters
        ----------
        phi : array (B, F)
        y : array (D,)

        Raises
        ------
        RejectedUpdate
            For non-finite phi or y.
        """
        phi, y = self._check(phi, y)
        D = self.D
        with np.errstate(over="ignore", invalid="ignore"):
            r = y - np.einsum("bdf,bf->bd", self.M, phi)  # (B, D)
            c = 1.0 + np.einsum("bf,bfg,bg->b", phi, self.V, phi)
            q = np.einsum("bd,bd->b", r, np.linalg.solve(self.Psi, r[:, :, None])[:, :, 0])
            logdet = np.linalg.slogdet(self.Psi)[1]
            nu = self.nu
            log_p = (gammaln(0.5 * (nu + 1.0)) - gammaln(0.5 * (nu - D + 1.0))
                     - 0.5 * D * np.log(np.pi * c) - 0.5 * logdet
                     - 0.5 * (nu + 1.0) * np.log1p(q / c))
            m2 = (nu - D - 1.0) * q / c
        return np.asarray(log_p, dtype=np.float64), np.asarray(m2, dtype=np.float64)
