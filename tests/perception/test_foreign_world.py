"""The held-out renderer (tests/perception/foreign) checked against independent facts."""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from fepilot.cli import main
from fepilot.rover.camera import CameraCalibration
from tests.perception.foreign import MAPS, ROBOT, RoadSpec, World, make_config
from tests.perception.foreign.effects import Photometry
from tests.perception.foreign.lens import CameraModel, Lens, Mount, calibrate
from tests.perception.foreign.render import Renderer
from tests.perception.foreign.scenario import CHOICES, FAMILIES
from tests.perception.foreign.texture import RADIANCE_SCALE, Shadow
from tests.perception.foreign.video import (
    TRUTH_COLUMNS,
    Scene,
    build_scene,
    drive,
    write_calibration,
    write_video,
)

T = 0.585


@pytest.fixture(scope="module")
def scene() -> Scene:
    """A nominal world with clean paint, a coarser texture and a small room (fast to build)."""
    cfg = make_config(0, "none")
    cfg = replace(cfg, look=replace(cfg.look, wear=0.0, gaps=0.0, clutter=0, edge_rag=0.0),
                  texel=0.003, wall_radius=1.5)
    return build_scene(cfg)


# ---------------------------------------------------------------------- world geometry
@pytest.mark.parametrize("name", sorted(MAPS))
def test_routes_close_and_lane_lengths_follow_the_tiles(name: str) -> None:
    w = World(name)
    c = w.road.lane_offset
    n_s = w.route.count("S")
    n_l, n_r = w.route.count("L"), w.route.count("R")
    quarter = 0.5 * math.pi
    # counter-clockwise: left turns on the outer radius, right turns on the inner one
    ccw = n_s * T + quarter * (n_l * (T / 2 + c) + n_r * (T / 2 - c))
    cw = n_s * T + quarter * (n_l * (T / 2 - c) + n_r * (T / 2 + c))
    assert w.lane_length("ccw") == pytest.approx(ccw)
    assert w.lane_length("cw") == pytest.approx(cw)
    assert n_l - n_r == 4  # a simple loop driven counter-clockwise turns once


def test_ascii_map_of_the_3x4_loop() -> None:
    assert World("loop3x4").ascii() == "L--L\n|..|\nL--L"


def test_lane_pose_of_hand_placed_poses() -> None:
    w = World("loop3x4")
    c = w.road.lane_offset
    # bottom row, heading east: right lane centre at y = T/2 - c
    lp = w.lane_pose(0.9, T / 2 - c + 0.03, 0.1, "ccw")
    assert (lp.d, lp.phi, lp.curvature, lp.segment) == (pytest.approx(0.03), pytest.approx(0.1),
                                                        0.0, "straight")
    assert lp.to_boundary == pytest.approx(2 * T - 0.9)
    # the same spot driven clockwise (heading west): it lies in the other lane, on the left
    lp = w.lane_pose(0.9, T / 2 - c + 0.03, math.pi + 0.1, "cw")
    assert lp.d == pytest.approx(2 * c - 0.03) and lp.phi == pytest.approx(0.1)
    # bottom-right corner tile (0, 3), a left turn about its corner (3T, T)
    R = T / 2 + c
    a = math.radians(30)
    r = R - 0.02  # 2 cm towards the corner: left of the lane centre
    x, y = 3 * T + r * math.sin(a), T - r * math.cos(a)
    lp = w.lane_pose(x, y, a - 0.05, "ccw")
    assert lp.segment == "curve_left" and lp.curvature == pytest.approx(1 / R)
    assert lp.d == pytest.approx(0.02) and lp.phi == pytest.approx(-0.05)
    assert lp.to_boundary == pytest.approx(R * math.radians(60))
    # clockwise, the same tile is a right turn on the inner radius
    lp = w.lane_pose(3 * T + (T / 2 - c) * math.sin(a), T - (T / 2 - c) * math.cos(a),
                     a + math.pi, "cw")
    assert lp.segment == "curve_right" and lp.curvature == pytest.approx(-1 / (T / 2 - c))
    assert abs(lp.d) < 1e-12 and abs(lp.phi) < 1e-12


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_lane_pose_inverts_pose_at(direction: str) -> None:
    w = World("sbend4x5", RoadSpec(lane_width=0.205, white_width=0.05, yellow_width=0.03))
    rng = np.random.default_rng(1)
    L = w.lane_length(direction)
    for s in rng.uniform(0, L, 200):
        d, phi = rng.uniform(-0.06, 0.06), rng.uniform(-0.4, 0.4)
        lp = w.lane_pose(*w.pose_at(s, d, phi, direction), direction)
        assert lp.d == pytest.approx(d, abs=1e-9)
        assert lp.phi == pytest.approx(phi, abs=1e-9)
        assert lp.s == pytest.approx(s, abs=1e-6)


