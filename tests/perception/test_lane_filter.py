"""Votes and the histogram filter against independent geometry."""

import numpy as np

from fepilot.perception.detector import WHITE, YELLOW
from fepilot.perception.lane_filter import (
    GroundSegments,
    HistogramLaneFilter,
    LaneFilterConfig,
    LaneGeometry,
    votes,
)


def _segments_of_straight_lane(d: float, phi: float, g: LaneGeometry) -> GroundSegments:
    # independent: points of the four paint edges in the lane frame, moved into the robot frame
    W = g.lane_width
    edges = [(-0.5 * W, WHITE, False), (-0.5 * W - g.white_width, WHITE, True),
             (0.5 * W, YELLOW, True), (0.5 * W + g.yellow_width, YELLOW, False)]
    pts, col, left = [], [], []
    for y_e, c, pl in edges:
        for s in (0.15, 0.25, 0.35):
            a = np.array([[s, y_e - d], [s + 0.04, y_e - d]])  # relative to the robot, lane axes
            R = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
            pts.append(a @ R.T)
            col.append(c)
            left.append(pl)
    n = len(pts)
    return GroundSegments(np.array(pts), np.array(col), np.array(left), np.ones(n))


def test_straight_votes_are_exact() -> None:
    g = LaneGeometry()
    seg = _segments_of_straight_lane(0.03, 0.2, g)
    d, phi, w = votes(seg, g, LaneFilterConfig())
    k0 = list(g.curvatures).index(0.0)
    np.testing.assert_allclose(d[k0], 0.03, atol=1e-9)
    np.testing.assert_allclose(phi[k0], 0.2, atol=1e-9)
    assert (w[k0] > 0).all()


def test_filter_update_and_predict() -> None:
    g = LaneGeometry()
    f = HistogramLaneFilter(g)
    f.update(_segments_of_straight_lane(-0.04, -0.1, g))
    e = f.estimate()
    assert e.known and abs(e.d + 0.04) < 0.006 and abs(e.phi + 0.1) < 0.03
    # unicycle: at phi = -0.1, v = 0.2 for 0.5 s, d changes by v sin(phi) dt; phi by omega dt
    f.predict(0.5, 0.2, 0.4)
    e2 = f.estimate()
    assert abs(e2.d - (e.d + 0.2 * np.sin(e.phi) * 0.5)) < 0.01
    assert abs(e2.phi - (e.phi + 0.2)) < 0.05


def test_no_votes_becomes_unknown() -> None:
    f = HistogramLaneFilter(config=LaneFilterConfig(max_blind_steps=2))
    empty = GroundSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64), np.zeros(0, bool),
                           np.zeros(0))
    assert not f.estimate().known
    f.update(_segments_of_straight_lane(0.0, 0.0, LaneGeometry()))
    assert f.estimate().known
    for _ in range(3):
        f.predict(0.2, 0.1, 0.0)
        f.update(empty)
    assert not f.estimate().known
