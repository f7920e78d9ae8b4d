"""Randomized worlds: ranges, presets, determinism, and what the rendered image shows."""

from __future__ import annotations

import math
from dataclasses import fields, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from fepilot.rover.camera import CameraCalibration
from fepilot.sim.camera import Appearance, Camera, Effects
from fepilot.sim.randomize import (
    FAMILIES,
    HELD_OUT,
    HELD_OUT_SEEDS,
    NOMINAL,
    TRAIN,
    Randomization,
    World,
    draw_world,
)
from fepilot.sim.track import Track, TrackGeometry

#: geometry and camera only: no texture to build, so a world takes a fraction of a second
FAST = TRAIN.only("geometry", "camera")


def _within(v: float, r: tuple[float, float], tol: float = 1e-9) -> bool:
    return r[0] - tol <= v <= r[1] + tol


# ---------------------------------------------------------------------------------- presets
def test_held_out_contains_train_and_is_wider_in_every_family() -> None:
    assert HELD_OUT.contains(TRAIN) and not TRAIN.contains(HELD_OUT)
    for fam in FAMILIES:
        wider = [f.name for f in fields(Randomization)
                 if Randomization.family_of(f.name) == fam
                 and getattr(HELD_OUT, f.name) != getattr(TRAIN, f.name)]
        assert wider, fam


def test_only_keeps_one_family_and_nominal_is_the_default_simulator() -> None:
    cam = TRAIN.only("camera")
    assert not cam.is_nominal("camera")
    assert all(cam.is_nominal(f) for f in FAMILIES if f != "camera")
    assert TRAIN.only(*FAMILIES) == TRAIN and TRAIN.only() == NOMINAL
    with pytest.raises(ValueError, match="unknown randomization family 'colour'"):
        TRAIN.only("colour")


def test_unknown_key_and_bad_ranges_are_rejected() -> None:
    with pytest.raises(ValueError, match="unknown Randomization key 'lane_widht'"):
        Randomization.from_dict({"lane_widht": [0.2, 0.22]})
    with pytest.raises(ValueError, match="lane_width must be a"):
        Randomization.from_dict({"lane_width": [0.24, 0.2]})
    with pytest.raises(ValueError, match=r"pitch_deg must lie in"):
        Randomization.from_dict({"pitch_deg": [10.0, 95.0]})
    with pytest.raises(ValueError, match="surroundings"):
        Randomization.from_dict({"surroundings": ["lava"]})
    with pytest.raises(ValueError, match="clockwise_prob"):
        Randomization.from_dict({"clockwise_prob": 1.5})
    with pytest.raises(ValueError, match="unknown Randomization preset"):
        Randomization.from_dict({"preset": "test"})


def test_toml_round_trip_presets_and_only(tmp_path: Path) -> None:
    for r in (TRAIN, HELD_OUT, NOMINAL):
        assert Randomization.from_toml(r.to_toml()) == r
    p = tmp_path / "r.toml"
    p.write_text('preset = "held_out"\nonly = ["camera"]\npitch_deg = [12.0, 14.0]\n')
    r = Randomization.load(p)
    assert r.pitch_deg == (12.0, 14.0) and r.cam_height == HELD_OUT.cam_height
    assert r.is_nominal("geometry") and r.lane_width == NOMINAL.lane_width
    p.write_text("pitch = [1, 2]\n")
    with pytest.raises(ValueError, match=r"r\.toml: unknown Randomization key 'pitch'"):
        Randomization.load(p)