def test_route_validation() -> None:
    with pytest.raises(ValueError, match="does not close"):
        World("SSL")
    with pytest.raises(ValueError, match="do not fit"):
        RoadSpec(lane_width=0.26)


def test_drive_weaves_within_bounds_with_a_continuous_heading() -> None:
    w = World("loop3x4")
    for k, direction in enumerate(("ccw", "cw")):
        dr = drive(w, direction, 30.0, 20.0, np.random.default_rng(k))
        assert 0.035 < np.abs(dr.d).max() < 0.06
        assert 0.15 < np.abs(dr.phi).max() < 0.4
        assert np.all((dr.v >= 0.2 - 1e-9) & (dr.v <= 0.3 + 1e-9))
        theta = np.array([w.pose_at(s, d, p, direction)[2]
                          for s, d, p in zip(dr.s, dr.d, dr.phi, strict=True)])
        jump = np.abs((np.diff(theta) + math.pi) % (2 * math.pi) - math.pi)
        assert jump.max() < 3.0 / 20  # |omega| < 3 rad/s: no heading steps at tile joints


# ---------------------------------------------------------------------- paint
def _texel(scene: Scene, x: float, y: float) -> np.ndarray:
    g = scene.renderer.ground
    u, v = g.to_texel(x, y)
    return g.levels[0][round(float(v)), round(float(u))].astype(float) / RADIANCE_SCALE


def test_paint_is_where_the_map_says(scene: Scene) -> None:
    w, rs = scene.world, scene.world.road
    t = w.tiles[0]  # (0, 1), a straight heading east: centre line at y = T/2
    x_dash = t.cell[1] * T + rs.dash_phase + 0.5 * rs.dash_on
    x_gap = x_dash + 0.5 * (rs.dash_on + rs.dash_off)
    yellow, gap = _texel(scene, x_dash, T / 2), _texel(scene, x_gap, T / 2)
    white_r, white_l = _texel(scene, x_dash, T / 2 - rs.white_centre), _texel(
        scene, x_dash, T / 2 + rs.white_centre)
    lane = _texel(scene, x_dash, T / 2 - rs.lane_offset)
    b, g, r = yellow
    assert r > 3 * b and g > 2 * b and g > 5 * lane.mean()  # yellow: red and green, no blue
    assert gap.mean() < 2 * lane.mean()
    for white in (white_r, white_l):  # both white lines, also the other lane's
        assert white.min() > 6 * lane.mean() and white.max() < 1.4 * white.min()
    # curve tile (0, 3): inner white line ends in a quarter disc/thick arc at the corner
    corner = np.array([3 * T, T])
    inner = rs.tile / 2 - rs.white_centre  # radius of the inner white line's middle
    p = corner + inner / math.sqrt(2) * np.array([1.0, -1.0])
    assert _texel(scene, *p).min() > 6 * lane.mean()
    # grass in the middle of the loop, floor far outside
    mid = _texel(scene, 2 * T, 1.5 * T)
    assert mid[1] > 1.3 * mid[0] and mid[1] > 1.3 * mid[2]


