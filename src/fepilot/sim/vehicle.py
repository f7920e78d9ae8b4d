"""Differential-drive vehicle: commands held for a control period, kinematics at a fine sub-step.

Each command (v, omega) is turned into wheel speeds v_r,l = v +- (L/2) omega, which are
perturbed by actuation noise and a trim mismatch, saturated at ``wheel_speed_max`` and zeroed
inside the motor deadband, like the real Duckiebot's motors. The resulting body velocities
drive the unicycle x' = v cos theta, y' = v sin theta, theta' = omega, integrated exactly over
each sub-step. A command can reach the wheels after an actuation delay.

These settings belong to the simulated robot and are independent of the controller's model
parameters (``RoverParams``): a mismatch between the two is a feature of the testbed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.core.config import check_finite_numbers, check_keys

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleConfig:
    """The simulated robot's actuation.

    Attributes
    ----------
    period : float
        Control period: each command is held this long, s.
    substep : float
        Integration step, s (``period`` must be a whole multiple of it).
    wheel_base : float
        Distance between the wheels, m.
    wheel_speed_max : float
        Wheel speed saturation, m/s.
    wheel_deadband : float
        A wheel commanded below this speed (in magnitude) does not turn, m/s.
    wheel_noise_std : float
        Standard deviation of additive noise on each wheel speed, drawn once per command, m/s.
    trim : float
        Gain mismatch of the wheels: right gain 1 + trim, left 1 - trim (dimensionless).
    delay : float
        Actuation delay between a command and the wheels, s (a multiple of ``substep``).
    """

    period: float = 0.2
    substep: float = 0.01
    wheel_base: float = 0.1
    wheel_speed_max: float = 0.3
    wheel_deadband: float = 0.07
    wheel_noise_std: float = 0.0
    trim: float = 0.0
    delay: float = 0.0

    def __post_init__(self) -> None:
        check_finite_numbers(self)
        for name in ("period", "substep", "wheel_base", "wheel_speed_max"):
            if getattr(self, name) <= 0:
                raise ValueError(f"VehicleConfig.{name} must be positive")
        for name in ("wheel_deadband", "wheel_noise_std", "delay"):
            if getattr(self, name) < 0:
                raise ValueError(f"VehicleConfig.{name} must be >= 0")
        if abs(self.trim) >= 1:
            raise ValueError("VehicleConfig.trim must lie in (-1, 1)")
        for name in ("period", "delay"):
            ratio = getattr(self, name) / self.substep
            if abs(ratio - round(ratio)) > 1e-6:
                raise ValueError(f"VehicleConfig.{name} must be a multiple of substep")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VehicleConfig:
        """Build from a mapping; an unknown key is an error that names it."""
        check_keys(cls, data)
        return cls(**data)

    @property
    def n_sub(self) -> int:
        """Sub-steps per control period."""
        return round(self.period / self.substep)

    @property
    def n_delay(self) -> int:
        """Actuation delay in sub-steps."""
        return round(self.delay / self.substep)


@dataclass(frozen=True)
class SensingNoise:
    """Gaussian noise added to the true lane pose before the controller sees it.

    Attributes
    ----------
    d_std : float
        Standard deviation on d, m.
    phi_std : float
        Standard deviation on phi, rad.
    d_bias, phi_bias : float
        Constant offsets (a miscalibrated ground projection), m and rad.
    """

    d_std: float = 0.0
    phi_std: float = 0.0
    d_bias: float = 0.0
    phi_bias: float = 0.0

    def __post_init__(self) -> None:
        check_finite_numbers(self)
        if self.d_std < 0 or self.phi_std < 0:
            raise ValueError(f"SensingNoise d_std and phi_std must be >= 0, "
                             f"got {self.d_std}, {self.phi_std}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SensingNoise:
        """Build from a mapping; an unknown key is an error that names it."""
        check_keys(cls, data)
        return cls(**data)

    def apply(self, d: float, phi: float, rng: np.random.Generator | None) -> tuple[float, float]:
        """The measured (d, phi): truth plus bias plus noise (no noise without ``rng``)."""
        d_m, phi_m = d + self.d_bias, phi + self.phi_bias
        if rng is not None and (self.d_std > 0 or self.phi_std > 0):
            n = rng.standard_normal(2)
            d_m += self.d_std * float(n[0])
            phi_m += self.phi_std * float(n[1])
        return d_m, float((phi_m + math.pi) % (2 * math.pi) - math.pi)


def wheel_speeds(cfg: VehicleConfig, v: float, omega: float,
                 noise: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """Achieved (v_r, v_l) for a command: trim, noise, saturation and deadband applied."""
    half = 0.5 * cfg.wheel_base * omega
    out = []
    for w in ((v + half) * (1 + cfg.trim) + noise[0], (v - half) * (1 - cfg.trim) + noise[1]):
        w = min(max(w, -cfg.wheel_speed_max), cfg.wheel_speed_max)  # motor saturation
        out.append(0.0 if abs(w) < cfg.wheel_deadband else w)  # motor deadband
    return out[0], out[1]


class Vehicle:
    """A simulated differential-drive robot.

    Parameters
    ----------
    config : VehicleConfig
    pose : (x, y, theta)
        Initial world pose, m and rad.
    rng : numpy.random.Generator, optional
        Source of actuation noise (required when ``config.wheel_noise_std > 0``).
    """

    def __init__(self, config: VehicleConfig, pose: tuple[float, float, float],
                 rng: np.random.Generator | None = None) -> None:
        if config.wheel_noise_std > 0 and rng is None:
            raise ValueError("actuation noise needs an rng")
        self.config = config
        self.rng = rng
        self._tj = np.arange(config.n_sub + 1) * config.substep  # sub-step instants in a period
        self.reset(pose)

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Put the robot at ``pose``, at rest, with an empty delay line."""
        if not all(math.isfinite(p) for p in pose):
            raise ValueError(f"pose must be finite, got {pose!r}")
        self._pose = np.array(pose, dtype=np.float64)
        self.t = 0.0
        # wheel speeds (v_r, v_l) of the sub-steps still in the delay line, at rest at first
        self._pending = np.zeros((self.config.n_delay, 2))
        self.path: FloatArray = self._pose[None, :].copy()  # sub-step poses of the last step
        self.wheels = (0.0, 0.0)

    @property
    def pose(self) -> tuple[float, float, float]:
        """Current (x, y, theta), theta wrapped to [-pi, pi)."""
        x, y, th = self._pose
        return float(x), float(y), float((th + math.pi) % (2 * math.pi) - math.pi)

    def step(self, v: float, omega: float) -> tuple[float, float, float]:
        """Hold the command (v, omega) for one control period; return the new pose.

        Raises
        ------
        ValueError
            If the command is not finite.
        """
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"command must be finite, got ({v!r}, {omega!r})")
        cfg = self.config
        noise = (0.0, 0.0)
        if cfg.wheel_noise_std > 0 and self.rng is not None:
            n = self.rng.standard_normal(2)
            noise = (cfg.wheel_noise_std * float(n[0]), cfg.wheel_noise_std * float(n[1]))
        self.wheels = wheel_speeds(cfg, float(v), float(omega), noise)
        if cfg.n_delay:
            line = np.concatenate([self._pending, np.tile(self.wheels, (cfg.n_sub, 1))])
            w, self._pending = line[: cfg.n_sub], line[cfg.n_sub:]  # (n_sub, 2) applied now
            path = self._integrate(w) if np.ptp(w, axis=0).any() else self._integrate_held(w[0])
        else:
            path = self._integrate_held(self.wheels)
        self.path = path
        self._pose = path[-1].copy()
        self.t += cfg.period
        return self.pose

    def _integrate_held(self, wheels: tuple[float, float] | FloatArray) -> FloatArray:
        """Sub-step poses (n_sub + 1, 3) under wheel speeds held over the whole period."""
        cfg = self.config
        vb = 0.5 * (wheels[0] + wheels[1])  # body speed of a differential drive
        wb = (wheels[0] - wheels[1]) / cfg.wheel_base  # body turn rate
        x0, y0, th0 = self._pose
        tj = self._tj  # sub-step instants
        path = np.empty((cfg.n_sub + 1, 3))
        path[:, 2] = th0 + wb * tj  # theta' = omega
        if abs(wb) < 1e-12:  # x' = v cos theta, y' = v sin theta with theta constant
            path[:, 0] = x0 + vb * tj * math.cos(th0)
            path[:, 1] = y0 + vb * tj * math.sin(th0)
        else:  # the exact unicycle arc of radius v / omega
            path[:, 0] = x0 + vb / wb * (np.sin(path[:, 2]) - math.sin(th0))
            path[:, 1] = y0 - vb / wb * (np.cos(path[:, 2]) - math.cos(th0))
        return path

    def _integrate(self, w: FloatArray) -> FloatArray:
        """Sub-step poses (n_sub + 1, 3) under per-sub-step wheel speeds w (n_sub, 2)."""
        cfg = self.config
        vb = 0.5 * (w[:, 0] + w[:, 1])  # body speed of a differential drive
        wb = (w[:, 0] - w[:, 1]) / cfg.wheel_base  # body turn rate
        h = cfg.substep
        th0 = self._pose[2] + np.concatenate([[0.0], np.cumsum(wb * h)[:-1]])  # (n_sub,)
        half = 0.5 * wb * h
        reach = vb * h * np.sinc(half / np.pi)  # exact unicycle chord over one sub-step
        path = np.empty((cfg.n_sub + 1, 3))
        path[0] = self._pose
        path[1:, 0] = self._pose[0] + np.cumsum(reach * np.cos(th0 + half))
        path[1:, 1] = self._pose[1] + np.cumsum(reach * np.sin(th0 + half))
        path[1:, 2] = th0 + 2 * half
        return path
