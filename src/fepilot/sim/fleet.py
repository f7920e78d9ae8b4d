"""Several robots on one road: their motion as arrays, and collisions of their footprints.

Each robot is a differential drive (``VehicleConfig``: body gains, trim, wheel noise,
saturation and deadband; the fleet has no actuation delay or lag) holding its command for one
control period, integrated exactly (unicycle arcs) and checked for collisions at ``n_check``
instants of the period. A robot's footprint is a ``ROBOT_LENGTH`` x ``ROBOT_WIDTH`` rectangle
centred on its pose; two robots collide when their rectangles overlap (separating-axis test).
A robot that collides stops where it is, for the rest of the run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.sim.vehicle import VehicleConfig

__all__ = ["ROBOT_LENGTH", "ROBOT_WIDTH", "Collision", "Fleet", "footprints", "overlapping"]

FloatArray = NDArray[np.float64]
#: A Duckiebot's footprint, m.
ROBOT_LENGTH, ROBOT_WIDTH = 0.18, 0.13


def footprints(poses: ArrayLike) -> FloatArray:
    """The corners (N, 4, 2) of the robots' rectangles at poses (N, 3), counter-clockwise."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    hl, hw = 0.5 * ROBOT_LENGTH, 0.5 * ROBOT_WIDTH
    local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])  # (4, 2)
    x = p[:, None, 0] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    y = p[:, None, 1] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([x, y], axis=-1)


def overlapping(poses: ArrayLike) -> NDArray[np.bool_]:
    """Which pairs of robots' footprints overlap, (N, N) symmetric, False on the diagonal.

    The separating-axis test: two convex rectangles are apart iff their projections on one of
    the four edge normals do not overlap.
    """
    corners = footprints(poses)  # (N, 4, 2)
    N = corners.shape[0]
    th = np.asarray(poses, dtype=np.float64).reshape(-1, 3)[:, 2]
    axes = np.stack([np.stack([np.cos(th), np.sin(th)], -1),
                     np.stack([-np.sin(th), np.cos(th)], -1)], axis=1).reshape(2 * N, 2)
    proj = np.einsum("nka,ma->nmk", corners, axes)  # corner k of robot n on axis m
    lo, hi = proj.min(axis=2), proj.max(axis=2)  # (N, 2N)
    apart = (hi[:, None, :] < lo[None, :, :]) | (hi[None, :, :] < lo[:, None, :])  # (N, N, 2N)
    owner = np.arange(2 * N) // 2  # the robot each axis belongs to
    idx = np.arange(N)
    own = ((owner[None, None, :] == idx[:, None, None])
           | (owner[None, None, :] == idx[None, :, None]))
    hit = ~np.any(apart & own, axis=2)  # no separating axis among the pair's own four
    np.fill_diagonal(hit, False)
    return np.asarray(hit, dtype=bool)


@dataclass(frozen=True)
class Collision:
    """Two robots whose footprints overlapped at time ``t`` (s)."""

    i: int
    j: int
    t: float


