"""The discretized action set U = [0, v_max] x [-omega_max, omega_max] (Sec. "Control Pipeline").

Two grids are offered, because the paper and the authors' code differ (NOTES.md):
- ``endpoint=True``: the paper's uniform M_v x M_omega grid including both ends (11 x 21);
- ``endpoint=False``: the code's grid, M_v steps of v_max / M_v from 0 and M_omega steps of
  2 omega_max / M_omega from -omega_max, both ends excluded at the top (10 x 20).
A differential-drive feasibility filter then keeps the actions whose wheel speeds
v_r,l = v +- (L/2) omega the motors can produce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Tolerance for comparisons of wheel speeds with their limits (grid values are not exact).
TIE_TOL = 1e-9


@dataclass(frozen=True)
class DiffDriveLimits:
    """Wheel limits of a differential-drive robot.

    Attributes
    ----------
    wheel_base : float
        Distance between the wheels L, m.
    wheel_speed_max : float
        Saturation of each wheel's linear speed, m/s.
    wheel_deadband : float
        Motor deadband, m/s: a wheel speed strictly between 0 and this is not produced.
    inclusive : bool
        Whether a wheel speed exactly at ``wheel_speed_max`` is feasible (the authors' code:
        no, the test is strict).
    """

    wheel_base: float = 0.1
    wheel_speed_max: float = 0.3
    wheel_deadband: float = 0.07
    inclusive: bool = False

    def feasible(self, u: FloatArray) -> NDArray[np.bool_]:
        """Which actions (M, 2) = (v, omega) the wheels can produce, (M,) booleans.

        Straight motions (omega = 0) are exempt from the deadband, as in the authors' code.
        """
        v, omega = u[..., 0], u[..., 1]
        half = 0.5 * self.wheel_base * omega
        wheels = np.stack([v + half, v - half], axis=-1)  # v_r, v_l
        speed = np.abs(wheels)
        if self.inclusive:
            saturated = speed > self.wheel_speed_max + TIE_TOL
        else:
            saturated = speed >= self.wheel_speed_max - TIE_TOL
        in_deadband = (speed > TIE_TOL) & (speed < self.wheel_deadband - TIE_TOL)
        straight = np.abs(omega) < TIE_TOL
        ok = ~np.any(saturated, axis=-1) & (straight | ~np.any(in_deadband, axis=-1))
        return np.asarray(ok, dtype=np.bool_)


def candidate_grid(
    v_max: float, omega_max: float, M_v: int, M_omega: int, endpoint: bool = True
) -> FloatArray:
    """All M_v * M_omega candidate actions (v, omega), v-major, shape (M_v * M_omega, 2)."""
    if M_v < 1 or M_omega < 1:
        raise ValueError(f"grid sizes must be >= 1, got M_v={M_v}, M_omega={M_omega}")
    if endpoint:
        v = np.linspace(0.0, v_max, M_v) if M_v > 1 else np.array([0.0])
        w = np.linspace(-omega_max, omega_max, M_omega) if M_omega > 1 else np.array([0.0])
    else:
        v = np.arange(M_v) * (v_max / M_v)
        w = -omega_max + np.arange(M_omega) * (2.0 * omega_max / M_omega)
    V, W = np.meshgrid(v, w, indexing="ij")
    return np.stack([V.ravel(), W.ravel()], axis=-1)


def action_grid(
    v_max: float,
    omega_max: float,
    M_v: int,
    M_omega: int,
    endpoint: bool = True,
    limits: DiffDriveLimits | None = None,
) -> FloatArray:
    """The feasible action set, (M, 2) with M <= M_v * M_omega.

    ``limits=None`` keeps every candidate (no feasibility filter).
    """
    u = candidate_grid(v_max, omega_max, M_v, M_omega, endpoint)
    if limits is not None:
        u = u[limits.feasible(u)]
    if len(u) == 0:
        raise ValueError("the feasibility filter leaves no action on the grid")
    u = np.ascontiguousarray(u)
    u.setflags(write=False)
    return u
