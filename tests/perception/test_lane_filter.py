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
from fepilot.sim.track import Track, TrackGeometry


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
    g = LaneGeometry(other_lane=False)
    seg = _segments_of_straight_lane(0.03, 0.2, g)
    d, phi, w = votes(seg, g, LaneFilterConfig())
    k0 = list(g.lane_curvatures).index(0.0)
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


def _edge_segments(tr: Track, x: float, y: float, th: float, s0: float,
                   reach: float = 0.55) -> GroundSegments:
    # independent: short chords of the four paint edges, from the track's own geometry
    g = tr.geometry
    yw, W, ww = g.yellow_width, g.lane_width, g.white_width
    edges = [(-(yw / 2 + W), WHITE, False), (-(yw / 2 + W + ww), WHITE, True),
             (-yw / 2, YELLOW, True), (yw / 2, YELLOW, False)]
    R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    pts, col, left = [], [], []
    for e, c, pl in edges:
        for s in np.arange(s0 + 0.12, s0 + reach, 0.02 if reach < 0.4 else 0.04):
            a, _ = tr.centre_point(np.array([s, s + 0.004]), e)  # chord sagitta < 0.01 mm
            pts.append((a - np.array([x, y])) @ R.T)
            col.append(c)
            left.append(pl)
    return GroundSegments(np.array(pts), np.array(col), np.array(left), np.ones(len(pts)))


def test_change_point_votes_refer_to_the_piece_under_the_robot() -> None:
    tr = Track.loop()
    joint = float(tr.s0[1])  # straight -> left curve of the right (outer) lane
    k_lane = float(tr.lane_pose(*tr.pose_at(joint + 0.1)).curvature)
    g = LaneGeometry(other_lane=False)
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


def test_unknown_speed_spreads_the_change_point() -> None:
    # a distance driven with standard deviation sigma: the change point's position gains
    # variance sigma^2 (independent: the variance of a sum), its mean moves by ds
    rs = RoadShapes(np.array([0.0, 2.4]), np.array([0.0]), np.array([2.4]),
                    step=0.02, n_cells=20, new_rate=0.0, jump=0.0, blur=0.0)
    rs.prob[:] = 0.0
    rs.prob[2 + 14] = 1.0  # lc = 0.30 m
    rs.predict(0.02, spread=0.01)
    lc = rs.lc[2:]
    p = rs.prob[2:]
    mean = float(p @ lc)
    var = float(p @ (lc - mean) ** 2)
    assert mean == pytest.approx(0.28, abs=1e-9)
    assert var == pytest.approx(0.01**2, rel=1e-6)


@pytest.mark.parametrize("speed", [None, 0.1, 0.45])
def test_diffuse_moves_change_points_by_the_speed_given(speed: float | None) -> None:
    # heading along the lane (phi = 0): a change point 0.30 m ahead is speed x dt nearer
    f = HistogramLaneFilter()
    rs = f.shapes
    h = int(np.flatnonzero(np.isclose(rs.lc, 0.30, atol=1e-9))[0])
    rs.prob[:] = 0.0
    rs.prob[h] = 1.0
    b = np.zeros_like(f.belief)
    b[int(np.argmin(np.abs(f.d_centres))), int(np.argmin(np.abs(f.phi_centres)))] = 1.0
    f.belief = b
    dt = 0.1
    f.diffuse(dt, speed)
    v = f.config.free_speed if speed is None else speed
    ahead = np.isfinite(rs.lc)
    mean = float(rs.prob[ahead] @ rs.lc[ahead]) / float(rs.prob[ahead].sum())
    assert mean == pytest.approx(0.30 - v * dt, abs=0.002)


def _moments(f: HistogramLaneFilter) -> tuple[float, float, float, float]:
    b = f.belief
    md = float((b.sum(axis=1) * f.d_centres).sum())
    mp = float((b.sum(axis=0) * f.phi_centres).sum())
    vd = float((b.sum(axis=1) * (f.d_centres - md) ** 2).sum())
    vp = float((b.sum(axis=0) * (f.phi_centres - mp) ** 2).sum())
    return md, mp, vd, vp