class Fleet:
    """N robots on one road, moved together.

    Parameters
    ----------
    poses : array (N, 3)
        Start poses (x, y, theta).
    configs : sequence of VehicleConfig
        One per robot (the same ``period``; no delay or lag).
    rng : numpy.random.Generator, optional
        Wheel noise.
    n_check : int
        Instants per period at which collisions are checked (the end of the period included).
    """

    def __init__(self, poses: ArrayLike, configs: Sequence[VehicleConfig],
                 rng: np.random.Generator | None = None, n_check: int = 4) -> None:
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if len(configs) != len(p) or len(p) < 1:
            raise ValueError(f"got {len(configs)} vehicle configs for {len(p)} robots")
        periods = {c.period for c in configs}
        if len(periods) != 1:
            raise ValueError(f"every robot needs the same control period, got {sorted(periods)}")
        if any(c.delay or c.lag_v or c.lag_omega for c in configs):
            raise ValueError("the fleet simulates no actuation delay or lag")
        if n_check < 1:
            raise ValueError(f"n_check must be >= 1, got {n_check}")
        self.period = float(next(iter(periods)))
        self.n_check = int(n_check)
        self.rng = rng
        self.t = 0.0
        self._pose = p.copy()
        self.stopped = np.zeros(len(p), dtype=bool)
        self.collisions: list[Collision] = []

        def col(name: str) -> FloatArray:
            return np.array([getattr(c, name) for c in configs], dtype=np.float64)

        self._gain_v, self._gain_w, self._trim = col("speed_gain"), col("turn_gain"), col("trim")
        self._noise, self._base = col("wheel_noise_std"), col("wheel_base")
        self._w_max, self._dead = col("wheel_speed_max"), col("wheel_deadband")

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(self._pose.shape[0])

    @property
    def poses(self) -> FloatArray:
        """The robots' poses (N, 3) now."""
        return self._pose.copy()

    def _body(self, u: FloatArray) -> FloatArray:
        """Achieved body (v, omega) (N, 2) of commands (N, 2): gains, trim, noise, saturation,
        deadband (as ``fepilot.sim.vehicle.wheel_speeds``, per robot)."""
        v, w = self._gain_v * u[:, 0], self._gain_w * u[:, 1]
        half = 0.5 * self._base * w
        wheels = np.stack([(v + half) * (1 + self._trim), (v - half) * (1 - self._trim)], -1)
        if self.rng is not None and np.any(self._noise > 0):
            wheels = wheels + self._noise[:, None] * self.rng.standard_normal((self.n, 2))
        wheels = np.clip(wheels, -self._w_max[:, None], self._w_max[:, None])  # saturation
        wheels = np.where(np.abs(wheels) < self._dead[:, None], 0.0, wheels)  # deadband
        return np.stack([0.5 * (wheels[:, 0] + wheels[:, 1]),
                         (wheels[:, 0] - wheels[:, 1]) / self._base], axis=-1)

    def step(self, commands: ArrayLike) -> FloatArray:
        """Hold the commands (N, 2) for one period; stopped robots stay. Returns the new poses;
        new collisions are appended to :attr:`collisions` and their robots stopped.

        Raises
        ------
        ValueError
            For commands of the wrong shape or not finite.
        """
        u = np.asarray(commands, dtype=np.float64)
        if u.shape != (self.n, 2) or not np.all(np.isfinite(u)):
            raise ValueError(f"commands must be finite, shape ({self.n}, 2), got {u.shape}")
        body = self._body(u)
        body[self.stopped] = 0.0
        x0 = self._pose
        # broad phase: footprints can only touch within their diagonal, plus what both move
        reach = np.hypot(ROBOT_LENGTH, ROBOT_WIDTH) + 2 * np.max(np.abs(body[:, 0])) * self.period
        gap = np.linalg.norm(x0[:, None, :2] - x0[None, :, :2], axis=-1)
        np.fill_diagonal(gap, np.inf)
        checks = self.n_check if np.min(gap) <= reach else 0
        for k in range(1, checks + 1):  # a loop over check instants, not robots
            tau = self.period * k / self.n_check
            pose = _arc(x0, body, tau)
            hit = overlapping(pose) & ~(self.stopped[:, None] & self.stopped[None, :])
            if np.any(hit):
                i, j = np.nonzero(np.triu(hit))
                self.collisions += [Collision(int(a), int(b), self.t + tau)
                                    for a, b in zip(i, j, strict=True)]
                newly = np.zeros(self.n, dtype=bool)
                newly[i] = newly[j] = True
                x0 = np.where(newly[:, None], pose, x0)  # they stop here
                body[newly] = 0.0
                self.stopped |= newly
        self._pose = _arc(x0, body, self.period)  # the stopped have body 0: they stay
        self.t += self.period
        return self.poses


def _arc(x0: FloatArray, body: FloatArray, tau: float) -> FloatArray:
    """Poses after ``tau`` s of constant body (v, omega) from poses x0 (N, 3): unicycle arcs."""
    v, w = body[:, 0], body[:, 1]
    th = x0[:, 2]
    half = 0.5 * w * tau
    reach = v * tau * np.sinc(half / np.pi)  # the chord, smooth through omega = 0
    return np.stack([x0[:, 0] + reach * np.cos(th + half), x0[:, 1] + reach * np.sin(th + half),
                     th + w * tau], axis=-1)
