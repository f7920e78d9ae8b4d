"""The rendered onboard view agrees with the pinhole projection of the track's markings."""

import numpy as np
import pytest

from fepilot.sim.camera import Camera, Effects
from fepilot.sim.track import Track


@pytest.fixture(scope="module")
def cam() -> Camera:
    return Camera(effects=Effects.none())


def test_shape_dtype_and_horizon(cam: Camera) -> None:
    tr = Track.straight(3.0)
    img = cam.render(tr, 0.3, 0.0, 0.0)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    # the top rows see the wall (above the horizon): the configured gradient start colour
    assert np.abs(img[0].astype(int) - np.array(cam.appearance.wall_top)).max() <= 2


def test_marking_pixels_have_paint_colours(cam: Camera) -> None:
    tr = Track.straight(3.0)
    g = tr.geometry
    x0 = 0.3
    img = cam.render(tr, x0, 0.0, 0.0)
    # independent: ground points in the middle of the paint, through the calibration's projection
    y_yellow = -g.lane_offset  # road centre line, left of the right-lane centre
    y_white = -(0.5 * g.lane_width + 0.5 * g.white_width)
    ahead = 0.30 + 0.05  # the yellow dash [0.6, 0.7] m of the road lies 0.35 m ahead of x0=0.3
    pts = np.array([[ahead, y_yellow], [ahead, y_white], [ahead, 0.0]])
    uv = np.rint(cam.calibration.ground_to_image(pts)).astype(int)
    yellow, white, road = (img[v, u].astype(int) for u, v in uv)
    assert np.abs(yellow - np.array(cam.appearance.yellow)).max() < 25
    assert np.abs(white - np.array(cam.appearance.white)).max() < 25
    assert road.max() < 80


def test_rotation_moves_the_view(cam: Camera) -> None:
    tr = Track.loop()
    x, y, th = tr.start_pose()
    a, b = cam.render(tr, x, y, th), cam.render(tr, x, y, th + 0.3)
    assert np.mean(np.abs(a.astype(int) - b.astype(int))) > 5


def test_effects_are_seeded_and_bounded() -> None:
    tr = Track.loop()
    cam = Camera()
    x, y, th = tr.start_pose()
    a = cam.render(tr, x, y, th, np.random.default_rng(3))
    b = cam.render(tr, x, y, th, np.random.default_rng(3))
    c = cam.render(tr, x, y, th, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="finite"):
        Camera(effects=Effects.none()).render(Track.straight(1.0), float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown Effects key 'glare'"):
        Effects.from_dict({"glare": 1})


def test_half_resolution_near_rows_match_full_resolution() -> None:
    # the near rows (a texel covers >= 2 x 2 pixels there) from the half-resolution grid agree
    # with the full-resolution render except inside the anti-aliased paint edges; far rows
    # are the same render
    from fepilot.sim.camera import Appearance

    tr = Track.loop()
    half = Camera(effects=Effects.none())
    full = Camera(appearance=Appearance(half_res_near=False), effects=Effects.none())
    split = half._r0 + half._rs
    assert 0.2 * 480 < 480 - split < 0.5 * 480  # a real share of the image is near rows
    for s in (0.3, 1.1, 2.5):
        x, y, th = tr.pose_at(s, 0.02, 0.2)
        a = full.render(tr, x, y, th).astype(int)
        b = half.render(tr, x, y, th).astype(int)
        np.testing.assert_array_equal(a[:split], b[:split])
        diff = np.abs(a - b)[split:]
        assert diff.mean() < 0.5 and np.mean(diff > 8) < 0.01 and diff.max() < 60


def test_noise_has_the_drawn_sigma() -> None:
    tr = Track.loop()
    clean = Camera(effects=Effects.none())
    noisy = Camera(effects=Effects((1.0, 1.0), 0.0, (0.0, 0.0), (0.0, 0.0), (4.0, 4.0)))
    x, y, th = tr.pose_at(0.3, 0.0, 0.0)
    d = (noisy.render(tr, x, y, th, np.random.default_rng(0)).astype(float)
         - clean.render(tr, x, y, th).astype(float))[200:]  # floor, away from clipping
    assert abs(d.std() - 4.0) < 0.2 and abs(d.mean()) < 0.1


def test_exact_paint_has_the_geometry_width_and_the_default_is_wider() -> None:
    # the white line's painted coverage across a texture column, against its geometric width
    from fepilot.sim.camera import Appearance

    tr = Track.straight(3.0)
    g = tr.geometry
    widths = {}
    for exact in (True, False):
        cam = Camera(appearance=Appearance(exact_paint=exact), effects=Effects.none())
        tex = cam.texture(tr)
        res = cam.appearance.texture_res
        col = int((1.5 - tex.x0) / res)
        grey = tex.image[:, col].astype(float).mean(axis=1)
        y = tex.y1 - (np.arange(len(grey)) + 0.5) * res
        road, white = np.median(grey[np.abs(y) < 0.05]), np.mean(cam.appearance.white)
        band = (y > -g.lane_width / 2 - g.white_width - 0.02) & (y < -g.lane_width / 2 + 0.02)
        widths[exact] = float(np.clip((grey[band] - road) / (white - road), 0, 1).sum() * res)
    assert widths[True] == pytest.approx(g.white_width, abs=0.0006)
    assert widths[False] - g.white_width == pytest.approx(0.0028, abs=0.0008)