def test_diffuse_spreads_by_the_unknown_rates() -> None:
    # a point belief at (0, 0) diffused over dt: the variance grows by the process noise plus
    # (rate dt)^2 per axis (independent: sums of independent Gaussian steps), the mean stays
    cfg = LaneFilterConfig()
    f = HistogramLaneFilter(config=cfg)
    b = np.zeros_like(f.belief)
    i, j = int(np.argmin(np.abs(f.d_centres))), int(np.argmin(np.abs(f.phi_centres)))
    b[i, j] = 1.0
    f.belief = b
    md0, mp0, _, _ = _moments(f)
    dt = 0.1
    f.diffuse(dt)
    md, mp, vd, vp = _moments(f)
    want_d = cfg.sigma_d**2 + (cfg.free_rate_d * dt) ** 2
    want_p = cfg.sigma_phi**2 + (cfg.free_rate_phi * dt) ** 2
    # sampled, 4-sigma-truncated kernels lose up to ~1 % of the variance; the cell width adds
    # w^2 / 12 at most (bilinear spreading of a point mass)
    assert 0.98 * want_d <= vd <= want_d + cfg.delta_d**2 / 6
    assert 0.98 * want_p <= vp <= want_p + cfg.delta_phi**2 / 6
    assert abs(md - md0) < 1e-3 and abs(mp - mp0) < 1e-3  # phi = 0: no drift of d
    with pytest.raises(ValueError, match="dt"):
        f.diffuse(float("nan"))


def test_plain_video_follows_a_weaving_robot() -> None:
    # without motion input the belief must not lock: fed the segments of a weaving robot
    # frame by frame, the estimate tracks the true pose (the no-diffusion filter would not)
    g = LaneGeometry()
    f = HistogramLaneFilter(g)
    errs = []
    for k in range(120):
        t = k * 0.05
        d, phi = 0.05 * np.sin(2 * np.pi * t / 2.5), 0.3 * np.sin(2 * np.pi * t / 1.9 + 1.0)
        if k:
            f.diffuse(0.05)
        f.update(_segments_of_straight_lane(d, phi, g))
        e = f.estimate()
        errs.append((abs(e.d - d), abs(e.phi - phi)))
    err = np.array(errs[10:])
    assert np.percentile(err[:, 0], 95) < 0.015 and np.percentile(err[:, 1], 95) < 0.08


def test_geometry_files(tmp_path) -> None:
    j = tmp_path / "g.json"
    j.write_text('{"lane_width": 0.22, "yellow_width": 0.026, "corner_radius": 0.2925}')
    g = LaneGeometry.load(j)
    off = 0.013 + 0.11  # half the yellow line plus half the lane
    # right-hand traffic: left turns on the outer radius, right turns on the inner one
    np.testing.assert_allclose(sorted(g.lane_curvatures),
                               [-1 / (0.2925 - off), 0.0, 1 / (0.2925 + off)])
    t = tmp_path / "g.toml"
    t.write_text("lane_width = 0.2\ncurvatures = [0.0, 2.5]\nother_lane = false\n")
    g = LaneGeometry.load(t)
    assert g.lane_curvatures == (0.0, 2.5) and g.other_lane is False and LaneGeometry().other_lane
    t.write_text("lane_widht = 0.2\n")
    with pytest.raises(ValueError, match="lane_widht"):
        LaneGeometry.load(t)
    t.write_text("lane_width = [\n")
    with pytest.raises(ValueError, match="TOML"):
        LaneGeometry.load(t)
    t.write_text("curvatures = [0.0, 2.5]\ncorner_radius = 0.3\n")
    with pytest.raises(ValueError, match="not both"):
        LaneGeometry.load(t)
    with pytest.raises(ValueError, match="corner_radius"):
        LaneGeometry(corner_radius=0.1)  # inside the lane's own offset from the road centre
    # the paper's loop: 0.30 m corners, a 0.21 m lane and a 0.024 m yellow line put the lane
    # centre on radii 0.30 - 0.117 = 0.183 m (right turns) and 0.30 + 0.117 = 0.417 m
    np.testing.assert_allclose(LaneGeometry(corner_radius=0.30).lane_curvatures,
                               [-1 / 0.183, 0.0, 1 / 0.417])


