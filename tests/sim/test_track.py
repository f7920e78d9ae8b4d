"""Track geometry against independent computations (closed forms, finite differences)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot.sim.track import Track, TrackGeometry

G = TrackGeometry()


@pytest.fixture(params=["loop", "loop-cw", "straight"])
def track(request: pytest.FixtureRequest) -> Track:
    if request.param == "straight":
        return Track.straight(5.0)
    return Track.loop(clockwise=request.param == "loop-cw")


def test_loop_outer_size_is_the_papers() -> None:
    xmin, ymin, xmax, ymax = Track.loop().bounds()
    assert xmax - xmin == pytest.approx(2.42, abs=1e-12)
    assert ymax - ymin == pytest.approx(1.83, abs=1e-12)
    assert (xmin, ymin) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_lane_centre_length_matches_closed_form() -> None:
    t = Track.loop()
    r_lane = G.corner_radius - G.lane_offset  # right lane outside the corners (ccw)
    lx = 2.42 - 2 * (G.half_road + G.corner_radius)
    ly = 1.83 - 2 * (G.half_road + G.corner_radius)
    expected = 2 * (lx + ly) + 2 * math.pi * r_lane
    s = np.linspace(0.0, t.length, 20001)
    xy, _ = t.centre_point(s, G.lane_offset)
    measured = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))  # polyline length
    assert measured == pytest.approx(expected, rel=1e-6)


def test_round_trip_lane_pose(track: Track) -> None:
    rng = np.random.default_rng(0)
    s = rng.uniform(0.05, track.length - 0.05, 500)
    d = rng.uniform(-0.1, 0.1, 500)
    phi = rng.uniform(-1.0, 1.0, 500)
    poses = np.array([track.pose_at(si, di, pi) for si, di, pi in zip(s, d, phi, strict=True)])
    lp = track.lane_pose(poses[:, 0], poses[:, 1], poses[:, 2])
    np.testing.assert_allclose(lp.d, d, atol=1e-12)
    np.testing.assert_allclose(lp.phi, phi, atol=1e-12)
    np.testing.assert_allclose(lp.s, s, atol=1e-12)


def test_scalar_and_array_paths_agree(track: Track) -> None:
    rng = np.random.default_rng(1)
    b = track.bounds()
    x = rng.uniform(b[0] - 0.2, b[2] + 0.2, 400)
    y = rng.uniform(b[1] - 0.2, b[3] + 0.2, 400)
    th = rng.uniform(-4, 4, 400)
    arr = track.lane_pose(x, y, th)
    for i in range(400):
        one = track.lane_pose(float(x[i]), float(y[i]), float(th[i]))
        assert isinstance(one.d, float) and isinstance(one.segment, str)
        assert one.d == pytest.approx(arr.d[i], abs=1e-12)
        assert one.phi == pytest.approx(arr.phi[i], abs=1e-12)
        assert one.segment == arr.segment[i] and one.index == arr.index[i]


def test_signs_follow_duckietown() -> None:
    t = Track.straight(3.0)
    left = t.lane_pose(1.0, 0.03, 0.2)  # shifted to +y = left of +x, turned counter-clockwise
    assert left.d == pytest.approx(0.03) and left.phi == pytest.approx(0.2)
    assert t.lane_pose(1.0, -0.03, -0.2).d == pytest.approx(-0.03)


def test_curvature_matches_finite_differences() -> None:
    for cw in (False, True):
        t = Track.loop(clockwise=cw)
        s = np.linspace(0, t.length, 4001)[:-1]
        xy, h = t.centre_point(s, G.lane_offset)
        lp = t.lane_pose(xy[:, 0], xy[:, 1], h)
        # curvature of the lane line = d(heading)/d(arc length) along that line
        arc = np.hypot(*np.diff(xy, axis=0).T)
        dh = np.diff(np.unwrap(h))
        numeric = dh / arc
        inner = (lp.segment[:-1] == lp.segment[1:]) & (lp.index[:-1] == lp.index[1:])
        np.testing.assert_allclose(lp.curvature[:-1][inner], numeric[inner], rtol=1e-5, atol=1e-9)
        r = G.corner_radius + (G.lane_offset if cw else -G.lane_offset)
        k_curve = lp.curvature[lp.segment == "curve"]
        np.testing.assert_allclose(np.abs(k_curve), 1.0 / r, rtol=1e-12)
        assert np.all(np.sign(k_curve) == (-1 if cw else 1))


def test_lane_pose_keeps_array_shape() -> None:
    t = Track.loop()
    lp = t.lane_pose(np.full((3, 4), 1.0), np.full((3, 4), 0.15), np.zeros((3, 4)))
    assert lp.d.shape == lp.phi.shape == lp.segment.shape == (3, 4)


def test_markings_are_convex_ccw_and_placed(track: Track) -> None:
    marks = track.markings()
    assert {m.color for m in marks} == {"white", "yellow"}
    for m in marks:
        p = m.polygon
        e1 = np.roll(p, -1, axis=0) - p
        e2 = np.roll(e1, -1, axis=0)
        cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        assert np.all(cross > 0), "every marking polygon is convex and counter-clockwise"
        c = p.mean(axis=0)
        d = track.lane_pose(float(c[0]), float(c[1]), 0.0).d
        e = d + G.lane_offset  # lateral offset of the centroid from the road centre
        if m.color == "yellow":
            assert abs(e) < 1e-3
        else:
            band = 0.5 * G.yellow_width + G.lane_width + 0.5 * G.white_width
            assert abs(abs(e) - band) < 2e-3


def _area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_marking_areas_match_widths_and_dashes() -> None:
    t = Track.loop()
    marks = t.markings()
    white = sum(_area(m.polygon) for m in marks if m.color == "white")
    yellow = sum(_area(m.polygon) for m in marks if m.color == "yellow")
    # Each white line covers width x its own length (a band between two parallel curves).
    inner = 0.5 * G.yellow_width + G.lane_width
    band_len = sum(t.length + 2 * math.pi * sgn * (inner + 0.5 * G.white_width) * -1
                   for sgn in (-1, 1))
    assert white == pytest.approx(G.white_width * band_len, rel=2e-3)
    n_dash = math.floor(t.length / 0.2)
    dash_len = n_dash * 0.1 + min(0.1, t.length - n_dash * 0.2)
    assert yellow == pytest.approx(G.yellow_width * dash_len, rel=2e-3)


def test_geometry_validation() -> None:
    with pytest.raises(ValueError, match="lane_widht"):
        TrackGeometry.from_dict({"lane_widht": 0.2})
    with pytest.raises(ValueError, match="lane_width"):
        TrackGeometry(lane_width=-1.0)
    with pytest.raises(ValueError, match="corner_radius"):
        TrackGeometry(corner_radius=0.1)
    with pytest.raises(ValueError):
        Track.straight(0.0)
