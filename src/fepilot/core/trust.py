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
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.policy import logsumexp

__all__ = ["WindowedFreeEnergy", "free_energies"]

FloatArray = NDArray[np.float64]


def free_energies(log_q: ArrayLike, loss: ArrayLike) -> FloatArray:
    """-log Z for each candidate generative model: (G, M) log q_g(u|x), (M,) l~(x, u) -> (G,)
    (Lemma 1 iii)."""
    lq = np.asarray(log_q, dtype=np.float64)
    return np.asarray(-logsumexp(lq - np.asarray(loss, dtype=np.float64)), dtype=np.float64)


class WindowedFreeEnergy:
    """The free energy of G candidates accumulated over the last ``window`` steps.

    Parameters
    ----------
    n_candidates : int
        G.
    window : int
        W, steps in the sliding window.
    """

    def __init__(self, n_candidates: int, window: int) -> None:
        if n_candidates < 1 or window < 1:
            raise ValueError(f"n_candidates and window must be >= 1, got {n_candidates}, "
                             f"{window}")
        self._ring = np.zeros((window, n_candidates))
        self._total = np.zeros(n_candidates)
        self._next = 0
        self.count = 0  # steps in the window

    def add(self, free_energy: ArrayLike) -> None:
        """Add one step's -log Z (G,); the oldest step leaves a full window (Eq. trust_window).

        A step with a non-finite value for any candidate is refused (ValueError), the window
        unchanged.
        """
        f = np.asarray(free_energy, dtype=np.float64)
        if f.shape != self._total.shape or not np.all(np.isfinite(f)):
            raise ValueError(f"free energy must be {self._total.shape[0]} finite values")
        W = self._ring.shape[0]
        self._total += f - self._ring[self._next]  # the slot holds the step leaving the window
        self._ring[self._next] = f
        self._next = (self._next + 1) % W
        self.count = min(self.count + 1, W)
        if self._next == 0:  # once per lap of the ring: no drift of the running sum
            self._total = self._ring.sum(axis=0)

    @property
    def total(self) -> FloatArray:
        """F_W of every candidate, (G,)."""
        return self._total.copy()

    def best(self) -> int:
        """Index of the candidate with the least accumulated free energy."""
        return int(np.argmin(self._total))
