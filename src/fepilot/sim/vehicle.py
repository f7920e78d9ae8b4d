"""Differential-drive vehicle: commands held for a control period, kinematics at a fine sub-step.

A real Duckiebot does not make the nominal kinematic unicycle's motion, and this robot can
be given the same mismatches (``VehicleConfig``; all off by default). In physical order, each
command (v, omega), held for one control period:

1. body gains: the robot tries to make (``speed_gain`` v, ``turn_gain`` omega);
2. wheel speeds v_r,l = v +- (L/2) omega of those, times the trim gains 1 +- ``trim``, plus
   actuation noise (drawn once per command), saturated at ``wheel_speed_max`` and zeroed
   inside the motor deadband, like the real Duckiebot's motors;
3. the delay line: the wheel speeds reach the motors ``delay`` later (whole sub-steps);
4. body velocities of the wheels: vb = (v_r + v_l) / 2, wb = (v_r - v_l) / L;
5. first-order lags on vb and wb (time constants ``lag_v``, ``lag_omega``), solved exactly
   for an input held over each sub-step h: y+ = u + (y - u) exp(-h / tau). Their state (the
   body velocities now, ``Vehicle.body_velocity``) carries over from period to period;
6. the unicycle x' = v cos theta, y' = v sin theta, theta' = omega, integrated exactly along
   the arc of each sub-step's body velocities. With lags those are the lag outputs' exact
   means over the sub-step: heading and distance travelled are exact at every sub-step
   instant, the position is off by second order in the velocity change within a sub-step.

With ``speed_gain = turn_gain = 1`` and no lags, steps 1 and 5 are skipped: the robot moves
exactly (bit for bit) as it did before they existed.

These settings belong to the simulated robot and are independent of the controller's model
parameters (``RoverParams``): a mismatch between the two is a feature of the testbed.
``step_response_taps`` gives the linear part's response to one command, period by period.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.core.config import check_finite_numbers, check_keys

FloatArray = NDArray[np.float64]
_NO_WHEELS = np.empty((0, 2))  # placeholder for "no per-sub-step wheel speeds"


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
    speed_gain : float
        Body speed the robot makes per commanded m/s (dimensionless, > 0; a Duckiebot on its
        default kinematics calibration: ~0.7).
    turn_gain : float
        Body turn rate the robot makes per commanded rad/s (dimensionless, > 0; ~0.45).
    lag_v : float
        Time constant of the first-order lag of the body speed, s (>= 0, 0 = none; ~0.2).
    lag_omega : float
        Time constant of the first-order lag of the body turn rate, s (>= 0; ~0.25).
    """

    period: float = 0.2  # s
    substep: float = 0.01  # s
    wheel_base: float = 0.1  # m
    wheel_speed_max: float = 0.3  # m/s
    wheel_deadband: float = 0.07  # m/s
    wheel_noise_std: float = 0.0  # m/s
    trim: float = 0.0  # right gain 1 + trim, left 1 - trim
    delay: float = 0.0  # s
    speed_gain: float = 1.0  # achieved / commanded body speed
    turn_gain: float = 1.0  # achieved / commanded turn rate
    lag_v: float = 0.0  # s, time constant of the body speed
    lag_omega: float = 0.0  # s, time constant of the turn rate

    def __post_init__(self) -> None:
        check_finite_numbers(self)
        for name in ("period", "substep", "wheel_base", "wheel_speed_max", "speed_gain",
                     "turn_gain"):
            if getattr(self, name) <= 0:
                raise ValueError(f"VehicleConfig.{name} must be positive, "
                                 f"got {getattr(self, name)!r}")
        for name in ("wheel_deadband", "wheel_noise_std", "delay", "lag_v", "lag_omega"):
            if getattr(self, name) < 0:
                raise ValueError(f"VehicleConfig.{name} must be >= 0, got {getattr(self, name)!r}")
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

    @property
    def has_lag(self) -> bool:
        """Whether the body speed or the turn rate lags behind the wheels."""
        return self.lag_v > 0 or self.lag_omega > 0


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
    """Achieved (v_r, v_l) for a command, m/s: body gains, trim, noise, saturation, deadband."""
    v, omega = cfg.speed_gain * v, cfg.turn_gain * omega  # body gains (exact at gain 1)
    half = 0.5 * cfg.wheel_base * omega
    out = []
    for w in ((v + half) * (1 + cfg.trim) + noise[0], (v - half) * (1 - cfg.trim) + noise[1]):
        w = min(max(w, -cfg.wheel_speed_max), cfg.wheel_speed_max)  # motor saturation
        out.append(0.0 if abs(w) < cfg.wheel_deadband else w)  # motor deadband
    return out[0], out[1]