@pytest.mark.parametrize("clockwise", [True, False])
def test_lane_curvatures_follow_the_lane_width(clockwise: bool) -> None:
    # a loop with a wide lane: the simulator's track says how tightly the right lane turns;
    # the geometry with that lane width says the same, and a filter given it (as the
    # lane-width search does) votes exactly on the curve
    tg = TrackGeometry(lane_width=0.23, yellow_width=0.026, corner_radius=0.31)
    tr = Track.loop(tg, clockwise=clockwise)
    s = float(tr.s0[1]) + 0.01  # at the start of the first corner
    x, y, th = tr.pose_at(s, 0.01, 0.05)
    truth = tr.lane_pose(x, y, th)
    g = LaneGeometry(lane_width=0.23, yellow_width=0.026, white_width=tg.white_width,
                     corner_radius=0.31, other_lane=False)
    k = [c for c in g.lane_curvatures if np.sign(c) == np.sign(truth.curvature)]
    np.testing.assert_allclose(k, [truth.curvature], rtol=1e-9)
    f = HistogramLaneFilter(LaneGeometry(corner_radius=0.31, other_lane=False))  # 0.21 m lane
    prob = f.shapes.prob.copy()
    f.geometry = g
    np.testing.assert_array_equal(f.shapes.prob, prob)  # the belief over shapes is kept
    assert np.isclose(f.shapes.k1, truth.curvature, rtol=1e-9).any()
    segs = _edge_segments(tr, x, y, th, truth.s, reach=0.27)  # within the quarter turn
    sf = SegmentFrame.build(segs, g, 1.0, 1.5)
    kk = np.array([truth.curvature])
    d, phi, ok = shape_votes(sf, kk, kk, np.array([np.inf]), ref=(truth.d, truth.phi))
    assert ok[0].sum() > 0.8 * ok.shape[1]
    np.testing.assert_allclose(d[0][ok[0]], truth.d, atol=2e-4)
    np.testing.assert_allclose(phi[0][ok[0]], truth.phi, atol=2e-3)
    for _ in range(3):
        f.update(segs)
    e = f.estimate()
    assert f.curvature == pytest.approx(truth.curvature, rel=1e-9)
    assert abs(e.d - truth.d) < 0.01 and abs(e.phi - truth.phi) < 0.05


def test_far_white_line_votes_for_the_true_pose() -> None:
    # only the left lane's white line in view (as ahead in a tight right turn, the yellow
    # worn off): with other_lane the white segments also vote as that far line, whose edges
    # lie 1.5 W + yellow (+ white) left of the lane centre (independent: the road's
    # cross-section); read as the near line they would put the robot off the grid
    g = LaneGeometry()
    W, wy, ww = g.lane_width, g.yellow_width, g.white_width
    d, phi = -0.03, 0.15
    R = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
    edges = [(1.5 * W + wy, WHITE, True), (1.5 * W + wy + ww, WHITE, False)]
    pts, col, left = [], [], []
    for y_e, c, pl in edges:
        for s in (0.15, 0.2, 0.25, 0.3):
            pts.append(np.array([[s, y_e - d], [s + 0.04, y_e - d]]) @ R.T)
            col.append(c)
            left.append(pl)
    segs = GroundSegments(np.array(pts), np.array(col), np.array(left),
                          np.full(len(pts), 5.0))  # 5 px of edge each
    for other, weight, expect in ((True, 1.0, True), (True, 0.5, True), (False, 1.0, False)):
        # the reading's prior weight scales its votes; alone in view, they still decide
        f = HistogramLaneFilter(LaneGeometry(other_lane=other),
                                LaneFilterConfig(other_lane_weight=weight))
        f.update(segs)
        e = f.estimate()
        right = e.known and abs(e.d - d) < 0.01 and abs(e.phi - phi) < 0.04
        assert right is expect, (other, weight, e)
    sf = SegmentFrame.build(segs, g, 2.0, 3.0, other_weight=0.3)
    n = len(pts)  # every segment white: its own reading, then the far line's at 0.3 x weight
    np.testing.assert_allclose(sf.weight_any, np.r_[np.full(n, 5.0), np.full(n, 1.5)])
    np.testing.assert_allclose(sf.y_e[n:], [1.5 * W + wy + (0 if pl else ww) for pl in left])
    with pytest.raises(ValueError, match="other_lane_weight"):
        LaneFilterConfig(other_lane_weight=1.5)
    with pytest.raises(ValueError, match="other_lane"):
        LaneGeometry(other_lane="yes")  # type: ignore[arg-type]