# ---------------------------------------------------------------------------------- drawing
def test_drawn_worlds_respect_the_ranges() -> None:
    for seed in range(12):
        w = draw_world(np.random.default_rng(seed), FAST)
        g, p, s, rep = w.geometry, w.paint, w.spec, w.reported_spec
        for name in ("lane_width", "white_width", "yellow_width", "dash_on", "dash_off"):
            assert _within(getattr(g, name), getattr(FAST, name)), name
        # the corner radius is drawn, or raised just enough for the road to fit its corners
        fit = 0.5 * g.yellow_width + g.lane_width + max(
            g.white_width, p.other_lane_offset + (p.other_white_width or g.white_width)) + 0.015
        assert (_within(g.corner_radius, FAST.corner_radius)
                or g.corner_radius == pytest.approx(fit))
        assert _within(p.yellow_offset, FAST.yellow_offset)
        assert _within(p.other_lane_offset, FAST.other_lane_offset)
        assert _within(p.dash_phase, FAST.dash_phase)
        assert (s.width, s.height) in FAST.frame_sizes
        assert _within(s.cam_height, FAST.cam_height) and _within(s.pitch_deg, FAST.pitch_deg)
        assert _within(s.yaw_deg, FAST.yaw_deg) and _within(s.roll_deg, FAST.roll_deg)
        # the field of view is that of the lens centred on the image
        assert _within(replace(s, cx=0.5 * s.width).hfov_deg(), FAST.hfov_deg, tol=1e-6)
        assert FAST.k1[0] <= s.distortion[0] <= 0.0 and 0.0 <= s.distortion[1] <= FAST.k2[1]
        assert _within(rep.cam_height - s.cam_height, FAST.height_error)
        assert _within(rep.pitch_deg - s.pitch_deg, FAST.pitch_error_deg)
        assert _within(rep.focal / s.focal - 1.0, FAST.focal_error)
        assert _within(rep.yaw_deg - s.yaw_deg, FAST.yaw_error_deg)
        assert _within(rep.distortion[0] - s.distortion[0], FAST.k1_error)
        assert w.calibration == s.calibration() and w.reported == rep.calibration()
        assert w.look is None and w.effects.is_identity


def test_textures_and_lighting_respect_the_ranges() -> None:
    r = replace(TRAIN.only("texture", "lighting"), frame_sizes=((320, 240),))
    for seed in (0, 1):
        w = draw_world(np.random.default_rng(seed), r)
        look = w.look
        assert look is not None
        assert look.surroundings in r.surroundings and look.background in r.backgrounds
        lo = r.road_grey[0] * (1 + r.road_tint[0])
        hi = r.road_grey[1] * (1 + r.road_tint[1])
        assert all(lo - 1e-9 <= c <= hi + 1e-9 for c in look.road)
        hsv = cv2.cvtColor(np.uint8([[np.clip(np.rint(look.yellow), 0, 255)]]),
                           cv2.COLOR_BGR2HSV)[0, 0]
        assert r.yellow_hue[0] - 1 <= hsv[0] <= r.yellow_hue[1] + 1
        assert _within(look.white[1], r.white_grey)
        assert _within(look.wear_fade, r.wear_fade) and _within(look.wear_gaps, r.wear_gaps)
        assert _within(look.blobs, r.blobs) and _within(look.panels, r.panels)
        assert _within(w.appearance.max_range, r.max_range)
        assert _within(w.appearance.road_margin, r.road_margin)
        for value, name in zip(w.room, ("room_ev", "room_temp", "room_tint"), strict=True):
            assert _within(value, getattr(r, name))
        rng = np.random.default_rng(seed)
        draws = [w.effects.draw(rng) for _ in range(300)]
        for name in ("exposure_ev", "wb_jitter", "gain", "bias", "blur_sigma", "noise_sigma",
                     "exposure_time"):
            assert all(_within(getattr(d, name), getattr(r, name)) for d in draws), name
        assert all(_within(c, r.cast) for d in draws for c in d.cast)
        assert all(_within(d.jpeg_quality, r.jpeg_quality, tol=0.5) for d in draws)
        glare = np.mean([d.glare is not None for d in draws])
        assert abs(glare - r.glare_prob) < 0.1


def test_same_seed_same_world_and_families_draw_independently() -> None:
    r = replace(TRAIN, frame_sizes=((320, 240),))
    a, b = (draw_world(np.random.default_rng(7), r) for _ in range(2))
    c = draw_world(np.random.default_rng(8), r)
    assert a.to_dict() == b.to_dict() and a.to_dict() != c.to_dict()
    x, y, th = a.track.pose_at(1.0, 0.01, 0.1)
    fa = a.render(x, y, th, np.random.default_rng(1), motion=(0.2, 0.5))
    fb = b.render(x, y, th, np.random.default_rng(1), motion=(0.2, 0.5))
    assert np.array_equal(fa, fb)
    only_cam = draw_world(np.random.default_rng(7), r.only("camera"))
    assert only_cam.spec == a.spec and only_cam.reported_spec == a.reported_spec
    assert only_cam.geometry == TrackGeometry() and only_cam.look is None


