"""Pooling several people's preference models q_i(u|x) into one generative model (Fig. 2's
caption: "the generative model can combine multiple pdfs/pmfs"), model-agnostic.

- geometric pooling, log q = sum_i w_i log q_i - log Z_w: the minimizer over q of
  sum_i w_i KL(q || q_i) (Eq. pool_geometric);
- arithmetic pooling, q = sum_i w_i q_i: the minimizer of sum_i w_i KL(q_i || q), multimodal
  when people disagree (Eq. pool_arithmetic).

Weights are normalized to sum to one; derivations in docs/pooling.md.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.policy import logsumexp

__all__ = ["POOLINGS", "pool", "pool_arithmetic", "pool_geometric"]

FloatArray = NDArray[np.float64]
POOLINGS: tuple[str, ...] = ("geometric", "arithmetic")


def _weights(w: ArrayLike, K: int) -> FloatArray:
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (K,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError(f"weights must be {K} finite numbers >= 0 with a positive sum, got {w}")
    return np.asarray(w / w.sum(), dtype=np.float64)


def pool_geometric(log_q: ArrayLike, w: ArrayLike) -> FloatArray:
    """log q(u) = sum_i w_i log q_i(u) - log Z_w (Eq. pool_geometric).

    Parameters
    ----------
    log_q : array (K, ..., M)
        The K people's normalized log q_i(u|x) over M actions.
    w : array (K,)
        Pooling weights (normalized here).

    Returns
    -------
    array (..., M), normalized over the last axis. An action any person with w_i > 0 excludes
    (log q_i = -inf) stays excluded.
    """
    lq = np.asarray(log_q, dtype=np.float64)
    wn = _weights(w, lq.shape[0]).reshape((-1,) + (1,) * (lq.ndim - 1))
    with np.errstate(invalid="ignore"):
        s = np.where(wn > 0, wn * lq, 0.0).sum(axis=0)  # 0 * (-inf) counts as 0
    return np.asarray(s - logsumexp(s)[..., None], dtype=np.float64)


def pool_arithmetic(log_q: ArrayLike, w: ArrayLike) -> FloatArray:
    """log q(u) = log sum_i w_i q_i(u) (Eq. pool_arithmetic), computed in log space."""
    lq = np.asarray(log_q, dtype=np.float64)
    wn = _weights(w, lq.shape[0]).reshape((-1,) + (1,) * (lq.ndim - 1))
    with np.errstate(divide="ignore"):
        terms = np.log(wn) + lq  # (K, ..., M)
    top = np.max(terms, axis=0)
    safe = np.where(np.isfinite(top), top, 0.0)
    return np.asarray(safe + np.log(np.sum(np.exp(terms - safe), axis=0)), dtype=np.float64)


def pool(log_q: ArrayLike, w: ArrayLike, pooling: str = "geometric") -> FloatArray:
    """Geometric or arithmetic pooling, by name."""
    if pooling == "geometric":
        return pool_geometric(log_q, w)
    if pooling == "arithmetic":
        return pool_arithmetic(log_q, w)
    raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