def _lag_operator(cfg: VehicleConfig) -> tuple[FloatArray, FloatArray]:
    """The lags over one period as linear maps of the sub-step wheel speeds and the start state.

    For an input u_j held over sub-step j (j = 0..n-1) and a = exp(-h / tau), the state at
    the start of sub-step k is y_k = a^k y_0 + (1 - a) sum_{j<k} a^(k-1-j) u_j, and the mean
    of the output over sub-step k is u_k + (y_k - u_k) c with c = (1 - a) tau / h. Written
    out as matrices (no powers of 1/a: safe for any tau >= 0; tau = 0 gives y = u), with the
    body velocities of the wheels (vb, wb) = ((v_r + v_l) / 2, (v_r - v_l) / L) folded in.

    Returns
    -------
    per_substep : (2 n + 2, 2 n + 2)
        Maps [v_r,0, v_l,0, ..., v_r,n-1, v_l,n-1, vb_0, wb_0] (wheel speeds of each sub-step,
        then the lag state) to [vb, wb] of rows k = 0..n-1 (the means over sub-step k) and
        k = n (the state at the end of the period), flattened row by row.
    held : (4, 2 n + 2)
        The same for wheel speeds held over the period: [v_r, v_l, vb_0, wb_0].
    """
    n, h = cfg.n_sub, cfg.substep
    k = np.arange(n + 1)[:, None]
    j = np.arange(n)[None, :]
    p = np.empty((n + 1, 2))  # weights of the start state
    m = np.zeros((n + 1, n, 2))  # weights of the body velocity inputs u_j
    for c, tau in enumerate((cfg.lag_v, cfg.lag_omega)):
        if tau > 0:
            a, one_a = math.exp(-h / tau), -math.expm1(-h / tau)
            mean = one_a * tau / h  # mean of exp(-t / tau) over a sub-step
        else:
            a, one_a, mean = 0.0, 1.0, 0.0
        decay = np.where(j < k, one_a * a ** np.maximum(k - 1 - j, 0), 0.0)  # y_k from u_j
        m[:n, :, c] = mean * decay[:n] + (1 - mean) * np.eye(n)  # sub-step means
        m[n, :, c] = decay[n]  # state at the end of the period
        p[:n, c] = mean * a ** k[:n, 0]
        p[n, c] = a**n
    body = np.array([[0.5, 1 / cfg.wheel_base], [0.5, -1 / cfg.wheel_base]])  # wheels -> (vb, wb)
    wheel = np.einsum("kjc,dc->jdkc", m, body).reshape(2 * n, 2 * n + 2)
    state = np.zeros((2, n + 1, 2))
    state[0, :, 0], state[1, :, 1] = p[:, 0], p[:, 1]
    state_rows = state.reshape(2, 2 * n + 2)
    held = wheel.reshape(n, 2, 2 * n + 2).sum(axis=0)
    return np.vstack([wheel, state_rows]), np.vstack([held, state_rows])


