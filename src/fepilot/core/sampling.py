"""Sampling an action from the integrated policy (Sec. "Sampling").

The paper picks the most probable action; random sampling is the alternative the authors
leave commented out. Both work on (..., M) log-probabilities and return indices (...).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def argmax_index(log_probs: ArrayLike) -> NDArray[np.intp]:
    """Index of the most probable action along the last axis (the paper's choice)."""
    return np.asarray(np.argmax(np.asarray(log_probs), axis=-1), dtype=np.intp)


def sample_index(
    log_probs: ArrayLike, rng: np.random.Generator, size: int | None = None
) -> NDArray[np.intp]:
    """Draw action indices from pi* by inverse-CDF sampling, batched over leading axes.

    Parameters
    ----------
    log_probs : array (..., M)
        Normalized log-probabilities.
    rng : numpy.random.Generator
        The only source of randomness.
    size : int, optional
        Draws per distribution; the result is then (..., size) instead of (...).
    """
    log_probs = np.asarray(log_probs, dtype=np.float64)
    cdf = np.cumsum(np.exp(log_probs), axis=-1)
    n = 1 if size is None else size
    r = rng.random((*log_probs.shape[:-1], n)) * cdf[..., -1:]
    # Vectorized searchsorted over the batch: count CDF entries <= r.
    idx = np.sum(cdf[..., None, :] <= r[..., :, None], axis=-1)
    idx = np.minimum(idx, log_probs.shape[-1] - 1).astype(np.intp)
    return idx[..., 0] if size is None else idx
