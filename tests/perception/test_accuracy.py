"""Accuracy of the vision pipeline against the simulator's ground truth, around the lap."""

import cv2
import numpy as np
import pytest

from fepilot.perception.estimator import LanePoseEstimator
from fepilot.sim.camera import Camera
from fepilot.sim.track import Track, wrap_angle

N_FRAMES = 1000


@pytest.fixture(scope="module")
def errors() -> np.ndarray:
    """Drive 1000 frames (20 fps, 0.2 m/s, weaving in d and phi) with random lighting."""
    cv2.setNumThreads(1)
    tr = Track.loop()
    cam = Camera()  # default Effects: gain 0.6..1.4, colour cast, offset, blur, noise
    est = LanePoseEstimator(cam.calibration)
    rng = np.random.default_rng(0)
    dt, v = 0.05, 0.2
    prev = None
    out = []
    for i in range(N_FRAMES):
        s = v * dt * i
        d, phi = 0.04 * np.sin(2 * np.pi * s / 1.7), 0.25 * np.sin(2 * np.pi * s / 1.1 + 1.0)
        x, y, th = tr.pose_at(s, d, phi)
        truth = tr.lane_pose(x, y, th)
        img = cam.render(tr, x, y, th, rng)
        if prev is None:
            e = est.process(img)
        else:  # the command that moved the robot between the two frames (odometry)
            vv = float(np.hypot(x - prev[0], y - prev[1]) / dt)
            ww = float(wrap_angle(th - prev[2])) / dt
            e = est.process(img, dt, vv, ww)
        prev = (x, y, th)
        out.append((e.d - truth.d, float(wrap_angle(e.phi - truth.phi)),
                    truth.segment == "curve", e.known))
    return np.array(out, dtype=float)


@pytest.mark.slow
def test_covers_straights_and_curves(errors: np.ndarray) -> None:
    assert 0.2 < errors[:, 2].mean() < 0.8
    assert errors[:, 3].mean() > 0.98  # known almost always


@pytest.mark.slow
def test_median_and_p95_lateral(errors: np.ndarray) -> None:
    ad = np.abs(errors[:, 0])
    assert np.median(ad) <= 0.01
    assert np.percentile(ad, 95) <= 0.03


@pytest.mark.slow
def test_median_heading(errors: np.ndarray) -> None:
    assert np.median(np.abs(errors[:, 1])) <= 0.05


@pytest.mark.slow
def test_p95_heading(errors: np.ndarray) -> None:
    assert np.percentile(np.abs(errors[:, 1]), 95) <= 0.15
