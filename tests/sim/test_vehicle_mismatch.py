"""The robot's mismatches against the nominal unicycle: body gains, trim, delay and lags.

Checked against physical facts (steady states, the 1 - 1/e point of a first-order lag, the
trim's turn rate, coasting distances), an independent fine Euler integration, and a copy of
the vehicle as it was before the mismatches existed (the defaults must reproduce it bit for bit).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fepilot.sim.vehicle import Vehicle, VehicleConfig, step_response_taps

# A Duckiebot on its default kinematics calibration, roughly
DUCKIE = VehicleConfig(speed_gain=0.7, turn_gain=0.45, delay=0.15, lag_v=0.2, lag_omega=0.25,
                       trim=0.05)
LINEAR = dict(wheel_deadband=0.0, wheel_speed_max=100.0, trim=0.0)  # no wheel nonlinearity


def heading(veh: Vehicle) -> float:
    """Unwrapped heading at the end of the last period, rad."""
    return float(veh.path[-1, 2])


# ---------------------------------------------------------------- the vehicle before this work


class _OldVehicle:
    """Verbatim copy of the vehicle's physics before gains and lags (the reference)."""

    def __init__(self, cfg: VehicleConfig, pose: tuple[float, float, float],
                 rng: np.random.Generator | None = None) -> None:
        self.cfg, self.rng = cfg, rng
        self._tj = np.arange(cfg.n_sub + 1) * cfg.substep
        self._pose = np.array(pose, dtype=np.float64)
        self._pending = np.zeros((cfg.n_delay, 2))
        self.path = self._pose[None, :].copy()
        self.wheels = (0.0, 0.0)

    def wheel_speeds(self, v: float, omega: float,
                     noise: tuple[float, float]) -> tuple[float, float]:
        cfg = self.cfg
        half = 0.5 * cfg.wheel_base * omega
        out = []
        for w in ((v + half) * (1 + cfg.trim) + noise[0], (v - half) * (1 - cfg.trim) + noise[1]):
            w = min(max(w, -cfg.wheel_speed_max), cfg.wheel_speed_max)
            out.append(0.0 if abs(w) < cfg.wheel_deadband else w)
        return out[0], out[1]

    def step(self, v: float, omega: float) -> None:
        cfg = self.cfg
        noise = (0.0, 0.0)
        if cfg.wheel_noise_std > 0 and self.rng is not None:
            n = self.rng.standard_normal(2)
            noise = (cfg.wheel_noise_std * float(n[0]), cfg.wheel_noise_std * float(n[1]))
        self.wheels = self.wheel_speeds(float(v), float(omega), noise)
        if cfg.n_delay:
            line = np.concatenate([self._pending, np.tile(self.wheels, (cfg.n_sub, 1))])
            w, self._pending = line[: cfg.n_sub], line[cfg.n_sub:]
            path = self._integrate(w) if np.ptp(w, axis=0).any() else self._integrate_held(w[0])
        else:
            path = self._integrate_held(self.wheels)
        self.path = path
        self._pose = path[-1].copy()

    def _integrate_held(self, wheels: tuple[float, float] | np.ndarray) -> np.ndarray:
        cfg = self.cfg
        vb = 0.5 * (wheels[0] + wheels[1])
        wb = (wheels[0] - wheels[1]) / cfg.wheel_base
        x0, y0, th0 = self._pose
        tj = self._tj
        path = np.empty((cfg.n_sub + 1, 3))
        path[:, 2] = th0 + wb * tj
        if abs(wb) < 1e-12:
            path[:, 0] = x0 + vb * tj * math.cos(th0)
            path[:, 1] = y0 + vb * tj * math.sin(th0)
        else:
            path[:, 0] = x0 + vb / wb * (np.sin(path[:, 2]) - math.sin(th0))
            path[:, 1] = y0 - vb / wb * (np.cos(path[:, 2]) - math.cos(th0))
        return path

    def _integrate(self, w: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        vb = 0.5 * (w[:, 0] + w[:, 1])
        wb = (w[:, 0] - w[:, 1]) / cfg.wheel_base
        h = cfg.substep
        th0 = self._pose[2] + np.concatenate([[0.0], np.cumsum(wb * h)[:-1]])
        half = 0.5 * wb * h
        reach = vb * h * np.sinc(half / np.pi)
        path = np.empty((cfg.n_sub + 1, 3))
        path[0] = self._pose
        path[1:, 0] = self._pose[0] + np.cumsum(reach * np.cos(th0 + half))
        path[1:, 1] = self._pose[1] + np.cumsum(reach * np.sin(th0 + half))
        path[1:, 2] = th0 + 2 * half
        return path


@pytest.mark.parametrize("cfg", [
    VehicleConfig(),
    VehicleConfig(delay=0.07, trim=0.03, wheel_noise_std=0.02),
    VehicleConfig(delay=0.3, trim=-0.1, wheel_noise_std=0.01, period=0.1),  # delay > period
    VehicleConfig(speed_gain=1.0, turn_gain=1.0, lag_v=0.0, lag_omega=0.0, delay=0.05),
])
def test_defaults_reproduce_the_old_vehicle_bit_for_bit(cfg: VehicleConfig) -> None:
    rng = np.random.default_rng(3)
    cmds = rng.uniform([-0.4, -8.0], [0.4, 8.0], size=(60, 2))  # saturation and deadband hit
    cmds[20:30] = cmds[20]  # held commands: the delay line's constant-period fast path
    cmds[40:45] = 0.0
    new = Vehicle(cfg, (0.3, -0.2, 2.9), np.random.default_rng(7))
    old = _OldVehicle(cfg, (0.3, -0.2, 2.9), np.random.default_rng(7))
    for v, w in cmds:
        new.step(v, w)
        old.step(v, w)
        assert new.wheels == old.wheels
        assert np.array_equal(new.path, old.path)  # every sub-step pose, bit for bit


# ---------------------------------------------------------------- physical facts


def test_steady_state_is_gain_times_command() -> None:
    cfg = replace(DUCKIE, trim=0.0)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    v_cmd, w_cmd = 0.2, 1.0  # wheels 0.14 +- 0.0225 m/s: inside the limits
    for _ in range(40):  # 8 s: 30 time constants
        veh.step(v_cmd, w_cmd)
    assert veh.body_velocity == pytest.approx((0.7 * v_cmd, 0.45 * w_cmd), rel=1e-12)
    # the pose says the same: the last period turned wb T and travelled a chord of the circle
    dth = heading(veh) - veh.path[0, 2]
    assert dth == pytest.approx(0.45 * w_cmd * 0.2, rel=1e-12)
    chord = np.hypot(*(veh.path[-1, :2] - veh.path[0, :2]))
    radius = 0.7 * v_cmd / (0.45 * w_cmd)
    assert chord == pytest.approx(2 * radius * math.sin(dth / 2), rel=1e-9)


def _substep_speeds(veh: Vehicle, v: float, w: float, periods: int) -> tuple[np.ndarray, ...]:
    """Per-sub-step mean speed and turn rate from the sub-step poses, over `periods` periods."""
    xy, th = [], []
    for _ in range(periods):
        veh.step(v, w)
        xy.append(veh.path[1:, :2] - veh.path[:-1, :2])
        th.append(np.diff(veh.path[:, 2]))
    h = veh.config.substep
    return np.hypot(*np.concatenate(xy).T) / h, np.concatenate(th) / h


def test_step_response_reaches_1_minus_1_over_e_one_time_constant_after_the_delay() -> None:
    cfg = replace(DUCKIE, trim=0.0)
    h = cfg.substep
    for v, w, final, tau in ((0.2, 0.0, 0.14, cfg.lag_v), (0.2, 2.0, 0.9, cfg.lag_omega)):
        speed, turn = _substep_speeds(Vehicle(cfg, (0.0, 0.0, 0.0)), v, w, 10)
        y = speed if w == 0 else turn
        assert np.all(y[: cfg.n_delay] == 0)  # nothing before the delay
        assert np.all(np.diff(y[cfg.n_delay:]) > 0)  # a first-order rise, no overshoot
        # y rises monotonically, so the first sub-step whose mean passes 1 - 1/e of the final
        # value (k: from k h to (k + 1) h) ends after the crossing, the one before starts before
        k = int(np.argmax(y >= (1 - math.exp(-1)) * final))
        assert (k - 1) * h < cfg.delay + tau <= (k + 1) * h + 1e-12
        assert y[-1] == pytest.approx(final, rel=1e-3)


def test_step_response_value_at_a_period_boundary() -> None:
    cfg = VehicleConfig(speed_gain=0.7, turn_gain=0.45, delay=0.2, lag_v=0.2, lag_omega=0.4)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    veh.step(0.2, 1.0)  # wheels 0.14 +- 0.0225
    assert veh.body_velocity == (0.0, 0.0)  # still in the delay line
    veh.step(0.2, 1.0)  # 0.4 s: one lag_v and half a lag_omega after the delay
    vb, wb = veh.body_velocity
    assert vb == pytest.approx(0.14 * (1 - math.exp(-1)), rel=1e-12)
    assert wb == pytest.approx(0.45 * (1 - math.exp(-0.5)), rel=1e-12)


@pytest.mark.parametrize("v_cmd, w_cmd", [(0.2, 0.0), (0.25, 1.0), (0.2, -1.5)])
def test_trim_adds_a_turn_rate(v_cmd: float, w_cmd: float) -> None:
    # wheels r = (g_v v + g_w omega L/2)(1 + t), l = (g_v v - g_w omega L/2)(1 - t), so
    # omega_b = (r - l) / L = g_w omega + 2 t g_v v / L; the lag delays it by tau, exactly
    cfg, t_end = DUCKIE, 4.0
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    for _ in range(round(t_end / cfg.period)):
        veh.step(v_cmd, w_cmd)
    L, g_v, g_w, trim, tau = cfg.wheel_base, cfg.speed_gain, cfg.turn_gain, cfg.trim, cfg.lag_omega
    wb = g_w * w_cmd + 2 * trim * g_v * v_cmd / L
    t = t_end - cfg.delay
    assert heading(veh) == pytest.approx(wb * (t - tau * (1 - math.exp(-t / tau))), rel=1e-12)
    if w_cmd == 0:
        assert wb == pytest.approx(0.14)  # 2 x 0.05 x 0.7 x 0.2 / 0.1 rad/s


def test_lag_state_carries_across_periods_the_robot_coasts() -> None:
    cfg = VehicleConfig(speed_gain=0.7, lag_v=0.2, lag_omega=0.25, wheel_deadband=0.0)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    for _ in range(40):
        veh.step(0.2, 0.0)
    vb0 = veh.body_velocity[0]
    assert vb0 == pytest.approx(0.14, rel=1e-12)
    x0 = veh.pose[0]
    veh.step(0.0, 0.0)  # the wheels stop; the body does not
    assert veh.body_velocity[0] == pytest.approx(vb0 * math.exp(-0.2 / 0.2), rel=1e-12)
    for _ in range(39):
        veh.step(0.0, 0.0)
    # it coasts vb0 tau: the integral of vb0 exp(-t / tau)
    assert veh.pose[0] - x0 == pytest.approx(vb0 * 0.2 * (1 - math.exp(-8.0 / 0.2)), rel=1e-12)


def test_lag_state_carries_the_turn_rate_too() -> None:
    cfg = VehicleConfig(turn_gain=0.45, lag_omega=0.25, wheel_deadband=0.0)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    for _ in range(40):
        veh.step(0.0, 2.0)
    th0, wb0 = heading(veh), veh.body_velocity[1]
    assert wb0 == pytest.approx(0.9, rel=1e-12)
    for _ in range(40):
        veh.step(0.0, 0.0)
    assert heading(veh) - th0 == pytest.approx(wb0 * 0.25, rel=1e-9)  # coasts wb0 tau


def test_reset_zeroes_the_lag_state() -> None:
    veh = Vehicle(DUCKIE, (0.0, 0.0, 0.0))
    for _ in range(10):
        veh.step(0.2, 1.0)
    assert veh.body_velocity != (0.0, 0.0)
    veh.reset((1.0, 2.0, 0.5))
    assert veh.body_velocity == (0.0, 0.0)
    fresh = Vehicle(DUCKIE, (1.0, 2.0, 0.5))
    for c in [(0.2, 1.0), (0.1, -0.5), (0.0, 0.0)]:
        assert veh.step(*c) == fresh.step(*c)
        assert veh.body_velocity == fresh.body_velocity


def test_body_velocity_without_lags_is_the_wheels() -> None:
    veh = Vehicle(VehicleConfig(delay=0.05), (0.0, 0.0, 0.0))
    assert veh.body_velocity == (0.0, 0.0)
    veh.step(0.2, 1.0)  # wheels 0.25 and 0.15
    assert veh.body_velocity == pytest.approx((0.2, 1.0))
    veh.step(0.0, 0.0)  # the last sub-step has the new (zero) wheels
    assert veh.body_velocity == (0.0, 0.0)


def test_full_model_matches_fine_euler() -> None:
    cfg = DUCKIE
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    cmds = [(0.2, 1.5), (0.25, -1.0), (0.3, 0.0), (0.2, 1.8)]  # all inside the wheel limits
    for c in cmds:
        veh.step(*c)
    # independent integration: explicit Euler at 1e-5 s of delay, wheels, lags and unicycle
    L, g_v, g_w, trim = cfg.wheel_base, cfg.speed_gain, cfg.turn_gain, cfg.trim
    dt, x, y, th, vb, wb = 1e-5, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(round(0.8 / dt)):
        t = i * dt - cfg.delay
        v, w = (0.0, 0.0) if t < 0 else cmds[math.floor(t / 0.2 + 1e-9)]
        r = (g_v * v + g_w * w * L / 2) * (1 + trim)
        left = (g_v * v - g_w * w * L / 2) * (1 - trim)
        x, y, th = x + vb * math.cos(th) * dt, y + vb * math.sin(th) * dt, th + wb * dt
        vb += ((r + left) / 2 - vb) * dt / cfg.lag_v
        wb += ((r - left) / L - wb) * dt / cfg.lag_omega
    assert veh.pose == pytest.approx((x, y, th), abs=2e-5)
    assert veh.body_velocity == pytest.approx((vb, wb), abs=1e-4)


def test_one_lag_only() -> None:
    # a lag on the speed alone leaves the turn rate as the wheels make it
    cfg = VehicleConfig(lag_v=0.2, wheel_deadband=0.0)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    veh.step(0.1, 1.0)
    assert veh.body_velocity == pytest.approx((0.1 * (1 - math.exp(-1)), 1.0), rel=1e-12)
    assert heading(veh) == pytest.approx(0.2, rel=1e-12)


def test_tiny_and_huge_time_constants_are_safe() -> None:
    for lag, vb in ((1e-9, 0.14), (1e6, 0.0)):
        veh = Vehicle(VehicleConfig(speed_gain=0.7, lag_v=lag, lag_omega=lag), (0.0, 0.0, 0.0))
        for _ in range(3):
            veh.step(0.2, 0.0)
        assert np.all(np.isfinite(veh.path))
        assert veh.body_velocity[0] == pytest.approx(vb, abs=1e-6)


# ---------------------------------------------------------------- step_response_taps


def _simulated_taps(cfg: VehicleConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean body speed and turn rate per period after a unit command, from the poses."""
    out = []
    for v, w in ((1.0, 0.0), (0.0, 1.0)):
        veh = Vehicle(cfg, (0.0, 0.0, 0.0))
        taps = []
        for k in range(n):
            veh.step(v if k == 0 else 0.0, w if k == 0 else 0.0)
            moved = veh.pose[0] - veh.path[0, 0] if w == 0 else heading(veh) - veh.path[0, 2]
            taps.append(moved / cfg.period)
        out.append(np.array(taps))
    return out[0], out[1]


@pytest.mark.parametrize("cfg", [
    DUCKIE,
    VehicleConfig(speed_gain=0.7, turn_gain=0.45, delay=0.35, lag_v=0.05, lag_omega=0.6),
    VehicleConfig(delay=0.1),
    VehicleConfig(speed_gain=0.8, lag_v=0.3, substep=0.005, period=0.1),
    VehicleConfig(turn_gain=0.5, delay=0.03, lag_v=0.02, lag_omega=0.05, period=0.02),  # n_sub 2
    VehicleConfig(speed_gain=0.7, delay=0.02, lag_v=0.01, lag_omega=0.03, period=0.01),  # 1
])
def test_taps_match_a_simulation(cfg: VehicleConfig) -> None:
    cfg = replace(cfg, **LINEAR)
    h_v, h_w = step_response_taps(cfg, 8)
    s_v, s_w = _simulated_taps(cfg, 8)
    np.testing.assert_allclose(h_v, s_v, atol=1e-12)
    np.testing.assert_allclose(h_w, s_w, atol=1e-12)


def test_taps_known_values_and_sums() -> None:
    h_v, h_w = step_response_taps(VehicleConfig(speed_gain=0.7, turn_gain=0.45), 3)
    np.testing.assert_allclose(h_v, [0.7, 0.0, 0.0], atol=1e-15)  # no delay or lag: at once
    np.testing.assert_allclose(h_w, [0.45, 0.0, 0.0], atol=1e-15)
    h_v, _ = step_response_taps(VehicleConfig(delay=0.1), 3)  # half a period late
    np.testing.assert_allclose(h_v, [0.5, 0.5, 0.0], atol=1e-15)
    h_v, h_w = step_response_taps(DUCKIE, 400)
    assert h_v.sum() == pytest.approx(0.7, rel=1e-12)  # the lag spreads, never loses, the command
    assert h_w.sum() == pytest.approx(0.45, rel=1e-12)
    assert np.all(h_v >= 0) and h_v[0] < h_v[1]  # a 0.15 s delay: most of it comes a period late
    with pytest.raises(ValueError, match="n must be"):
        step_response_taps(DUCKIE, 0)


# ---------------------------------------------------------------- configuration


@pytest.mark.parametrize("field, value", [
    ("speed_gain", 0.0), ("speed_gain", -0.7), ("speed_gain", float("nan")),
    ("turn_gain", 0.0), ("turn_gain", float("inf")),
    ("lag_v", -0.1), ("lag_v", float("nan")), ("lag_omega", -1e-3), ("lag_omega", float("inf")),
])
def test_invalid_configs_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"VehicleConfig.{field} must"):
        VehicleConfig(**{field: value})


def test_from_dict_accepts_the_new_keys() -> None:
    data = {"speed_gain": 0.7, "turn_gain": 0.45, "lag_v": 0.2, "lag_omega": 0.25,
            "delay": 0.15, "trim": 0.05}
    assert VehicleConfig.from_dict(data) == DUCKIE
    with pytest.raises(ValueError, match="did you mean 'lag_v'"):
        VehicleConfig.from_dict({"lag_vv": 0.2})
