"""Per-frame effects against what each does physically; the lens model and the background."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from fepilot.rover.camera import CameraCalibration, CameraMount
from fepilot.sim.camera import Camera, Effects
from fepilot.sim.frame_effects import FrameDraw, FrameEffects, FrameRanges
from fepilot.sim.lens import CameraSpec, focal_for_fov, lens_covers_image
from fepilot.sim.track import Track

CAL = CameraCalibration.default()


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    tr = Track.loop()
    return Camera(effects=Effects.none()).render(tr, *tr.pose_at(0.4, 0.0, 0.0))


def _fx(**kw: object) -> FrameEffects:
    return FrameEffects(FrameRanges(**kw), CAL, horizon_row=130)  # type: ignore[arg-type]


def test_identity_changes_nothing(frame: np.ndarray) -> None:
    fe = _fx()
    assert fe.is_identity
    assert fe(frame, np.random.default_rng(0), (0.2, 1.0)) is frame


def test_exposure_and_white_balance_in_linear_light(frame: np.ndarray) -> None:
    fe = _fx()
    out = fe.apply(frame, FrameDraw(exposure_ev=1.0))
    # one stop doubles the linear light: a display value L becomes 255 (2 (L/255)^2.2)^(1/2.2)
    level = 60
    expect = 255 * min(2 * (level / 255) ** 2.2, 1.0) ** (1 / 2.2)
    lut = fe.lut(FrameDraw(exposure_ev=1.0))
    assert lut is not None and abs(int(lut[level, 0, 0]) - expect) <= 0.5
    assert out.mean() > frame.mean()
    warm = fe.apply(frame, FrameDraw(wb_jitter=0.1)).reshape(-1, 3).mean(axis=0)
    base = frame.reshape(-1, 3).mean(axis=0)
    assert warm[2] > base[2] and warm[0] < base[0]  # red up, blue down (BGR)
    assert fe.lut(FrameDraw()) is None


def test_glare_is_a_bright_blob_where_drawn(frame: np.ndarray) -> None:
    fe = _fx()
    g = (320.0, 380.0, 30.0, 40.0, 150.0, (1.0, 1.0, 1.0))
    out = fe.apply(frame, FrameDraw(glare=g))
    d = out.astype(int) - frame.astype(int)
    assert d.min() >= 0 and d[380, 320].min() >= 140  # saturating add, peak at the centre
    assert d[380, 320 + 120].max() <= 2 and d[380 - 170, 320].max() <= 2  # 4 sigma away
    assert not np.array_equal(frame, out)  # the input is left alone (inplace=False)


def test_motion_blur_follows_the_motion() -> None:
    # vertical stripes on the left half, horizontal stripes on the right half
    img = np.zeros((480, 640, 3), np.uint8)
    cols, rows = np.arange(320), np.arange(480)
    img[:, :320] = np.where((cols // 8) % 2 == 0, 200, 40).astype(np.uint8)[None, :, None]
    img[:, 320:] = np.where((rows // 8) % 2 == 0, 200, 40).astype(np.uint8)[:, None, None]
    fe = _fx()
    fd = FrameDraw(exposure_time=0.02)

    def energy(a: np.ndarray, axis: int, half: slice) -> float:
        return float((np.diff(a[300:470, half].astype(float), axis=axis) ** 2).mean())

    left, right = slice(10, 310), slice(330, 630)
    yaw = fe.apply(img, fd, (0.0, 2.0))  # 2 rad/s x 20 ms x 310 px = 12 px sideways
    assert energy(yaw, 1, left) < 0.3 * energy(img, 1, left)
    assert energy(yaw, 0, right) == pytest.approx(energy(img, 0, right))
    fwd = fe.apply(img, fd, (0.3, 0.0))  # forward: vertical, growing towards the bottom
    assert energy(fwd, 0, right) < 0.5 * energy(img, 0, right)
    assert energy(fwd, 1, left) == pytest.approx(energy(img, 1, left))
    assert np.array_equal(fwd[:130], img[:130])  # above the horizon nothing moves
    lengths = fe._px_per_m * 0.3 * 0.02
    assert lengths[130] < 0.5 < 5 < lengths[-1]  # sharp near the horizon, smeared near by
    assert fe.apply(img, fd, (0.0, 0.0)) is img


def test_noise_and_jpeg(frame: np.ndarray) -> None:
    fe = _fx(noise_sigma=(4.0, 4.0))
    d = fe.apply(frame, FrameDraw(noise_sigma=4.0)).astype(float) - frame
    assert abs(d[200:].std() - 4.0) < 0.3
    q = fe.apply(frame, FrameDraw(jpeg_quality=30))
    e = np.abs(q.astype(float) - frame)
    assert 0.3 < e.mean() < 8 and not np.array_equal(q, frame)


def test_draws_are_seeded() -> None:
    fe = _fx(gain=(0.5, 1.5), glare_prob=0.5, glare_strength=(50.0, 100.0),
             glare_size=(0.05, 0.1), jpeg_quality=(40.0, 90.0))
    a = [fe.draw(np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1] and fe.draw(np.random.default_rng(4)) != a[0]


# ---------------------------------------------------------------------------------- lens
def test_exact_inverse_of_strong_wide_angle_distortion() -> None:
    spec = CameraSpec(focal=190.0, distortion=(-0.28, 0.06, 0.002, -0.003, 0.0))
    assert lens_covers_image(spec)
    cal = spec.calibration()
    uu, vv = np.meshgrid(np.arange(0, 640, 7.0), np.arange(0, 480, 7.0))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    r = cal.rectify(uv, exact=True)
    n = np.column_stack([r, np.ones(len(r))]) @ np.linalg.inv(cal.K).T
    back, _ = cv2.projectPoints(n.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cal.K, cal.D)
    assert np.abs(back.reshape(-1, 2) - uv).max() < 1e-6
    # OpenCV's own iteration is far off there, and both agree on mild distortion
    assert np.abs(cal.rectify(uv) - r).max() > 5
    mild = CameraCalibration.default()
    assert np.abs(mild.rectify(uv) - mild.rectify(uv, exact=True)).max() < 1.0


def test_spec_matches_the_default_and_the_mount() -> None:
    assert CameraSpec().calibration() == CAL
    # with yaw and roll 0 a spec is CameraCalibration.from_mount
    spec = CameraSpec(320, 240, 200.0, 160.0, 120.0, (-0.1, 0.01, 0.0, 0.0, 0.0), 0.12, 15.0,
                      0.0, 0.0, 0.05)
    K = (200.0, 0.0, 160.0, 0.0, 200.0, 120.0, 0.0, 0.0, 1.0)
    ref = CameraCalibration.from_mount(K, 320, 240, CameraMount(0.12, 15.0, 0.05),
                                       (-0.1, 0.01, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(spec.calibration().H, ref.H, rtol=1e-12, atol=1e-15)
    # a yawed camera sees the point straight ahead of it on its principal column
    yawed = replace(spec, distortion=(0.0,) * 5, yaw_deg=10.0)
    ahead = 0.12 / np.tan(np.radians(15.0))
    a = np.radians(10.0)
    p = np.array([[0.05 + ahead * np.cos(a), ahead * np.sin(a)]])
    np.testing.assert_allclose(yawed.calibration().ground_to_image(p), [[160.0, 120.0]],
                               atol=1e-9)


def test_focal_for_fov_gives_the_field_of_view() -> None:
    for hfov in (70.0, 100.0, 120.0):
        dist = (-0.2, 0.04, 0.0, 0.0, 0.0)
        f = focal_for_fov(hfov, 640, dist)
        assert f is not None
        assert CameraSpec(focal=f, distortion=dist).hfov_deg() == pytest.approx(hfov, abs=1e-6)
    assert focal_for_fov(130.0, 640, (-0.32, 0.0, 0.0, 0.0, 0.0)) is None  # folds over first


# ---------------------------------------------------------------------------------- background
def test_background_panorama_turns_with_the_robot() -> None:
    tr = Track.loop()
    cam = Camera(effects=Effects.none())
    P = 1948
    pano = np.zeros((480, P, 3), np.uint8)
    pano[:, :, 1] = (np.arange(P) % 256).astype(np.uint8)[None, :]  # column index in green
    cam.set_background(pano)
    x, y, th = tr.start_pose()
    a = cam.render(tr, x, y, th)
    b = cam.render(tr, x, y, th + 0.1)
    shift = round(0.1 * P / (2 * np.pi))  # turning left moves the scene right in the image
    np.testing.assert_array_equal(b[10, shift:, 1], a[10, :-shift, 1])
    with pytest.raises(ValueError, match="background"):
        cam.set_background(np.zeros((100, 700, 3), np.uint8))
    cam.set_background(None)
    assert np.array_equal(cam.render(tr, x, y, th),
                          Camera(effects=Effects.none()).render(tr, x, y, th))
