"""Trust learned by free energy (the paper's Remark on trust: "higher variances may be
associated to lower trust ... we reserve the problem of learning these parameters"),
model-agnostic.

-log Z(x) = -log sum_u q_theta(u|x) exp(-l~(x, u)) is the free energy of Problem 1 (Lemma 1 iii),
the negative log evidence of the generative model q_theta. Over candidate parameters theta_g
(a grid of a person's preference spreads, say), the accumulated free energy over a sliding
window of the last W steps,

    F_W(theta_g) = sum_{j = k-W+1..k} -log Z_j(theta_g)    (Eq. trust_window),

is kept as a running sum (add the newest step, subtract the one leaving the window: O(G) per
step, no refit of the history), and the trust estimate is its minimizer, type-II maximum
likelihood within the grid's bounds (docs/trust.md).

Pooling weights follow from the same evidence: with a uniform prior over which person's model
explains the agent's data, Bayes' rule gives the posterior probability exp(-F_i) / sum_j
exp(-F_j); :func:`evidence_weights` compares the people on the evidence they have in common
(their mean free energy per step times the fewest steps any of them has) and mixes with the
uniform floor ``w_min`` (Eq. trust_weights).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.policy import logsumexp

__all__ = ["WindowedFreeEnergy", "evidence_weights", "free_energies"]

FloatArray = NDArray[np.float64]


def free_energies(log_q: ArrayLike, loss: ArrayLike) -> FloatArray:
    """-log Z for each candidate generative model: (G, M) log q_g(u|x), (M,) l~(x, u) -> (G,)
    (Lemma 1 iii)."""
    lq = np.asarray(log_q, dtype=np.float64)
    return np.asarray(-logsumexp(lq - np.asarray(loss, dtype=np.float64)), dtype=np.float64)


class WindowedFreeEnergy:
    """The free energy of G candidates accumulated over the last ``window`` steps, for one
    person or, with ``slots``, for S people at once (each with their own window).

    Parameters
    ----------
    n_candidates : int
        G.
    window : int
        W, steps in the sliding window.
    slots : int, optional
        S: keep S independent windows, updated together by :meth:`add` with ``rows``; arrays
        then carry a leading axis (S, ...).
    """

    def __init__(self, n_candidates: int, window: int, slots: int | None = None) -> None:
        if n_candidates < 1 or window < 1 or (slots is not None and slots < 1):
            raise ValueError(f"n_candidates, window and slots must be >= 1, got {n_candidates}, "
                             f"{window}, {slots}")
        S = 1 if slots is None else int(slots)
        self.batched = slots is not None
        self._ring = np.zeros((S, window, n_candidates))
        self._total = np.zeros((S, n_candidates))
        self._next = np.zeros(S, dtype=np.intp)
        self._count = np.zeros(S, dtype=np.intp)

    def add(self, free_energy: ArrayLike, rows: ArrayLike | None = None) -> None:
        """Add one step's -log Z, (G,), or (k, G) for the distinct slots ``rows`` (k,); the
        oldest step leaves a full window (Eq. trust_window).

        A step with a non-finite value for any candidate is refused (ValueError), every window
        unchanged.
        """
        G = self._total.shape[1]
        f = np.asarray(free_energy, dtype=np.float64)
        idx = np.zeros(1, dtype=np.intp) if rows is None else np.asarray(rows, dtype=np.intp)
        f = f.reshape(1, -1) if rows is None and f.ndim == 1 else f
        if (f.shape != (idx.shape[0], G) or not np.all(np.isfinite(f))
                or np.unique(idx).shape[0] != idx.shape[0]):
            raise ValueError(f"free energy must be finite values of shape ({idx.shape[0]}, {G}) "
                             "for distinct rows")
        W = self._ring.shape[1]
        nxt = self._next[idx]
        self._total[idx] += f - self._ring[idx, nxt]  # the slot holds the step leaving the window
        self._ring[idx, nxt] = f
        self._next[idx] = (nxt + 1) % W
        self._count[idx] = np.minimum(self._count[idx] + 1, W)
        lap = idx[self._next[idx] == 0]  # once per lap of a ring: no drift of the running sum
        self._total[lap] = self._ring[lap].sum(axis=1)

    def reset(self, rows: ArrayLike) -> None:
        """Empty the windows of the slots ``rows`` (a person replaced by another)."""
        idx = np.asarray(rows, dtype=np.intp)
        self._ring[idx] = 0.0
        self._total[idx] = 0.0
        self._next[idx] = 0
        self._count[idx] = 0

    @property
    def total(self) -> FloatArray:
        """F_W of every candidate, (G,) or (S, G)."""
        return self._total.copy() if self.batched else self._total[0].copy()

    @property
    def count(self) -> Any:
        """Steps in the window: an int, or (S,) ints."""
        return self._count.copy() if self.batched else int(self._count[0])

    def best(self) -> Any:
        """Index of the candidate with the least accumulated free energy: an int, or (S,)."""
        b = np.argmin(self._total, axis=-1)
        return b if self.batched else int(b[0])


def evidence_weights(mean_free_energy: ArrayLike, steps: int, w_min: float = 0.0) -> FloatArray:
    """Pooling weights from each person's evidence (Eq. trust_weights):

        w_i = w_min + (1 - K w_min) exp(-n Fbar_i) / sum_j exp(-n Fbar_j),

    the posterior probability of person i's model after n steps with a uniform prior, floored.

    Parameters
    ----------
    mean_free_energy : array (K,)
        Fbar_i, each person's accumulated free energy per step in their window.
    steps : int
        n, the number of steps of evidence compared (>= 1): the fewest any person has.
    w_min : float
        The floor of every weight, 0 <= w_min <= 1 / K.

    Returns
    -------
    array (K,), summing to one, each in [w_min, 1 - (K - 1) w_min].
    """
    f = np.asarray(mean_free_energy, dtype=np.float64)
    K = f.shape[0] if f.ndim == 1 else 0
    if K < 1 or not np.all(np.isfinite(f)):
        raise ValueError(f"mean_free_energy must be K >= 1 finite values, got {f}")
    if steps < 1 or not (0.0 <= w_min <= 1.0 / K):
        raise ValueError(f"steps must be >= 1 and 0 <= w_min <= 1/K = {1.0 / K}, got "
                         f"{steps}, {w_min}")
    a = -float(steps) * f
    post = np.exp(a - logsumexp(a))  # exp(-n Fbar_i) / sum_j exp(-n Fbar_j)
    return np.asarray(w_min + (1.0 - K * w_min) * post, dtype=np.float64)
