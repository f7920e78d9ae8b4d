"""The gap to the robot ahead: its one-step prediction and its cost (docs/fleet.md).

A front range sensor (the Duckiebot's time-of-flight) gives the gap g to the robot ahead
(m, from the front bumper; inf when nothing is in range) and, from successive readings, its rate
g_dot. The robot ahead is modelled as an obstacle moving along the lane at a constant speed
v_a = max(0, v_prev + g_dot), where v_prev is our own speed along the lane in the last period.
After a control period with the command v at heading error phi (Eq. gap_step):

    g' = g + dt (v_a - v cos phi).

The gap's cost, added to l~(x, u) at the predicted mean like the lane's E_p[c(X')] (Eq. gap_cost):

    c_gap(g') = gamma_gap (1 - min(g' / g_safe, 1))^2
              + gamma_gap_barrier ((1 / beta) log(1 + exp(beta (g_min - g') / g_safe)))^2,

a headway term that vanishes beyond the safe gap g_safe and a soft barrier below g_min (the
lane barrier's form). With nothing ahead it is zero: the paper's policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["GapCost", "Obstacle", "predicted_gap"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Obstacle:
    """What the front sensor says about the robot ahead, for N robots at once.

    Attributes
    ----------
    gap : array (N,)
        g, m (inf: nothing ahead within range).
    rate : array (N,)
        g_dot, m/s (0 when unknown).
    v_prev : array (N,)
        Our own speed along the lane over the last period, m/s.
    """

    gap: FloatArray
    rate: FloatArray
    v_prev: FloatArray

    @classmethod
    def of(cls, gap: ArrayLike, rate: ArrayLike = 0.0, v_prev: ArrayLike = 0.0) -> Obstacle:
        """From scalars or arrays (broadcast to a common (N,)); NaN gaps count as nothing
        ahead, NaN rates as 0."""
        g, r, v = np.broadcast_arrays(np.atleast_1d(np.asarray(gap, dtype=np.float64)),
                                      np.atleast_1d(np.asarray(rate, dtype=np.float64)),
                                      np.atleast_1d(np.asarray(v_prev, dtype=np.float64)))
        g = np.where(np.isnan(g), np.inf, g)
        if np.any(g < 0):
            raise ValueError(f"gaps must be >= 0, got {g.tolist()}")
        return cls(g.astype(np.float64), np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0),
                   np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0))


def predicted_gap(obstacle: Obstacle, phi: ArrayLike, v: ArrayLike, dt: float) -> FloatArray:
    """g' = g + dt (v_a - v cos phi) for N robots and M speeds, (N, M) (Eq. gap_step)."""
    o = obstacle
    v_a = np.maximum(0.0, o.v_prev + o.rate)  # the robot ahead, at constant speed
    ph = np.asarray(phi, dtype=np.float64).reshape(-1, 1)
    return np.asarray(o.gap[:, None] + dt * (v_a[:, None] - np.asarray(v)[None, :] * np.cos(ph)),
                      dtype=np.float64)


@dataclass(frozen=True)
class GapCost:
    """c_gap(g') of Eq. gap_cost.

    Attributes
    ----------
    gamma_gap, gamma_gap_barrier : float
        Weights of the headway term and of the barrier.
    g_safe, g_min : float
        The safe gap (m) below which the headway term grows, and the gap (m) the barrier keeps.
    beta : float
        Sharpness of the barrier (the lane barrier's).
    """

    gamma_gap: float = 4.0
    gamma_gap_barrier: float = 40.0
    g_safe: float = 0.35
    g_min: float = 0.12
    beta: float = 10.0

    def __post_init__(self) -> None:
        if not (0.0 < self.g_min < self.g_safe < math.inf):
            raise ValueError(f"the gaps must satisfy 0 < g_min < g_safe, got {self.g_min}, "
                             f"{self.g_safe}")

    def __call__(self, g: ArrayLike) -> FloatArray:
        """c_gap at gaps g (any shape; inf costs 0)."""
        g = np.asarray(g, dtype=np.float64)
        near = np.where(np.isfinite(g), g, self.g_safe) / self.g_safe  # inf: beyond the safe gap
        headway = self.gamma_gap * np.square(1.0 - np.minimum(near, 1.0))
        soft = np.logaddexp(0.0, self.beta * (self.g_min / self.g_safe - near)) / self.beta
        barrier = self.gamma_gap_barrier * np.where(np.isfinite(g), soft**2, 0.0)
        return np.asarray(headway + barrier, dtype=np.float64)

    def loss(self, obstacle: Obstacle, phi: ArrayLike, v: ArrayLike, dt: float) -> FloatArray:
        """c_gap(g') for N robots and the M actions' speeds, (N, M) (Eqs. gap_step, gap_cost)."""
        return self(predicted_gap(obstacle, phi, v, dt))