def step_response_taps(cfg: VehicleConfig, n: int = 4) -> tuple[FloatArray, FloatArray]:
    """How much of one command shows up in each of the next control periods.

    For the linear part of the robot (body gains, delay, lags; no trim, noise, saturation
    or deadband), a command held for one period only and zero after it: ``h_v[j]`` is the
    mean body speed over period j after the command was issued (j = 0 the period it is held)
    per commanded m/s, ``h_w[j]`` the mean turn rate per commanded rad/s. So the mean body
    speed over a period is ``sum_j h_v[j] v_(k-j)`` for commands v_k. The taps sum to
    ``speed_gain`` and ``turn_gain`` as n grows (delay and lags only spread the command).

    Parameters
    ----------
    cfg : VehicleConfig
    n : int
        Number of periods, >= 1.

    Returns
    -------
    h_v, h_w : (n,) arrays
        Dimensionless.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")
    # the wheels get a unit pulse from d to d + T (d the delay, T the period); in sub-steps
    ns, nd, h = cfg.n_sub, cfg.n_delay, cfg.substep
    cuts = sorted({*range(0, (n + 1) * ns, ns), nd, nd + ns} & set(range(n * ns + 1)))
    out = []
    for gain, tau in ((cfg.speed_gain, cfg.lag_v), (cfg.turn_gain, cfg.lag_omega)):
        area, y = np.zeros(n), 0.0  # response integrated over each period (s), lag state
        for k0, k1 in itertools.pairwise(cuts):  # the input is constant in between
            u, dt = float(nd <= k0 < nd + ns), (k1 - k0) * h
            if tau > 0:  # y = u + (y0 - u) exp(-t / tau), integrated and at the end
                area[k0 // ns] += u * dt - (y - u) * tau * math.expm1(-dt / tau)
                y = u + (y - u) * math.exp(-dt / tau)
            else:
                area[k0 // ns] += u * dt
                y = u
        out.append(gain * area / cfg.period)  # mean over each period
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
        self._lag = _lag_operator(config) if config.has_lag else None
        self.reset(pose)

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Put the robot at ``pose``, at rest (lags too), with an empty delay line."""
        if not all(math.isfinite(p) for p in pose):
            raise ValueError(f"pose must be finite, got {pose!r}")
        self._pose = np.array(pose, dtype=np.float64)
        self.t = 0.0
        # wheel speeds (v_r, v_l) of the sub-steps still in the delay line, at rest at first
        self._pending = np.zeros((self.config.n_delay, 2))
        self._body = np.zeros(2)  # (vb, wb) now: the lag state, m/s and rad/s
        self.path: FloatArray = self._pose[None, :].copy()  # sub-step poses of the last step
        self.wheels = (0.0, 0.0)

    @property
    def pose(self) -> tuple[float, float, float]:
        """Current (x, y, theta), theta wrapped to [-pi, pi)."""
        x, y, th = self._pose
        return float(x), float(y), float((th + math.pi) % (2 * math.pi) - math.pi)

    @property
    def body_velocity(self) -> tuple[float, float]:
        """Current body (speed, turn rate), m/s and rad/s, after the lags.

        The state of the lags at the end of the last period; without lags, the body velocity
        of the wheels in the last sub-step. (0, 0) after ``reset``.
        """
        return float(self._body[0]), float(self._body[1])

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
        # the wheel speeds applied now: `held` over the whole period, or else `w` per sub-step
        held: FloatArray | tuple[float, float] | None = self.wheels
        w = _NO_WHEELS
        if cfg.n_delay:
            line = np.concatenate([self._pending, np.tile(self.wheels, (cfg.n_sub, 1))])
            w, self._pending = line[: cfg.n_sub], line[cfg.n_sub:]  # (n_sub, 2)
            held = None if np.ptp(w, axis=0).any() else w[0]
        if self._lag is not None:
            path = self._lagged(held, w)
        elif held is not None:
            vb = 0.5 * (held[0] + held[1])  # body speed of a differential drive
            wb = (held[0] - held[1]) / cfg.wheel_base  # body turn rate
            path = self._integrate_held(vb, wb)
            self._body[:] = vb, wb
        else:
            vb_j = 0.5 * (w[:, 0] + w[:, 1])  # body speed of a differential drive
            wb_j = (w[:, 0] - w[:, 1]) / cfg.wheel_base  # body turn rate
            path = self._integrate(vb_j, wb_j)
            self._body[:] = vb_j[-1], wb_j[-1]
        self.path = path
        self._pose = path[-1].copy()
        self.t += cfg.period
        return self.pose

    def _lagged(self, held: FloatArray | tuple[float, float] | None,
                w: FloatArray) -> FloatArray:
        """Sub-step poses under the lagged body velocities of the wheel speeds, ``held`` (2,)
        over the period or else ``w`` (n_sub, 2) per sub-step; advances the lag state."""
        assert self._lag is not None
        n = self.config.n_sub
        if held is not None:  # y = G [wheels, y_0] (see _lag_operator)
            y = np.array([held[0], held[1], self._body[0], self._body[1]]) @ self._lag[1]
        else:
            y = np.concatenate([w.ravel(), self._body]) @ self._lag[0]
        self._body = y[2 * n:]  # (vb, wb) at the end of the period
        return self._integrate(y[: 2 * n: 2], y[1: 2 * n: 2])

    def _integrate_held(self, vb: float, wb: float) -> FloatArray:
        """Sub-step poses (n_sub + 1, 3) under body velocities held over the whole period."""
        cfg = self.config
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

    def _integrate(self, vb: FloatArray, wb: FloatArray) -> FloatArray:
        """Sub-step poses (n_sub + 1, 3) under per-sub-step body velocities vb, wb (n_sub,)."""
        cfg = self.config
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