def test_segments_beyond_a_quarter_turn_do_not_vote_through_it() -> None:
    # a straight entering a right quarter circle at 0.1 m ahead: segments on the straight
    # after the curve (beyond a quarter turn) say nothing about that hypothesis
    k = -5.46
    r = 1 / abs(k)
    lc = 0.1
    # centre-line points: on the curve at turned angles 0.5 and 1.2 rad, and beyond at 2.0
    ang = np.array([0.5, 1.2, 2.0])
    P = np.column_stack([lc + r * np.sin(ang), -r * (1 - np.cos(ang))])
    segs = GroundSegments(np.stack([P, P + np.array([0.001, 0.0])], axis=1),
                          np.full(3, YELLOW), np.ones(3, bool), np.ones(3))
    g = LaneGeometry(other_lane=False)
    sf = SegmentFrame.build(segs, g, 2.0, 3.0)
    from fepilot.perception.votes import ShapeTable
    tab = ShapeTable(np.array([0.0]), np.array([k]), np.array([lc]), g.curve_angle)
    _, _, _, use = tab.votes_in_range(sf, np.array([0]), ref=(0.0, 0.0))
    # the turned angle is about the curve's centre (1.2 < pi/2 < 2.0)
    assert use[0].tolist() == [True, True, False]
    tab_inf = ShapeTable(np.array([0.0]), np.array([k]), np.array([lc]))
    assert tab_inf.votes_in_range(sf, np.array([0]), ref=(0.0, 0.0))[3].all()


@pytest.mark.parametrize("phi", [0.15, -0.2])
def test_the_straight_after_a_quarter_turn_votes_phi_and_the_change_point(phi: float) -> None:
    # a straight entering a right quarter circle lc ahead, the robot at (d, phi); segments on
    # the edges of the yellow line along the exit straight, which runs across the view
    k, lc, d = -5.46, 0.12, 0.02
    R = 1 / abs(k)
    g = LaneGeometry(other_lane=False)
    W = g.lane_width
    rot = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])  # lane -> robot
    pts, left = [], []
    for y_e, paint_left in ((0.5 * W, True), (0.5 * W + g.yellow_width, False)):
        for s in (0.02, 0.06, 0.10, 0.14):
            # the exit's centre line runs from (lc + R, -R) towards -y; its left is +x
            ends = np.array([[lc + R + y_e, -R - s], [lc + R + y_e, -R - s - 0.02]])
            ends = (ends - np.array([0.0, d])) @ rot.T
            t = ends[1] - ends[0]
            pts.append(ends)
            left.append(paint_left != (t[0] < 0))  # the side seen along the forward segment
    n = len(pts)
    segs = GroundSegments(np.array(pts), np.full(n, YELLOW), np.array(left), np.ones(n))
    sf = SegmentFrame.build(segs, g, 2.0, 1.3)
    assert (np.abs(sf.heading) > 1.3).any() and (sf.weight_any > 0).all()
    from fepilot.perception.votes import ShapeTable
    lcs = np.array([lc, lc + 0.04, lc - 0.02])
    tab = ShapeTable(np.zeros(3), np.full(3, k), lcs, g.curve_angle)
    v = tab.evaluate(sf, np.arange(3), ref=(d, phi))
    assert v.on_exit.all() and not v.use.any()  # no (d, phi) vote through the curve
    np.testing.assert_allclose(v.phi_exit, phi, atol=1e-9)  # any change point: the direction
    # the residual: how far the hypothesis's exit line is from the segments (the exit runs
    # along the lane's normal, so a change point moved by dl moves it by dl)
    np.testing.assert_allclose(np.abs(v.res_exit), np.repeat(np.abs(lcs - lc)[:, None], n, 1),
                               atol=1e-9)
    # without a predicted pose nothing is placed on the exit
    assert not tab.evaluate(sf, np.arange(3)).on_exit.any()


