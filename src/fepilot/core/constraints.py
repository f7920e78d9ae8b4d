"""Hard constraints on the action set (the paper's Remark on connections: "constraints can be
added to the optimal control problem"), model-agnostic.

A discrete-time control barrier function (CBF) h keeps the safe set {h >= 0} forward
invariant when every step satisfies h(x') >= (1 - alpha) h(x), alpha in (0, 1]
(docs/safety.md, Eq. cbf). Under the environment model the next state is random; the
constraint is evaluated on the predicted mean, or as a chance constraint
P(h(X') >= (1 - alpha) h(x)) >= 1 - epsilon. Excluding an action from the problem is setting
log q(u|x) = -inf there: pi* = q exp(-l~) / Z then gives it probability zero, and Lemma 1 holds
on the remaining actions. If no action satisfies the constraint the problem has no feasible
policy; the fallback keeps the action that maximizes a given safety score and flags the step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

__all__ = ["cbf_satisfied", "constrain_log_prior", "gaussian_interval_probability"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def cbf_satisfied(h_next: ArrayLike, h_now: ArrayLike, alpha: float) -> BoolArray:
    """h(x') >= (1 - alpha) h(x) (Eq. cbf), elementwise; ``h_now`` broadcasts over actions.

    Parameters
    ----------
    h_next : array (..., M)
        h at the next state of each action.
    h_now : array (...) or (..., 1)
        h at the current state.
    alpha : float
        In (0, 1]: 1 asks only h(x') >= 0, smaller values slow the approach to the boundary.
    """
    if not (0.0 < alpha <= 1.0):
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    h_next = np.asarray(h_next, dtype=np.float64)
    h_now = np.asarray(h_now, dtype=np.float64)
    if h_now.ndim == h_next.ndim - 1:
        h_now = h_now[..., None]
    return np.asarray(h_next >= (1.0 - alpha) * h_now)


def gaussian_interval_probability(mu: ArrayLike, std: ArrayLike, lo: ArrayLike,
                                  hi: ArrayLike) -> FloatArray:
    """P(lo <= X <= hi) for X ~ N(mu, std^2), elementwise (std > 0; std = 0 is the indicator)."""
    mu, std = np.asarray(mu, dtype=np.float64), np.asarray(std, dtype=np.float64)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = ndtr((hi - mu) / std) - ndtr((lo - mu) / std)  # Phi(b) - Phi(a)
    point = (lo <= mu) & (mu <= hi)
    return np.asarray(np.where(std > 0, p, point.astype(np.float64)), dtype=np.float64)


def constrain_log_prior(log_q_u: ArrayLike, allowed: ArrayLike,
                        score: ArrayLike) -> tuple[FloatArray, BoolArray]:
    """Exclude the disallowed actions from q(u|x); fall back to the safest when none is left.

    Parameters
    ----------
    log_q_u : array (M,) or (N, M)
        log q(u|x) (or any state-independent prior logits), broadcast to ``allowed``.
    allowed : array (N, M) of bool
        Actions that satisfy the constraint, per state.
    score : array (N, M)
        A safety score (larger is safer), used when a state has no allowed action: its
        argmax is then the only action kept.

    Returns
    -------
    log_q : array (N, M)
        log q with -inf at excluded actions.
    fallback : array (N,) of bool
        States for which no action satisfied the constraint (flagged).
    """
    allowed = np.asarray(allowed, dtype=bool)
    score = np.asarray(score, dtype=np.float64)
    log_q = np.array(np.broadcast_to(np.asarray(log_q_u, dtype=np.float64), allowed.shape))
    fallback = ~allowed.any(axis=-1)
    keep = allowed.copy()
    if fallback.any():
        best = np.argmax(np.where(np.isfinite(score), score, -math.inf), axis=-1)
        rows = np.flatnonzero(fallback)
        keep[rows, best[rows]] = True
        # the kept action needs a finite prior mass, whatever q said of it
        stuck = rows[~np.isfinite(log_q[rows, best[rows]])]
        log_q[stuck, best[stuck]] = 0.0
    log_q[~keep] = -math.inf
    return log_q, np.asarray(fallback)