# ---------------------------------------------------------------------- camera and renderer
def test_renderer_looks_up_the_floor_point_of_each_pixel(scene: Scene) -> None:
    """Probe texture: channels hold the world X and Y of each texel; a rendered pixel must hold
    the world point its ray meets (lens + mount + pose), at every pyramid level."""
    g = scene.renderer.ground
    H, W = g.levels[0].shape[:2]
    q = 16  # codes per texel, so that rounding to integers stays far below a texel
    assert max(H, W) * q < 65536
    probe = np.zeros((H, W, 3), np.uint16)
    probe[..., 0] = (q * np.arange(W)).astype(np.uint16)[None, :]
    probe[..., 1] = (q * np.arange(H)).astype(np.uint16)[:, None]
    saved = g.levels
    g.levels = [probe]
    for _ in range(len(saved) - 1):
        g.levels.append(cv2.pyrDown(g.levels[-1]))
    try:
        cam = scene.camera
        r = Renderer(cam, g, scene.renderer.panorama, ss=1)
        x, y, th = scene.world.pose_at(0.7, 0.02, 0.15, "ccw")
        img = r.render(x, y, th).astype(np.float64) / q
        lens = cam.lens
        uu, vv = np.meshgrid(np.arange(0, lens.width, 7.0), np.arange(0, lens.height, 7.0))
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        gp, ok = cam.pixel_to_ground(uv)
        reach = np.hypot(*(gp - cam.mount.centre[:2]).T)
        ok &= reach < 1.2
        c, s = math.cos(th), math.sin(th)
        X = x + c * gp[:, 0] - s * gp[:, 1]
        Y = y + s * gp[:, 0] + c * gp[:, 1]
        col, row = g.to_texel(X, Y)
        px = img[uv[:, 1].astype(int), uv[:, 0].astype(int)]
        err = np.hypot(px[:, 0] - col, px[:, 1] - row)[ok] * g.res  # m on the floor
        near = (reach[ok] < 0.6)
        assert ok.sum() > 1500
        assert np.median(err[near]) < 0.0002 and err[near].max() < 0.001
        assert err.max() < 0.005  # coarse levels blur, but stay centred
    finally:
        g.levels = saved


def test_lens_round_trip_and_field_of_view() -> None:
    for lens in (Lens(), Lens(hfov_deg=120, beta=1.0, t1=0.002, t2=-0.001, cx_off=9),
                 Lens(320, 240, 70, 0.0, aspect=1.01)):
        uv = np.array([[3.0, 5.0], [lens.width / 2, lens.height - 1.0], [lens.width - 2, 9.0]])
        back, ok = lens.project(lens.rays(uv))
        assert ok.all() and np.abs(back - uv).max() < 1e-6
        edge = lens.rays(np.array([[lens.cx + lens.width / 2, lens.cy]]))[0]
        if lens.t1 == lens.t2 == 0:
            assert math.degrees(math.atan2(edge[0], edge[2])) == pytest.approx(
                lens.hfov_deg / 2, abs=0.01)


def test_mount_pitch_and_height() -> None:
    cam = CameraModel(Lens(), Mount(height=0.1, pitch_deg=20.0, x=0.07))
    # the principal point's ray meets the floor h / tan(pitch) ahead of the camera
    g, ok = cam.pixel_to_ground(np.array([[cam.lens.cx, cam.lens.cy]]))
    assert ok[0] and g[0, 0] == pytest.approx(0.07 + 0.1 / math.tan(math.radians(20)))
    assert g[0, 1] == pytest.approx(0.0, abs=1e-12)
    uv, ok = cam.ground_to_pixel(np.array([[0.3, 0.05]]))  # left of the robot: left in the image
    assert ok[0] and uv[0, 0] < cam.lens.cx


def test_calibration_files_are_read_by_fepilot(scene: Scene, tmp_path: Path) -> None:
    root = write_calibration(scene, tmp_path)
    assert (root / "camera_intrinsic" / f"{ROBOT}.yaml").is_file()
    cal = CameraCalibration.load(root, ROBOT)
    mine = scene.calibration
    assert (cal.width, cal.height) == (mine.width, mine.height)
    assert np.allclose(cal.K, mine.K) and np.allclose(cal.D, mine.D[: len(cal.D)])
    assert np.allclose(cal.H, mine.H)
    text = (root / "camera_intrinsic" / f"{ROBOT}.yaml").read_text()
    assert "distortion_model: plumb_bob" in text and "projection_matrix" in text
    # floor points -> pixels by the true camera -> floor by fepilot's reading of the files
    cam = scene.camera
    g = np.array([(x, y) for x in np.linspace(0.15, 0.6, 10) for y in np.linspace(-0.2, 0.2, 9)])
    uv, ok = cam.ground_to_pixel(g)
    back, valid = cal.image_to_ground(uv[ok])
    assert valid.all()
    err = np.hypot(*(back - g[ok]).T)
    dist = np.hypot(*(g[ok] - cam.mount.centre[:2]).T)
    assert np.all(err < 0.01 + 0.02 * dist ** 2)  # a real calibration is this good, not exact
    # and the other way: fepilot's projection of a floor point lands on the rendered pixel
    px = cal.ground_to_image(g[ok])
    assert np.median(np.hypot(*(px - uv[ok]).T)) < 1.0
    near = dist < 0.45
    assert np.hypot(*(px - uv[ok]).T)[near].max() < 2.5