def test_nominal_world_renders_as_the_default_camera() -> None:
    # the simulator's default camera, track and look; only the paint is rasterized exactly
    w = draw_world(np.random.default_rng(3), NOMINAL)
    tr = Track.loop()
    exact = Camera(appearance=Appearance(exact_paint=True), effects=Effects.none())
    legacy = Camera(effects=Effects.none())
    assert w.calibration == CameraCalibration.default() == w.reported
    for s in (0.3, 2.0, 4.5):
        x, y, th = tr.pose_at(s, 0.02, 0.1)
        img = w.render(x, y, th, np.random.default_rng(0), (0.2, 1.0))
        assert np.array_equal(img, exact.render(tr, x, y, th))
        diff = np.abs(img.astype(int) - legacy.render(tr, x, y, th).astype(int)).max(axis=2)
        assert np.mean(diff > 0) < 0.05  # paint edges only


def test_held_out_seeds_draw_valid_held_out_worlds() -> None:
    r = HELD_OUT.only("geometry", "camera")
    for seed in HELD_OUT_SEEDS[:3]:
        w = draw_world(np.random.default_rng(seed), r)
        x, y, th = w.track.start_pose()
        img = w.render(x, y, th)
        assert img.shape == (w.calibration.height, w.calibration.width, 3)


# ---------------------------------------------------------------------------------- geometry
def _profile(w: World, station: float, ahead: float) -> tuple[np.ndarray, np.ndarray]:
    """Grey level and 'is yellow' along a lateral line on the floor ``ahead`` m in front of a
    robot on the right-lane centre line at ``station``, sampled every 0.5 mm through the
    true calibration's ground_to_image (y from -0.45 to 0.45 m in the robot frame)."""
    x, y, th = w.track.pose_at(station, 0.0, 0.0)
    img = w.render(x, y, th)
    ys = np.arange(-0.45, 0.45, 0.0005)
    uv = w.calibration.ground_to_image(np.column_stack([np.full_like(ys, ahead), ys]))
    H, W = img.shape[:2]
    ok = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    m1, m2 = uv[:, 0].astype(np.float32).reshape(1, -1), uv[:, 1].astype(np.float32).reshape(1, -1)
    px = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)[0].astype(float)  # (N, 3) BGR
    grey = np.where(ok, px.mean(axis=1), np.nan)
    yellow = ok & (px[:, 2] - px[:, 0] > 80)
    return ys, np.column_stack([grey, yellow])


def _runs(mask: np.ndarray, ys: np.ndarray) -> list[tuple[float, float]]:
    """(first, last) y of each run of True in mask, half a sample widened on each side."""
    out = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        out.append((ys[a] - 0.00025, ys[b - 1] + 0.00025))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5, 6, 7])
def test_drawn_line_widths_appear_at_their_ground_positions(seed: int) -> None:
    # geometry and camera randomized, the default (high-contrast) paint, no lighting or
    # effects: the paint's edges seen through the true calibration lie where the world's
    # geometry and paint put them, to a texel (2 mm) plus a pixel
    w = draw_world(np.random.default_rng(seed), FAST)
    g, p = w.geometry, w.paint
    cal = w.calibration
    # the nearest lateral line on the floor on which y = -0.2 .. 0.2 m is in view
    for ahead in np.arange(0.2, 0.8, 0.01):
        uv = cal.ground_to_image(np.array([[ahead, -0.2], [ahead, 0.2]]))
        if np.all((uv >= 2) & (uv <= [cal.width - 3, cal.height - 3])):
            break
    period = g.dash_on + g.dash_off
    # a station whose point `ahead` lies mid-dash on the first (straight) piece
    first = p.dash_phase * period + 0.5 * g.dash_on
    station = first + math.ceil((0.3 + ahead - first) / period) * period - ahead
    assert station + ahead < w.track.L[0] - 0.05
    ys, prof = _profile(w, station, ahead)
    grey, yellow = prof[:, 0], prof[:, 1] > 0
    road = np.nanmedian(grey[np.abs(ys) < 0.03])
    white = (grey > 0.5 * (road + 228)) & ~yellow
    inner = 0.5 * g.lane_width  # robot on the lane centre: its lane's edges at y = +-inner
    uv = cal.ground_to_image(np.array([[ahead, 0.0], [ahead, 0.01]]))
    px = 0.01 / float(np.hypot(*(uv[1] - uv[0])))  # floor size of a pixel there, m
    tol = 0.001 + 0.5 * px
    runs = _runs(white, ys)
    lo, hi = [r for r in runs if r[1] < 0][-1]  # the right white line
    assert hi == pytest.approx(-inner, abs=tol)
    assert hi - lo == pytest.approx(g.white_width, abs=2 * tol)
    (ylo, yhi), = _runs(yellow, ys)
    assert ylo == pytest.approx(inner + p.yellow_offset, abs=tol)
    assert yhi - ylo == pytest.approx(g.yellow_width, abs=2 * tol)
    l0 = inner + g.yellow_width + g.lane_width + p.other_lane_offset
    l1 = l0 + (p.other_white_width or g.white_width)
    if not np.isnan(grey[(ys > l0 - 0.01) & (ys < l1 + 0.01)]).any():  # the left line in view
        (a, b), = [r for r in runs if r[0] > yhi]
        assert a == pytest.approx(l0, abs=tol) and b == pytest.approx(l1, abs=tol)


