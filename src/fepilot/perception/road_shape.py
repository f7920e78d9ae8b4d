"""The shape of the road ahead as a hidden state: a discrete HMM over shape hypotheses.

A hypothesis is either a pure piece of curvature ``k`` (the road keeps its shape over the
visible range) or a change point ``(k1 -> k2, lc)``: the piece under the robot (curvature k1)
ends ``lc`` metres ahead and the next one (curvature k2) begins. Change points sit on a grid
``lc = step, 2 step, ..., n step``. Driving ``ds`` metres moves every change point ``ds``
closer (the belief is shifted, with linear interpolation, and blurred by one cell's odometry
noise); a change point that reaches the robot turns its hypothesis into the pure ``k2``. New
change points appear at a rate per metre driven (uniform in lc: they may be noticed late), and
any hypothesis can jump to any other with a small probability (recovery).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class RoadShapes:
    """Belief over shape hypotheses (see the module docstring).

    Parameters
    ----------
    curvatures : array (K,)
        Pure pieces.
    near, far : arrays (T,)
        Curvature before and after each change-point type.
    step : float
        Change-point grid spacing, m.
    n_cells : int
        Change points per type (0: pure pieces only).
    new_rate : float
        Probability per metre driven that a change point appears ahead of a pure piece.
    jump : float
        Probability per step of a jump to a uniformly drawn hypothesis.
    blur : float
        Share of a change point's mass moved to each neighbouring cell per metre driven / step.
    """

    def __init__(self, curvatures: FloatArray, near: FloatArray, far: FloatArray, step: float,
                 n_cells: int, new_rate: float, jump: float, blur: float) -> None:
        self.K, self.T, self.L = len(curvatures), len(near) if n_cells > 0 else 0, n_cells
        self.step = float(step)
        self.new_rate, self.jump, self.blur = float(new_rate), float(jump), float(blur)
        lc = (np.arange(self.L) + 1.0) * self.step
        self.k1 = np.concatenate([curvatures, np.repeat(near[: self.T], self.L)])  # (H,)
        self.k2 = np.concatenate([curvatures, np.repeat(far[: self.T], self.L)])
        self.lc = np.concatenate([np.full(self.K, math.inf), np.tile(lc, self.T)])
        self.H = len(self.k1)
        k_list = [float(k) for k in curvatures]
        # the pure hypothesis a change point type becomes once reached, and the one it leaves
        self._to_pure = np.array([k_list.index(float(k)) for k in far[: self.T]], np.int64)
        self._from_pure = np.array([k_list.index(float(k)) for k in near[: self.T]], np.int64)
        #: per hypothesis, the pure piece it becomes once its change point is reached (a
        #: pure piece: itself)
        self.settled = np.concatenate([np.arange(self.K, dtype=np.int64),
                                       np.repeat(self._to_pure, self.L)])
        # per change-point type: share of its near piece's new change points (1 / (types
        # leaving that piece x cells)); per pure piece: whether any type leaves it
        n_from = np.bincount(self._from_pure, minlength=self.K)
        self._new_share = 1.0 / (n_from[self._from_pure] * max(self.L, 1))
        self._has_types = n_from > 0
        self.reset()

    def reset(self) -> None:
        """Uniform over the pure pieces, no change point known."""
        self.prob = np.zeros(self.H)
        self.prob[: self.K] = 1.0 / self.K

    def concentrate(self, h: int) -> None:
        """Make hypothesis ``h`` almost certain (the others keep the jump floor)."""
        self.prob = np.full(self.H, max(self.jump, 1e-6) / self.H)
        self.prob[h] += 1.0
        self.prob /= self.prob.sum()

    def predict(self, ds: float, spread: float = 0.0) -> None:
        """Drive ``ds`` metres along the lane (ds < 0 is treated as 0) and let shapes switch.

        ``spread``: standard deviation of ``ds`` itself, m (an unknown speed); the change
        points are blurred by it on top of the odometry noise.
        """
        ds = max(float(ds), 0.0)
        p = self.prob
        pure = p[: self.K].copy()
        if self.T and ds > 0:
            trans = p[self.K :].reshape(self.T, self.L)
            # every change point moves by the same f = ds / step cells: a split shift
            f = ds / self.step
            i = math.floor(f)
            a = f - i
            padded = np.zeros((self.T, self.L + i + 2))  # column c <-> new cell c - (i + 1)
            padded[:, 1 : self.L + 1] += (1.0 - a) * trans  # to new cell j - i
            padded[:, : self.L] += a * trans  # to new cell j - i - 1
            # cells shifted to index <= -1 (lc <= 0) have reached the robot
            reached = padded[:, : i + 1].sum(axis=1)
            shifted = np.zeros((self.T, self.L))
            tail = padded[:, i + 1 : i + 1 + self.L]
            shifted[:, : tail.shape[1]] = tail
            pure += np.bincount(self._to_pure, reached, minlength=self.K)
            trans = shifted
            # odometry noise of the change point, plus the spread of ds (variance 2 b cells^2)
            b = min(self.blur * ds / self.step + 0.5 * (spread / self.step) ** 2, 0.3)
            if b > 0:
                sm = (1 - 2 * b) * trans
                sm[:, 1:] += b * trans[:, :-1]
                sm[:, :-1] += b * trans[:, 1:]
                sm[:, 0] += b * trans[:, 0]
                sm[:, -1] += b * trans[:, -1]
                trans = sm
            # a change point appears ahead of a pure piece (uniform over the lc grid)
            q = min(self.new_rate * ds, 0.5)
            trans += (q * pure[self._from_pure] * self._new_share)[:, None]
            pure[self._has_types] *= 1 - q
            p = np.concatenate([pure, trans.ravel()])
        p = (1.0 - self.jump) * p + self.jump / self.H
        self.prob = p / p.sum()

    def candidates(self, prune: float, coarse: int) -> IntArray:
        """Hypotheses worth scoring: all pure pieces, every ``coarse``-th change point of the
        types leaving the most probable near piece, and any with prob >= prune * max."""
        keep = self.prob >= prune * self.prob.max()
        keep[: self.K] = True
        if self.T:
            best = self.k1[int(np.argmax(self.prob))]
            types: IntArray = np.flatnonzero(self.k1[self.K :: self.L] == best)
            for t in types:
                start = self.K + int(t) * self.L
                keep[start + coarse - 1 : start + self.L : coarse] = True
        return np.flatnonzero(keep)

    def update(self, idx: IntArray, loglik: FloatArray) -> int:
        """Bayes with the log-likelihoods of the scored hypotheses ``idx``; the others get the
        lowest of them. Returns the most probable scored hypothesis."""
        ll = np.full(self.H, float(loglik.min()))
        ll[idx] = loglik
        p = self.prob * np.exp(ll - ll.max())  # posterior ∝ prior x likelihood
        self.prob = p / p.sum()
        return int(idx[int(np.argmax(self.prob[idx]))])
