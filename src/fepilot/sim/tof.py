"""The Duckiebot's front time-of-flight range sensor, simulated (docs/fleet.md).

The Duckiebot (DB21) carries a VL53L0X at the front centre, read by Duckietown's
``tof_driver`` node in its BETTER mode: a field of view of 25 degrees, readings from 0.05 m to
1.2 m, a 66 ms timing budget (at most 15 readings per second), published as
``sensor_msgs/Range`` on ``/<robot>/front_center_tof_driver_node/range``; with nothing in range
the sensor reports a distance beyond ``max_range`` ("out of range"). Here:

- the cone is sampled by ``n_rays`` rays from the front bumper; a ray's reading is its distance
  to the nearest edge of another robot's footprint (other objects are not simulated);
- the reading is the nearest ray's, with Gaussian noise of ``noise_rel`` of the distance (the
  VL53L0X's ranging accuracy of a few percent), clipped below at ``min_range``;
- nothing within ``max_range`` reads ``inf`` (our "out of range").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.sim.fleet import ROBOT_LENGTH, footprints

__all__ = ["TofConfig", "TofSensor"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TofConfig:
    """The sensor's characteristics (defaults: the Duckiebot's VL53L0X in BETTER mode)."""

    fov: float = math.radians(25.0)  # rad, full cone
    min_range: float = 0.05  # m
    max_range: float = 1.2  # m
    rate_hz: float = 15.0  # readings per second
    noise_rel: float = 0.03  # std of a reading, relative to the distance
    n_rays: int = 9

    def __post_init__(self) -> None:
        if not (0 < self.fov < math.pi and 0 <= self.min_range < self.max_range
                and self.rate_hz > 0 and self.noise_rel >= 0 and self.n_rays >= 1):
            raise ValueError(f"invalid TofConfig {self}")


class TofSensor:
    """Front ranges of N robots from their poses.

    Parameters
    ----------
    config : TofConfig, optional
    """

    def __init__(self, config: TofConfig | None = None) -> None:
        self.config = config or TofConfig()
        c = self.config
        self._angles = (np.linspace(-0.5 * c.fov, 0.5 * c.fov, c.n_rays) if c.n_rays > 1
                        else np.zeros(1))

    def measure(self, poses: ArrayLike, rng: np.random.Generator | None = None,
                active: ArrayLike | None = None) -> FloatArray:
        """The range each robot reads (N,), m; inf when nothing is within ``max_range``.

        ``active`` (N,) bool: robots that are on the road (default all); an inactive robot still
        blocks the others' rays (a stopped robot is an obstacle).
        """
        return self.read(self.true_ranges(poses), rng, active)

    def read(self, true: ArrayLike, rng: np.random.Generator | None = None,
             active: ArrayLike | None = None) -> FloatArray:
        """The readings (N,) of noise-free ranges ``true`` (N,): noise, ``min_range`` and
        ``max_range`` applied (inf: out of range; NaN: inactive robots)."""
        dist = np.asarray(true, dtype=np.float64)
        N = dist.shape[0]
        c = self.config
        if rng is not None and c.noise_rel > 0:
            finite = np.isfinite(dist)
            noisy = dist * (1.0 + c.noise_rel * rng.standard_normal(N))
            dist = np.where(finite, np.maximum(noisy, c.min_range), dist)
        dist = np.where(dist > c.max_range, np.inf, dist)
        if active is not None:
            dist = np.where(np.asarray(active, dtype=bool), dist, np.nan)
        return np.asarray(dist, dtype=np.float64)

    def true_ranges(self, poses: ArrayLike) -> FloatArray:
        """Noise-free distance (N,) from each front bumper to the nearest other footprint inside
        the cone (inf: none within ``max_range``)."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        N = p.shape[0]
        th = p[:, 2]
        origin = p[:, :2] + 0.5 * ROBOT_LENGTH * np.stack([np.cos(th), np.sin(th)], -1)  # (N, 2)
        ang = th[:, None] + self._angles[None, :]  # (N, R)
        d = np.stack([np.cos(ang), np.sin(ang)], -1)  # (N, R, 2)
        corners = footprints(p)  # (N, 4, 2)
        a = corners  # edges a -> b of every robot
        b = np.roll(corners, -1, axis=1)
        e = b - a  # (N, 4, 2)
        # ray o + t d meets edge a + s e: solve [d, -e] [t, s] = a - o for every (i, r, j, k)
        w = a[None, None, :, :, :] - origin[:, None, None, None, :]  # (N, 1, N, 4, 2)
        dd = d[:, :, None, None, :]  # (N, R, 1, 1, 2)
        ee = e[None, None, :, :, :]  # (1, 1, N, 4, 2)
        den = dd[..., 0] * (-ee[..., 1]) - dd[..., 1] * (-ee[..., 0])  # det [d, -e]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * (-ee[..., 1]) - w[..., 1] * (-ee[..., 0])) / den
            s = (dd[..., 0] * w[..., 1] - dd[..., 1] * w[..., 0]) / den
        ok = (np.abs(den) > 1e-12) & (t >= 0) & (s >= 0) & (s <= 1)
        ok &= ~np.eye(N, dtype=bool)[:, None, :, None]  # not one's own footprint
        t = np.where(ok, t, np.inf)
        return np.asarray(t.min(axis=(1, 2, 3)), dtype=np.float64)