def test_inner_corners_carry_a_white_quarter_disc() -> None:
    # 1 cm from each corner's centre towards its arc: white with discs, road without
    r = replace(FAST, inner_disc_prob=1.0)
    for disc in (True, False):
        w = draw_world(np.random.default_rng(0), r if disc else replace(r, inner_disc_prob=0.0))
        tex = w.camera.texture(w.mat)
        res = w.appearance.texture_res
        for i in range(len(w.track.L)):
            c = w.track.arc_centre(i)
            if c is None:
                continue
            mid, _ = w.track.centre_point(w.track.s0[i] + 0.5 * w.track.L[i])
            p = np.asarray(c) + 0.01 * (mid - c) / np.hypot(*(mid - c))
            col, row = int((p[0] - tex.x0) / res), int((tex.y1 - p[1]) / res)
            value = tex.image[row, col]
            assert value.min() > 200 if disc else value.max() < 100


def test_calibrations_round_trip_through_duckietown_files(tmp_path: Path) -> None:
    w = draw_world(np.random.default_rng(4), FAST)
    for cal, robot in ((w.reported, "robot1"), (w.calibration, "truth")):
        cal.to_duckietown(tmp_path, robot)
        assert CameraCalibration.load(tmp_path, robot) == cal
    with pytest.raises(ValueError, match="plain file name"):
        w.reported.to_duckietown(tmp_path, "../x")


def test_the_other_direction_keeps_the_mat() -> None:
    w = draw_world(np.random.default_rng(2), replace(FAST, clockwise_prob=0.0))
    cw = w.track_for(True)
    assert cw is w.track_for(True) and w.track_for(False) is w.track
    # the same centre line, traversed the other way
    xy, _ = cw.centre_point(np.linspace(0, cw.length, 50))
    lp = w.track.lane_pose(xy[:, 0], xy[:, 1], np.zeros(50))
    np.testing.assert_allclose(lp.d, -w.geometry.lane_offset, atol=1e-9)


def test_road_band_is_the_union_of_its_pieces() -> None:
    # a wide margin: the straights' bands overlap inside the corners; the road stays whole
    from fepilot.sim.camera import paint_mask

    w = draw_world(np.random.default_rng(0), FAST)
    polys = w.mat.road_polygons(0.3)
    res = 0.01
    xmin, ymin, xmax, ymax = w.mat.bounds()
    W, H = int((xmax - xmin + 1) / res), int((ymax - ymin + 1) / res)
    mask = paint_mask(polys, xmin - 0.5, ymax + 0.5, W, H, res, exact=True)
    for i in range(len(w.track.L)):
        c = w.track.arc_centre(i)
        if c is None:
            continue
        # 5 cm beyond the corner's centre, away from the road: inside both straights' bands
        mid, _ = w.track.centre_point(w.track.s0[i] + 0.5 * w.track.L[i])
        p = np.asarray(c) - 0.05 * (mid - c) / np.hypot(*(mid - c))
        assert mask[int((ymax + 0.5 - p[1]) / res), int((p[0] - xmin + 0.5) / res)] == 255


def test_world_as_an_environment_camera() -> None:
    from fepilot.sim.env import LaneFollowingEnv

    w = draw_world(np.random.default_rng(1), TRAIN.only("lighting", "effects"))
    cam = w.as_camera()
    assert cam.calibration is w.reported
    env = LaneFollowingEnv(track=w.track, camera=cam, max_steps=3)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (480, 640, 3)
    x, y, th = w.track.pose_at(0.5)
    rng = np.random.default_rng(2)
    assert np.array_equal(cam.render(w.track, x, y, th, rng),
                          w.render(x, y, th, np.random.default_rng(2)))
