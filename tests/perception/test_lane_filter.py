"""Votes and the histogram filter against independent geometry."""

import numpy as np
import pytest

from fepilot.perception.detector import WHITE, YELLOW
from fepilot.perception.lane_filter import (
    GroundSegments,
    HistogramLaneFilter,
    LaneFilterConfig,
    LaneGeometry,
    votes,
)
from fepilot.perception.road_shape import RoadShapes
from fepilot.perception.votes import SegmentFrame, shape_votes
from fepilot.sim.track import Track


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


def _edge_segments(tr: Track, x: float, y: float, th: float, s0: float) -> GroundSegments:
    # independent: short chords of the four paint edges, from the track's own geometry
    g = tr.geometry
    yw, W, ww = g.yellow_width, g.lane_width, g.white_width
    edges = [(-(yw / 2 + W), WHITE, False), (-(yw / 2 + W + ww), WHITE, True),
             (-yw / 2, YELLOW, True), (yw / 2, YELLOW, False)]
    R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    pts, col, left = [], [], []
    for e, c, pl in edges:
        for s in np.arange(s0 + 0.12, s0 + 0.55, 0.04):
            a, _ = tr.centre_point(np.array([s, s + 0.004]), e)  # chord sagitta < 0.01 mm
            pts.append((a - np.array([x, y])) @ R.T)
            col.append(c)
            left.append(pl)
    return GroundSegments(np.array(pts), np.array(col), np.array(left), np.ones(len(pts)))


def test_change_point_votes_refer_to_the_piece_under_the_robot() -> None:
    tr = Track.loop()
    joint = float(tr.s0[1])  # straight -> left curve of the right (outer) lane
    k_lane = float(tr.lane_pose(*tr.pose_at(joint + 0.1)).curvature)
    g = LaneGeometry()
    for ahead in (0.1, 0.24):
        x, y, th = tr.pose_at(joint - ahead, 0.02, 0.1)
        truth = tr.lane_pose(x, y, th)
        sf = SegmentFrame.build(_edge_segments(tr, x, y, th, truth.s), g, 1.0, 1.5)
        hyp = (np.array([0.0, 0.0, k_lane]), np.array([0.0, k_lane, k_lane]),
               np.array([np.inf, ahead, np.inf]))
        d, phi, ok = shape_votes(sf, *hyp, ref=(truth.d, truth.phi))
        assert ok[1].all()
        np.testing.assert_allclose(d[1], truth.d, atol=2e-5)  # the true change point: exact
        np.testing.assert_allclose(phi[1], truth.phi, atol=2e-4)
        for h in (0, 2):  # a pure straight or a pure curve does not explain every segment
            assert np.max(np.abs(phi[h] - truth.phi)) > 0.05


def test_road_shapes_move_change_points_closer() -> None:
    rs = RoadShapes(np.array([0.0, 2.4]), np.array([0.0, 2.4]), np.array([2.4, 0.0]),
                    step=0.02, n_cells=10, new_rate=0.0, jump=0.0, blur=0.0)
    rs.prob[:] = 0.0
    rs.prob[2 + 6] = 1.0  # straight -> curve at lc = 0.14 m
    rs.predict(0.03)
    assert rs.prob.sum() == pytest.approx(1.0)
    assert float(rs.prob @ np.where(np.isfinite(rs.lc), rs.lc, 0.0)) == pytest.approx(0.11)
    rs.predict(0.12)  # the robot is past the joint: on the curve
    assert rs.prob[1] == pytest.approx(1.0)
