"""The environment model's mean mu_p: the exact one-step unicycle in lane coordinates.

d' = d + (v / omega)(cos phi - cos(phi + omega dt)),  phi' = phi + omega dt,
with the limit d' = d + v sin(phi) dt as omega -> 0 (Sec. "Control Pipeline"; NOTES.md).
Using cos a - cos(a + b) = 2 sin(a + b/2) sin(b/2), the update is written as
d' = d + v dt sin(phi + omega dt / 2) sinc(omega dt / 2), which is smooth through omega = 0:
no branch, no jump.

On a road of curvature kappa (1/m, left turns positive) the lane frame turns with the road: the
robot advances along the lane by Delta s = v dt sinc(omega dt / 2) cos(phi + omega dt / 2) /
(1 - kappa d), its heading relative to the lane becomes phi' = phi + omega dt - kappa Delta s, and
d moves along the midpoint relative heading, d' = d + v dt sinc(.) sin(phi + omega dt / 2 -
kappa Delta s / 2) (the Frenet frame, second order in the step; docs/horizon.md, "Curvature
preview"). The paper's model is kappa = 0.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def unicycle_lane_step(x: FloatArray, u: FloatArray, dt: float,
                       kappa: float = 0.0) -> FloatArray:
    """mu_p(x, u): the next lane pose for every state and action.

    Parameters
    ----------
    x : array (N, 2) or (2,)
        Lane poses [d, phi] (m, rad).
    u : array (M, 2)
        Actions [v, omega] (m/s, rad/s).
    dt : float
        Control period, s.
    kappa : float
        Road curvature, 1/m (0: the paper's straight-lane model).

    Returns
    -------
    array (N, M, 2), or (M, 2) for a single state
    """
    x = np.asarray(x, dtype=np.float64)
    single = x.ndim == 1
    xs = x[None, :] if single else x
    d, phi = xs[:, 0:1], xs[:, 1:2]  # (N, 1)
    v, omega = u[:, 0], u[:, 1]  # (M,)
    half = 0.5 * omega * dt
    # np.sinc(y) = sin(pi y) / (pi y), so sinc(half) = np.sinc(half / pi).
    reach = v * dt * np.sinc(half / np.pi)  # (M,)
    phi_next = phi + omega * dt
    if kappa == 0.0:
        d_next = d + reach * np.sin(phi + half)  # exact unicycle, smooth in omega
    else:  # the lane frame turns by kappa Delta s, at the midpoint for d (module docstring)
        turn = kappa * reach * np.cos(phi + half) / (1.0 - kappa * d)
        d_next = d + reach * np.sin(phi + half - 0.5 * turn)
        phi_next = phi_next - turn
    out = np.stack([d_next, np.broadcast_to(phi_next, d_next.shape)], axis=-1)
    return out[0] if single else out


class UnicycleLaneModel:
    """p(x'|x,u) = N(mu_p, sigma^2 I) with mu_p the exact one-step unicycle.

    With ``curvature`` the road's curvature ``context.kappa`` (a map, the road-shape estimate)
    turns the lane frame; without it (the paper) the road is straight.
    """

    def __init__(self, dt: float, sigma: float, curvature: bool = False) -> None:
        self.dt = float(dt)
        self.sigma = float(sigma)
        self.curvature = bool(curvature)

    def mean(self, x: FloatArray, u: FloatArray, context: object = None) -> FloatArray:
        """mu_p, (N, 2) x (M, 2) -> (N, M, 2); ``context`` matters only with ``curvature``
        (its ``kappa``, 1/m)."""
        kappa = float(getattr(context, "kappa", 0.0)) if self.curvature else 0.0
        if kappa != 0.0:
            return unicycle_lane_step(x, u, self.dt, kappa)
        if np.ndim(x) == 1 and len(u) == 1:  # one state, one action: scalar math is cheapest
            d, phi = float(x[0]), float(x[1])
            v, omega = float(u[0][0]), float(u[0][1])
            half = 0.5 * omega * self.dt
            sinc = math.sin(half) / half if half != 0.0 else 1.0
            return np.array([[d + v * self.dt * sinc * math.sin(phi + half),
                              phi + omega * self.dt]])  # the same exact unicycle
        return unicycle_lane_step(x, u, self.dt)
