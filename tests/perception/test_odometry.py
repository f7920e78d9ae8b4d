"""The floor-motion speed against the distance the camera really moved between frames."""

import cv2
import numpy as np
import pytest

from fepilot.perception.odometry import FloorOdometry, OdometryConfig
from fepilot.rover.camera import CameraCalibration, CameraMount
from fepilot.sim.camera import Camera
from fepilot.sim.track import Track

DT = 0.05  # 20 frames/s


def speeds(speed: float, s0: float, n: int = 40, seed: int = 0,
           config: OdometryConfig | None = None) -> np.ndarray:
    """Running speeds over ``n`` frames of a drive at ``speed`` from station ``s0`` (the
    camera's default lighting, blur and noise, randomized per frame)."""
    tr, cam = Track.loop(), Camera()
    rng = np.random.default_rng(seed)
    odo = FloorOdometry(cam.calibration, config)
    out = []
    for i in range(n):
        s = s0 + i * speed * DT
        img = cam.render(tr, *tr.pose_at(s, 0.02 * np.sin(3 * s), 0.1 * np.sin(5 * s)), rng)
        v = odo.update(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), DT)
        out.append(np.nan if v is None else v)
    return np.asarray(out)


@pytest.mark.parametrize("speed", [0.15, 0.3, 0.45])
@pytest.mark.parametrize("s0", [0.3, 2.0])  # a straight and into a curve
def test_speed_matches_the_distance_travelled(speed: float, s0: float) -> None:
    v = speeds(speed, s0)[10:]  # after the running average settled
    assert np.isfinite(v).all()
    assert abs(np.median(v) - speed) < 0.1 * speed + 0.01


def test_the_running_speed_filters_the_measurement_noise() -> None:
    # the same frames measured one by one (time constant 0: each accepted measurement as it
    # is) and through the default low-pass: a first-order filter of time constant tau at dt
    # keeps sqrt(a / (2 - a)) of white noise, a = 1 - exp(-dt / tau) (0.22 at 0.5 s, 20 fps)
    raw = speeds(0.3, 0.3, n=60, config=OdometryConfig(time_constant=0.0))[10:]
    run = speeds(0.3, 0.3, n=60)[10:]
    assert np.isfinite(raw).all() and np.isfinite(run).all()
    assert np.std(run) < 0.5 * np.std(raw)
    assert abs(np.median(run) - 0.3) < 0.1 * 0.3 + 0.01  # no bias from the filter


def test_a_still_camera_measures_no_speed() -> None:
    v = speeds(0.0, 0.5, n=20)
    assert np.nanmax(np.abs(v)) < 0.02


def test_a_featureless_floor_gives_no_measurement() -> None:
    odo = FloorOdometry(CameraCalibration.default())
    grey = np.full((480, 640), 128, np.uint8)
    assert odo.update(grey, DT) is None and odo.update(grey, DT) is None
    assert odo.peak < odo.config.min_peak


def test_a_camera_that_sees_no_floor_nearby_has_no_odometry() -> None:
    cal = CameraCalibration.from_fov(640, 480, 12.0, CameraMount(pitch_deg=0.5))
    odo = FloorOdometry(cal)
    assert not odo.available
    assert odo.update(np.zeros((480, 640), np.uint8), DT) is None


def test_bad_configuration_is_refused() -> None:
    for tau in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="time_constant"):
            OdometryConfig(time_constant=tau)
    with pytest.raises(ValueError, match="resolution"):
        OdometryConfig(resolution=float("nan"))