def test_the_exit_straight_tells_where_a_hidden_curve_begins() -> None:
    # approaching a tight right turn, the frame shows only the curve and the straight after
    # it: the curve alone fixes the pose only up to where it begins (every change point
    # nearer than the segments explains it by a rotated pose), the exit straight does not
    g = LaneGeometry(other_lane=False)
    k, lc, d, phi = g.lane_curvatures[0], 0.12, 0.0, 0.1  # the inner (right) turn
    R = 1 / abs(k)
    W = g.lane_width
    rot = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])  # lane -> robot

    def edge(s: float, y_e: float) -> np.ndarray:
        # lane-frame point of the edge y_e at centre-line arc length s (arc, then exit)
        a = min(s, 0.5 * np.pi * R) / R
        x, y, h = lc + R * np.sin(a), -R * (1 - np.cos(a)), -a
        x, y = x + np.cos(h) * max(s - 0.5 * np.pi * R, 0.0), y + np.sin(h) * max(
            s - 0.5 * np.pi * R, 0.0)
        return np.array([x - y_e * np.sin(h), y + y_e * np.cos(h)])

    pts, left = [], []
    for y_e, paint_left in ((0.5 * W, True), (0.5 * W + g.yellow_width, False)):
        for s in np.r_[np.arange(0.06, 0.26, 0.03), np.arange(0.32, 0.45, 0.03)]:
            ends = (np.array([edge(s, y_e), edge(s + 0.01, y_e)]) - [0.0, d]) @ rot.T
            pts.append(ends)
            left.append(paint_left != (ends[1, 0] < ends[0, 0]))
    n = len(pts)
    segs = GroundSegments(np.array(pts), np.full(n, YELLOW), np.array(left), np.full(n, 3.0))

    def posterior(cfg: LaneFilterConfig) -> np.ndarray:
        f = HistogramLaneFilter(g, cfg)
        D, P = np.meshgrid(f.d_centres, f.phi_centres, indexing="ij")
        f.belief = np.exp(-0.5 * (((D - d) / 0.02) ** 2 + ((P - phi) / 0.08) ** 2))
        f.belief = f.belief / f.belief.sum()
        f.informed = True
        sh = f.shapes
        enter = (sh.k1 == 0.0) & (sh.k2 == k) & (sh.lc <= 0.3)
        sh.prob = np.where(enter, 1.0, 1e-9)
        sh.prob = sh.prob / sh.prob.sum()
        f.update(segs)
        return np.asarray([sh.prob[enter & (np.abs(sh.lc - x) < 1e-9)].sum()
                           for x in np.arange(0.02, 0.31, 0.02)])

    lcs = np.arange(0.02, 0.31, 0.02)
    near = np.abs(lcs - lc) <= 0.021
    with_exit = posterior(LaneFilterConfig())
    assert abs(lcs[int(np.argmax(with_exit))] - lc) <= 0.021
    assert with_exit[near].sum() > 0.8
    # the same frame without the exit's residuals (a residual scale no distance reaches)
    blind = posterior(LaneFilterConfig(exit_sigma=100.0))
    assert blind[near].sum() < 0.5


