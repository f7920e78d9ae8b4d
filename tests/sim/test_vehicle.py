"""The vehicle against closed-form unicycle motion and the wheel limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot.sim.vehicle import SensingNoise, Vehicle, VehicleConfig


def test_straight_motion_distance() -> None:
    v = Vehicle(VehicleConfig(), (0.0, 0.0, 0.3))
    for _ in range(5):
        v.step(0.2, 0.0)
    x, y, th = v.pose
    assert math.hypot(x, y) == pytest.approx(0.2 * 1.0, abs=1e-12)
    assert th == pytest.approx(0.3)
    assert v.path.shape == (21, 3)


def test_constant_turn_stays_on_the_circle() -> None:
    v_cmd, w_cmd = 0.15, 1.0  # wheels 0.2 and 0.1: inside the limits
    veh = Vehicle(VehicleConfig(), (0.0, 0.0, 0.0))
    pts = []
    for _ in range(25):
        veh.step(v_cmd, w_cmd)
        pts.append(veh.path)
    path = np.concatenate(pts)
    r = v_cmd / w_cmd  # centre (0, r) for a left turn from the origin heading +x
    np.testing.assert_allclose(np.hypot(path[:, 0], path[:, 1] - r), r, atol=1e-12)
    t = 25 * 0.2
    assert veh.pose[0] == pytest.approx(r * math.sin(w_cmd * t), abs=1e-12)


def test_wheel_saturation_changes_the_motion() -> None:
    veh = Vehicle(VehicleConfig(), (0.0, 0.0, 0.0))
    veh.step(0.3, 2.0)  # wheels 0.4 -> 0.3 (saturated) and 0.2
    assert veh.wheels == pytest.approx((0.3, 0.2))
    assert veh.pose[2] == pytest.approx((0.3 - 0.2) / 0.1 * 0.2)  # omega = 1 rad/s


def test_deadband_stops_slow_wheels() -> None:
    veh = Vehicle(VehicleConfig(), (1.0, 2.0, 0.5))
    veh.step(0.05, 0.0)  # both wheels below 0.07 m/s
    assert veh.pose == pytest.approx((1.0, 2.0, 0.5))
    veh.step(0.05, 1.0)  # right 0.1 turns, left 0.0 stays
    assert veh.wheels == pytest.approx((0.1, 0.0))


def test_delay_shifts_the_command() -> None:
    veh = Vehicle(VehicleConfig(delay=0.05), (0.0, 0.0, 0.0))
    veh.step(0.2, 0.0)
    assert veh.pose[0] == pytest.approx(0.2 * 0.15)  # moving only after 0.05 s
    veh.step(0.0, 0.0)
    assert veh.pose[0] == pytest.approx(0.2 * 0.2)  # the old command runs 0.05 s longer


def test_delayed_turn_matches_fine_euler() -> None:
    cfg = VehicleConfig(delay=0.07)
    veh = Vehicle(cfg, (0.0, 0.0, 0.0))
    cmds = [(0.2, 1.5), (0.15, -1.0), (0.25, 0.0)]  # all inside the wheel limits
    for c in cmds:
        veh.step(*c)
    # independent integration: explicit Euler at 1e-5 s of the delayed body velocities
    h, x, y, th = 1e-5, 0.0, 0.0, 0.0
    for i in range(round(0.6 / h)):
        t = i * h - 0.07
        k = math.floor(t / 0.2 + 1e-9)
        v, w = (0.0, 0.0) if t < 0 else cmds[k]
        x, y, th = x + v * math.cos(th) * h, y + v * math.sin(th) * h, th + w * h
    assert veh.pose == pytest.approx((x, y, th), abs=2e-5)


def test_noise_is_seeded() -> None:
    def run(seed: int) -> tuple[float, float, float]:
        veh = Vehicle(VehicleConfig(wheel_noise_std=0.02), (0, 0, 0), np.random.default_rng(seed))
        for _ in range(10):
            veh.step(0.2, 0.3)
        return veh.pose

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_sensing_noise_statistics() -> None:
    noise = SensingNoise(d_std=0.01, phi_std=0.05, d_bias=0.002)
    rng = np.random.default_rng(0)
    m = np.array([noise.apply(0.0, 0.0, rng) for _ in range(4000)])
    assert m[:, 0].mean() == pytest.approx(0.002, abs=0.001)
    assert m[:, 0].std() == pytest.approx(0.01, rel=0.05)
    assert m[:, 1].std() == pytest.approx(0.05, rel=0.05)
    assert noise.apply(0.01, 0.0, None) == (pytest.approx(0.012), 0.0)


def test_bad_input() -> None:
    veh = Vehicle(VehicleConfig(), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        veh.step(float("nan"), 0.0)
    with pytest.raises(ValueError, match="wheel_bse"):
        VehicleConfig.from_dict({"wheel_bse": 0.1})
    with pytest.raises(ValueError, match="multiple"):
        VehicleConfig(delay=0.015)
    with pytest.raises(ValueError, match="rng"):
        Vehicle(VehicleConfig(wheel_noise_std=0.1), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="d_std"):
        SensingNoise(d_std=-1.0)