def test_calibration_error_moves_the_homography() -> None:
    cam = CameraModel(Lens(), Mount())
    a = calibrate(cam, np.random.default_rng(0))
    b = calibrate(replace(cam, mount=replace(cam.mount, pitch_deg=cam.mount.pitch_deg + 1.0)),
                  np.random.default_rng(0))
    uv, _ = cam.ground_to_pixel(np.array([[0.4, 0.0]]))
    assert a.image_to_ground(uv)[0, 0] == pytest.approx(0.4, abs=0.004)
    assert abs(b.image_to_ground(uv)[0, 0] - 0.4) > 0.015  # 1 deg of pitch: 2 cm at 0.4 m


def test_rendered_frame_shows_the_lines_where_the_camera_sees_them(scene: Scene) -> None:
    w, rs, cam = scene.world, scene.world.road, scene.camera
    x, y, th = w.pose_at(0.4, 0.0, 0.0, "ccw")  # straight, centred, facing along the lane
    img = scene.renderer.render(x, y, th).astype(float) / RADIANCE_SCALE
    c = rs.lane_offset
    for fwd in (0.2, 0.3, 0.45):  # robot-frame x
        (u_w, v_w), (u_y, v_y), (u_m, v_m) = cam.ground_to_pixel(np.array(
            [[fwd, -(rs.white_centre - c)], [fwd, c], [fwd, 0.0]]))[0]
        white = img[round(v_w), round(u_w)]
        yel = img[round(v_y), round(u_y)]
        mat = img[round(v_m), round(u_m)]
        assert white.min() > 5 * mat.mean()
        assert yel[2] > 3 * yel[0] or yel.max() < 2 * mat.mean()  # yellow, or a dash gap


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_curve_paint_is_seen_where_the_geometry_puts_it(scene: Scene, direction: str) -> None:
    """Floor points of a curve's white lines and yellow dashes, from the tile geometry, show
    white and yellow in frames from before and inside the curve (outer lane ccw, inner cw)."""
    w, rs, cam = scene.world, scene.world.road, scene.camera
    tiles = w.direction_tiles(direction)
    k = next(i for i, t in enumerate(tiles) if t.turn != 0)
    t = tiles[k]
    s0 = sum(p.length for p in w.lane_pieces(direction)[:k])
    m, _, _ = t.frame(T)
    corner = t.corner(T)
    e0 = (m - corner) / (T / 2)  # entry radius direction
    period = rs.dash_on + rs.dash_off
    seen = {"white": 0, "yellow": 0}
    for ds in (-0.12, 0.05):
        x, y, th = w.pose_at(s0 + ds, 0.01, 0.05, direction)
        img = scene.renderer.render(x, y, th).astype(float) / RADIANCE_SCALE
        mat = img[-5, cam.lens.width // 2].mean()  # the lane right in front of the robot
        c, s = math.cos(th), math.sin(th)
        for a in np.linspace(0.02, 0.5 * math.pi - 0.02, 120):
            a_route = a if direction == "ccw" else 0.5 * math.pi - a  # dashes follow the route
            u = np.mod(a_route * T / 2 - rs.dash_phase, period)
            ang = t.turn * a
            radial = np.array([e0[0] * math.cos(ang) - e0[1] * math.sin(ang),
                               e0[0] * math.sin(ang) + e0[1] * math.cos(ang)])
            # both white lines: the inner one is a thick arc about the corner
            for kind, r in (("white", T / 2 + rs.white_centre), ("white", T / 2 - rs.white_centre),
                            ("yellow", T / 2)):
                if kind == "yellow" and not (0.2 * rs.dash_on < u < 0.8 * rs.dash_on):
                    continue
                P = corner + r * radial
                rel = np.array([c * (P[0] - x) + s * (P[1] - y), -s * (P[0] - x) + c * (P[1] - y)])
                if np.hypot(*(rel - cam.mount.centre[:2])) > 0.6:
                    continue
                uv, ok = cam.ground_to_pixel(rel[None])
                if not ok[0]:
                    continue
                px = img[round(uv[0, 1]), round(uv[0, 0])]
                if kind == "white":
                    assert px.min() > 5 * mat, (ds, a, px)
                else:
                    assert px[2] > 3 * px[0] and px[1] > 3 * mat, (ds, a, px)
                seen[kind] += 1
    assert seen["white"] >= 5 and seen["yellow"] >= 5, seen


# ---------------------------------------------------------------------- configurations, video
def test_families_vary_only_their_part() -> None:
    none = make_config(5, "none")
    assert none == replace(make_config(6, "none"), seed=5)
    for fam in FAMILIES:
        cfg = make_config(5, fam)
        assert cfg == make_config(5, fam)  # deterministic
        assert cfg != none
    geo, cam = make_config(5, "geometry"), make_config(5, "camera")
    assert geo.lens == none.lens and geo.look == none.look and geo.road != none.road
    assert cam.road == none.road and cam.photo == none.photo and cam.lens != none.lens
    allc = make_config(5, "all")
    assert allc.road == geo.road and allc.lens == cam.lens  # each family's own stream
    with pytest.raises(ValueError, match="family"):
        make_config(0, "weather")
    assert set(FAMILIES) < set(CHOICES)


def test_video_and_truth_files(scene: Scene, tmp_path: Path) -> None:
    small = replace(scene.config, photo=Photometry(jpeg_quality=60))
    sc = replace(scene, config=small)
    video, truth = write_video(sc, "cw", tmp_path, duration=0.5, fps=20.0)
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(20.0)
    rows = list(csv.DictReader(truth.open()))
    assert len(frames) == len(rows) == 10 and tuple(rows[0]) == TRUTH_COLUMNS
    assert frames[0].shape == (scene.camera.lens.height, scene.camera.lens.width, 3)
    for r in rows:  # the truth file's pose is the lane pose of the written world pose
        lp = scene.world.lane_pose(float(r["x"]), float(r["y"]), float(r["theta"]), "cw")
        assert float(r["d"]) == pytest.approx(lp.d, abs=2e-5)
        assert abs(float(r["d"])) < 0.07 and abs(float(r["phi"])) < 0.45
    f = frames[5].astype(float)
    assert 20 < f[-100:].mean() < 200 and f.std() > 15  # exposed, with contrast


def test_fepilot_perceive_reads_the_files(scene: Scene, tmp_path: Path) -> None:
    """The files are what ``fepilot perceive --video V --calibration DIR`` takes (no accuracy
    claim here: that is the evaluation's job)."""
    video, _ = write_video(scene, "ccw", tmp_path, duration=0.5, fps=20.0)
    cal = write_calibration(scene, tmp_path)
    out = tmp_path / "est.csv"
    argv = ["perceive", "--video", str(video), "--calibration", str(cal), "--robot", ROBOT,
            "--out", str(out)]
    assert main(argv) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 10 and all(math.isfinite(float(r["d"])) for r in rows)


def test_effects_keep_the_image_plausible(scene: Scene) -> None:
    img = scene.renderer.render(*scene.world.pose_at(1.0, 0.0, 0.0, "ccw"))
    steady = replace(scene, config=replace(scene.config, photo=Photometry(exposure_wobble=0.0)))
    a, b, c = (steady.imaging(np.random.default_rng(k)).apply(img, (0, 0, 0), 0.25, 0.0, 0.0)
               for k in (0, 0, 1))
    assert a.dtype == np.uint8 and np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.5 < np.abs(a.astype(float) - c).mean() < 12  # noise, not a different picture
    assert abs(a.astype(float).mean() - c.astype(float).mean()) < 1.0


def test_shadows_and_auto_exposure(scene: Scene) -> None:
    for box in (False, True):
        sh = Shadow(1.0, 2.0, 0.3, 0.1, 0.5, 0.6, 0.04, box)
        f = sh.factor(np.array([1.0, 1.0 + 0.3 * math.cos(0.5), 3.0], np.float32),
                      np.array([2.0, 2.0 + 0.3 * math.sin(0.5), 2.0], np.float32))
        assert f[0] == pytest.approx(0.4) and f[1] == pytest.approx(0.7, abs=0.01)
        assert f[2] == 1.0  # inside, on the edge (half the penumbra), far away
    img = scene.renderer.render(*scene.world.pose_at(1.0, 0.0, 0.0, "ccw"))
    photo = Photometry(auto_exposure=1.0, exposure_wobble=0.0, read_noise=0.0, shot_noise=0.0,
                       glare=0.0)
    ae = replace(scene, config=replace(scene.config, photo=photo))
    bright = ae.imaging(np.random.default_rng(0)).apply(img, (0, 0, 0), 0.0, 0.0, 0.0)
    dark = ae.imaging(np.random.default_rng(0)).apply(img // 4, (0, 0, 0), 0.0, 0.0, 0.0)
    assert abs(float(bright.mean()) - float(dark.mean())) < 3  # full auto-exposure: compensated
