"""Several robots: footprint overlap against point sampling, the fleet's motion against the
single-robot vehicle, collisions, and the time-of-flight sensor against geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot.sim.fleet import ROBOT_LENGTH, ROBOT_WIDTH, Fleet, overlapping
from fepilot.sim.tof import TofConfig, TofSensor
from fepilot.sim.track import Track
from fepilot.sim.vehicle import Vehicle, VehicleConfig


def _inside(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = pts[:, 0] - pose[0], pts[:, 1] - pose[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return (np.abs(lx) <= ROBOT_LENGTH / 2) & (np.abs(ly) <= ROBOT_WIDTH / 2)


def _sampled_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Overlap by sampling a's rectangle densely and testing b's containment (independent)."""
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 61), np.linspace(-0.5, 0.5, 61))
    lx, ly = u.ravel() * ROBOT_LENGTH, v.ravel() * ROBOT_WIDTH
    c, s = math.cos(a[2]), math.sin(a[2])
    pts = np.stack([a[0] + c * lx - s * ly, a[1] + s * lx + c * ly], -1)
    return bool(np.any(_inside(b, pts)))


def test_overlap_matches_point_sampling() -> None:
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        a = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        b = np.array([*rng.uniform(-0.25, 0.25, 2), rng.uniform(-np.pi, np.pi)])
        want = _sampled_overlap(a, b) or _sampled_overlap(b, a)
        # skip near-tangent cases the sampling cannot resolve
        nudge = np.array([0.004, 0.0, 0.0])
        shrink = (_sampled_overlap(a, b + nudge) == want
                  and _sampled_overlap(a, b - nudge) == want)
        if not shrink:
            continue
        got = overlapping(np.stack([a, b]))
        assert got[0, 1] == got[1, 0] == want, (a, b)
        checked += 1
    assert checked > 300


def test_one_robot_moves_as_the_single_vehicle() -> None:
    track = Track.loop()
    cfg = VehicleConfig(speed_gain=0.8, turn_gain=1.2, trim=0.02)
    start = track.pose_at(0.5)
    fleet, car = Fleet(np.array([start]), [cfg]), Vehicle(cfg, start)
    for v, w in ((0.2, 0.0), (0.15, 1.0), (0.1, -2.0), (0.0, 0.0)):
        fleet.step(np.array([[v, w]]))
        car.step(v, w)
        np.testing.assert_allclose(fleet.poses[0], car.pose, atol=1e-9)


def test_a_robot_that_drives_into_another_stops_at_contact() -> None:
    track = Track.straight(5.0)
    fleet = Fleet(np.array([track.pose_at(1.0), track.pose_at(1.4)]), [VehicleConfig()] * 2,
                  n_check=8)
    for _ in range(20):
        fleet.step(np.array([[0.2, 0.0], [0.0, 0.0]]))
    assert [(c.i, c.j) for c in fleet.collisions] == [(0, 1)]
    assert fleet.stopped.all()
    centres = abs(fleet.poses[1, 0] - fleet.poses[0, 0])
    assert ROBOT_LENGTH - 0.2 * 0.2 / 8 - 1e-9 <= centres <= ROBOT_LENGTH  # within a check step
    with pytest.raises(ValueError, match="finite"):
        fleet.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))


def test_time_of_flight_reads_the_robot_ahead() -> None:
    track = Track.straight(6.0)
    tof = TofSensor()
    ahead = np.array([track.pose_at(1.0), track.pose_at(1.5)])
    assert tof.true_ranges(ahead)[0] == pytest.approx(0.5 - ROBOT_LENGTH)  # bumper to bumper
    assert math.isinf(tof.true_ranges(ahead)[1])  # nothing ahead of the front robot
    half = math.tan(0.5 * tof.config.fov)
    # a robot beside the cone: its whole side beyond the cone's edge (0.5 m out at its far end)
    off = track.pose_at(1.5, d=half * 0.5 + ROBOT_WIDTH / 2 + 0.02)
    assert math.isinf(tof.true_ranges(np.array([ahead[0], off]))[0])
    far = np.array([track.pose_at(1.0), track.pose_at(1.0 + ROBOT_LENGTH + 1.3)])
    assert math.isinf(tof.measure(far)[0])  # beyond the 1.2 m range: out of range
    rng = np.random.default_rng(1)
    reads = np.array([tof.measure(ahead, rng)[0] for _ in range(2000)])
    true = 0.5 - ROBOT_LENGTH
    assert abs(reads.mean() - true) < 0.002
    assert reads.std() == pytest.approx(tof.config.noise_rel * true, rel=0.1)
    close = np.array([track.pose_at(1.0), track.pose_at(1.0 + ROBOT_LENGTH + 0.01)])
    assert tof.measure(close, rng)[0] >= tof.config.min_range
    with pytest.raises(ValueError):
        TofConfig(fov=0.0)


def test_the_camera_draws_the_robot_ahead_where_it_projects() -> None:
    """A robot 0.6 m ahead changes exactly the pixels inside its projected box; one behind
    the camera changes nothing. The camera pose recovered from K and the homography maps
    ground points where ground_to_image does."""
    from fepilot.sim.camera import Camera, Effects

    track = Track.straight(6.0)
    cam = Camera(effects=Effects.none())
    me = track.pose_at(1.0)
    ahead, behind = track.pose_at(1.6), track.pose_at(0.5)
    plain = cam.render(track, *me)
    seen = cam.render(track, *me, others=np.array([ahead]))
    changed = np.any(seen != plain, axis=2)
    L, W, H = cam.ROBOT_BOX
    rel = 0.6  # ahead, centred
    corners = np.array([[rel + a * L / 2, b * W / 2, z] for a in (-1, 1) for b in (-1, 1)
                        for z in (0.0, H)])
    uv, depth = cam.calibration.project(corners)
    assert np.all(depth > 0)
    u0, v0 = np.floor(uv.min(axis=0)) - 2
    u1, v1 = np.ceil(uv.max(axis=0)) + 2
    rows, cols = np.nonzero(changed)
    assert rows.size > 500  # the box covers a good patch of the image
    assert cols.min() >= u0 and cols.max() <= u1 and rows.min() >= v0 and rows.max() <= v1
    assert np.array_equal(cam.render(track, *me, others=np.array([behind])), plain)
    ground = np.array([[0.5, 0.0], [0.8, -0.1]])
    proj, _ = cam.calibration.project(np.column_stack([ground, np.zeros(2)]))
    np.testing.assert_allclose(proj, cam.calibration.ground_to_image(ground), atol=1e-6)
