"""The free-energy integrated policy (Lemma 1, Problem 1, Eq. optimal_integrated_policy).

Everything is computed in log space over the last axis, the M actions of a discrete action
set; leading axes batch over states, so arrays are (N, M) or simply (M,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class IntegratedPolicy:
    """pi*(u|x) over a discrete action set, with its normalizer.

    Attributes
    ----------
    log_probs : array (..., M)
        log pi*(u|x).
    log_Z : array (...)
        log Z, Z = sum_u q(u|x) exp(-l~(x, u)) = E_q[exp(-l~)].
    """

    log_probs: FloatArray
    log_Z: FloatArray

    @property
    def probs(self) -> FloatArray:
        """pi*(u|x), shape (..., M); sums to one over the last axis."""
        return np.asarray(np.exp(self.log_probs), dtype=np.float64)

    @property
    def Z(self) -> FloatArray:
        """The normalizer Z (may underflow to 0 for huge losses; ``log_Z`` never does)."""
        return np.asarray(np.exp(self.log_Z), dtype=np.float64)

    @property
    def free_energy(self) -> FloatArray:
        """The optimal value of Problem 1, -log Z (Lemma 1 iii)."""
        return np.asarray(-self.log_Z, dtype=np.float64)


def logsumexp(a: FloatArray) -> FloatArray:
    """log sum exp over the last axis, shifted by the maximum (no overflow, no underflow)."""
    m = np.max(a, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore"):  # all -inf rows give NaN here and are rejected later
        e = np.exp(a - m)
    return np.asarray(np.log(np.sum(e, axis=-1)) + m[..., 0], dtype=np.float64)


def integrated_policy(log_q_u: ArrayLike, loss: ArrayLike) -> IntegratedPolicy:
    """pi*(u|x) = q(u|x) exp(-l~(x, u)) / Z (Eq. optimal_integrated_policy), in log space.

    Parameters
    ----------
    log_q_u : array (..., M)
        log q(u|x), the preference-encoding prior over actions. It need not be normalized: Z
        is then relative to the given measure. ``-inf`` marks an excluded action.
    loss : array (..., M)
        The combined loss l~(x, u) (Eq. twisted_cost); finite.

    Returns
    -------
    IntegratedPolicy
        log pi* and log Z, with no underflow (log-sum-exp) and no fallback to the prior.
    """
    log_q_u = np.asarray(log_q_u, dtype=np.float64)
    loss = np.asarray(loss, dtype=np.float64)
    if not np.all(np.isfinite(loss)):
        raise ValueError("loss contains NaN or inf")
    if np.any(np.isnan(log_q_u) | np.isposinf(log_q_u)):
        raise ValueError("log_q_u contains NaN or +inf")
    logits = log_q_u - loss  # log q(u|x) - l~(x, u)
    log_Z = logsumexp(logits)  # log Z, Z = E_q[exp(-l~)]
    if not np.all(np.isfinite(log_Z)):
        raise ValueError("q(u|x) puts no mass on any action (all log_q_u are -inf)")
    return IntegratedPolicy(log_probs=logits - log_Z[..., None], log_Z=log_Z)


def free_energy(log_pi: ArrayLike, log_q_u: ArrayLike, loss: ArrayLike) -> FloatArray:
    """F = KL(pi || q) + E_pi[l~] (Eq. reformulated_cost) of any policy pi over M actions.

    Parameters
    ----------
    log_pi, log_q_u, loss : array (..., M)
        log pi(u|x) (``-inf`` allowed where pi is 0), log q(u|x), l~(x, u).

    Returns
    -------
    array (...)
        The free energy; by Lemma 1 it is minimal, and equal to -log Z, at pi = pi*.
    """
    log_pi = np.asarray(log_pi, dtype=np.float64)
    log_q_u = np.asarray(log_q_u, dtype=np.float64)
    loss = np.asarray(loss, dtype=np.float64)
    pi = np.exp(log_pi)
    safe = pi > 0
    terms = np.where(safe, pi * (np.where(safe, log_pi, 0.0) - log_q_u + loss), 0.0)
    return np.asarray(np.sum(terms, axis=-1), dtype=np.float64)
