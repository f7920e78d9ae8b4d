"""The preference model q(u|x): a Gaussian around u_ref truncated to the action grid.

q(u|x) ∝ exp(-0.5 ((v - v_ref)^2 / sigma_v^2 + (omega - omega_ref)^2 / sigma_omega^2)),
normalized over the feasible grid (Sec. "Control Pipeline"). Without a preference (``None``)
q(u|x) is uniform: the policy is then the agent's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TruncatedGaussianPreference:
    """q(u|x) = N(u_ref, diag(sigma_v, sigma_omega)^2) truncated to the action set.

    Attributes
    ----------
    sigma_v : float
        Std on v, m/s.
    sigma_omega : float
        Std on omega, rad/s.
    """

    sigma_v: float
    sigma_omega: float

    def log_q_u(self, u: FloatArray, u_ref: FloatArray | None) -> FloatArray:
        """log q(u|x) over the actions, normalized over them.

        Parameters
        ----------
        u : array (M, 2)
            The action set.
        u_ref : array (2,) or (N, 2), or None
            Desired input(s); ``None`` gives the uniform prior -log M.

        Returns
        -------
        array (M,) or (N, M)
        """
        M = u.shape[0]
        if u_ref is None:
            return np.full(M, -np.log(M))
        u_ref = np.asarray(u_ref, dtype=np.float64)
        scale = np.array([self.sigma_v, self.sigma_omega])
        z = (u - u_ref[..., None, :]) / scale  # (..., M, 2)
        logits = -0.5 * np.sum(z**2, axis=-1)  # Gaussian kernel around u_ref
        return np.asarray(logits - logsumexp(logits, axis=-1, keepdims=True), dtype=np.float64)


def log_q_candidates(u: FloatArray, u_ref: FloatArray | None, sigmas: FloatArray) -> FloatArray:
    """log q(u|x) of G candidate spreads at once (the trust grid, docs/trust.md).

    Parameters
    ----------
    u : array (M, 2)
        The action set.
    u_ref : array (2,) or None
        The desired input; ``None`` gives the uniform prior for every candidate.
    sigmas : array (G, 2)
        Candidate (sigma_v, sigma_omega).

    Returns
    -------
    array (G, M), each row normalized over the actions.
    """
    G, M = sigmas.shape[0], u.shape[0]
    if u_ref is None:
        return np.full((G, M), -np.log(M))
    z = (u[None, :, :] - np.asarray(u_ref, dtype=np.float64)) / sigmas[:, None, :]  # (G, M, 2)
    logits = -0.5 * np.sum(z**2, axis=-1)
    return np.asarray(logits - logsumexp(logits, axis=-1, keepdims=True), dtype=np.float64)