def test_curve_joins_vote_through_an_s_bend() -> None:
    # a left curve under the robot turning into a right curve 0.15 m ahead (an S-bend); the
    # paint edges from the arcs' own parametrization, seen from the robot at (d, phi)
    g = LaneGeometry(other_lane=False, curve_joins=True, curvatures=(-5.46, 0.0, 2.4))
    k1, k2, lc, d, phi = 2.4, -5.46, 0.15, 0.02, 0.1
    near, far = g.transition_types()
    assert {(2.4, -5.46), (-5.46, 2.4)} <= set(zip(near.tolist(), far.tolist(), strict=True))
    assert len(LaneGeometry().transition_types()[0]) == 4  # off by default: no joins
    with pytest.raises(ValueError, match="curve_joins"):
        LaneGeometry(curve_joins="yes")  # type: ignore[arg-type]

    def centre(s: float) -> tuple[float, float, float]:
        # centre-line point and heading at arc length s: arc k1 up to lc, then arc k2
        if s <= lc:
            return np.sin(k1 * s) / k1, (1 - np.cos(k1 * s)) / k1, k1 * s
        x0, y0, h0 = centre(lc)
        h = h0 + k2 * (s - lc)
        return x0 + (np.sin(h) - np.sin(h0)) / k2, y0 - (np.cos(h) - np.cos(h0)) / k2, h

    W = g.lane_width
    R = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])  # lane -> robot
    pts, left = [], []
    for y_e, pl in ((0.5 * W, True), (0.5 * W + g.yellow_width, False)):
        for s in np.r_[np.arange(0.05, 0.13, 0.03), np.arange(0.17, 0.40, 0.03)]:
            ends = []
            for u in (s, s + 0.003):
                x, y, h = centre(u)
                ends.append(np.array([x - y_e * np.sin(h), y + y_e * np.cos(h) - d]) @ R.T)
            pts.append(ends)
            left.append(pl)
    n = len(pts)
    segs = GroundSegments(np.array(pts), np.full(n, YELLOW), np.array(left), np.ones(n))
    sf = SegmentFrame.build(segs, g, 1.0, 1.5)
    dv, pv, ok = shape_votes(sf, np.array([k1, k1]), np.array([k2, k1]), np.array([lc, np.inf]),
                             ref=(d, phi), curve_angle=g.curve_angle)
    assert ok[0].all()
    np.testing.assert_allclose(dv[0], d, atol=1e-4)  # the join: every segment exact
    np.testing.assert_allclose(pv[0], phi, atol=1e-3)
    assert np.max(np.abs(pv[1] - phi)) > 0.05  # the pure left curve does not explain them
    f = HistogramLaneFilter(g)
    assert f.shapes.H == len(f.shapes.k1) == 3 + 6 * f.shapes.L


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_a_command_spreads_the_belief_by_its_share(share: float) -> None:
    # a point belief moved by a turn command: the heading's spread is the process noise
    # and share x |omega dt| added in quadrature (the variances of independent Gaussians add)
    f = HistogramLaneFilter(config=LaneFilterConfig(command_share=share))
    b = np.zeros_like(f.belief)
    i, j = int(np.argmin(np.abs(f.d_centres))), int(np.argmin(np.abs(f.phi_centres)))
    b[i, j] = 1.0
    f.belief = b
    f.informed = True
    omega, dt = 2.0, 0.2
    f.predict(dt, 0.0, omega)
    marg = f.belief.sum(axis=0)
    mean = float((marg * f.phi_centres).sum())
    std = float(np.sqrt((marg * (f.phi_centres - mean) ** 2).sum()))
    c = f.config
    expected = np.hypot(c.sigma_phi, share * omega * dt)
    assert mean == pytest.approx(f.phi_centres[j] + omega * dt, abs=0.01)
    # the grid adds its own variance: the bilinear shift and a cell's width (delta^2 / 12)
    assert std == pytest.approx(np.sqrt(expected**2 + c.delta_phi**2 / 12), rel=0.15)
