"""Lane geometry and the votes of ground segments for the lane pose (d, phi).

Every ground segment votes for the lane pose that would put it on the edge of the line it
belongs to (white: the right outer line; yellow: the centre line; which edge, from the side
the paint is on). The road ahead is a *shape hypothesis*: a piece of curvature ``k1`` under the
robot (the piece the lane pose refers to) that may change into a piece of curvature ``k2`` at
arc length ``lc`` ahead (a change point: straight -> curve or curve -> straight). A segment
beyond the change point votes through the second piece, so it still tells where the robot is
relative to the tangent of the piece *at the robot*, which is what the ground truth means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def from_dict(cls: Any, data: dict[str, Any]) -> Any:
    """Build a frozen dataclass from a mapping; an unknown key is an error that names it."""
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            raise ValueError(f"unknown {cls.__name__} key {key!r}")
    return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()})


@dataclass(frozen=True)
class LaneGeometry:
    """What the road looks like (defaults: the paper's track, Duckietown's paint).

    Attributes
    ----------
    lane_width : float
        Free width of a lane between the inner edges of its lines, m.
    white_width, yellow_width : float
        Widths of the white outer line and of the yellow centre line, m.
    dash_on, dash_off : float
        Yellow dash and gap lengths, m (documentation of the expected pattern; the vote does
        not need them).
    curvatures : tuple of float
        Curvatures of the right-lane centre line the road is made of, 1/m (left turns
        positive). The default holds the paper's loop: straights (0), the outer lane of its
        0.30 m corners (1 / 0.417 m = 2.4) and the inner lane (1 / 0.183 m = 5.46), both
        turning directions. Straights and curves alternate: a straight may turn into any
        curve, a curve into a straight.
    """

    lane_width: float = 0.21
    white_width: float = 0.048
    yellow_width: float = 0.024
    dash_on: float = 0.1
    dash_off: float = 0.1
    curvatures: tuple[float, ...] = (-5.46, -2.4, 0.0, 2.4, 5.46)

    def __post_init__(self) -> None:
        for name in ("lane_width", "white_width", "yellow_width", "dash_on", "dash_off"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LaneGeometry.{name} must be positive, got {v!r}")
        if not self.curvatures or not all(map(math.isfinite, self.curvatures)):
            raise ValueError("LaneGeometry.curvatures must be a non-empty list of numbers")
        if len(set(self.curvatures)) != len(self.curvatures):
            raise ValueError("LaneGeometry.curvatures must not repeat a value")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LaneGeometry:
        """Build from a mapping; an unknown key is an error that names it."""
        out: LaneGeometry = from_dict(cls, data)
        return out

    def transition_types(self) -> tuple[FloatArray, FloatArray]:
        """Curvature before and after each possible change point, (T,) each.

        Entries straight -> curve first, then exits curve -> straight (none without a 0 in
        ``curvatures``).
        """
        if 0.0 not in self.curvatures:
            return np.zeros(0), np.zeros(0)
        curves = [k for k in self.curvatures if k != 0.0]
        near = [0.0] * len(curves) + curves
        far = curves + [0.0] * len(curves)
        return np.array(near, dtype=np.float64), np.array(far, dtype=np.float64)

    def edge_offsets(self) -> FloatArray:
        """Lateral position (m, left of the right-lane centre) of the edge a segment lies on.

        Indexed ``[color, paint_left]``: white/yellow, paint on the segment's right/left.
        """
        W, ww, wy = self.lane_width, self.white_width, self.yellow_width
        return np.array([
            [-0.5 * W, -0.5 * W - ww],  # white: inner (left) edge, outer (right) edge
            [0.5 * W + wy, 0.5 * W],  # yellow: left edge, right edge
        ])


@dataclass(frozen=True)
class GroundSegments:
    """Segments on the floor, robot frame (x forward, y left), m.

    Attributes
    ----------
    points : array (N, 2, 2)
    color : array (N,) int, ``WHITE`` (0) or ``YELLOW`` (1)
    paint_left : array (N,) bool
        Whether the paint lies on the left of the segment (oriented forward).
    weight : array (N,)
    """

    points: FloatArray
    color: NDArray[np.int64]
    paint_left: NDArray[np.bool_]
    weight: FloatArray

    @classmethod
    def empty(cls) -> GroundSegments:
        """No segments."""
        return cls(np.zeros((0, 2, 2)), np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0))


@dataclass(frozen=True)
class SegmentFrame:
    """Per-segment quantities the vote needs, computed once per frame (all (N,) or (N, 2)).

    Attributes
    ----------
    m : array (N, 2)
        Segment middles, robot frame, m.
    n : array (N, 2)
        Left unit normals of the forward-oriented segments.
    heading : array (N,)
        Segment directions, rad.
    y_e : array (N,)
        Lateral offset of the edge each segment lies on (``LaneGeometry.edge_offsets``), m.
    weight : array (N,)
        Vote weights; zero for segments that must not vote (too far, across the road).
    """

    m: FloatArray
    n: FloatArray
    heading: FloatArray
    y_e: FloatArray
    weight: FloatArray

    @classmethod
    def build(cls, segs: GroundSegments, geometry: LaneGeometry, range_max: float,
              max_heading: float, range_scale: float = math.inf) -> SegmentFrame:
        """Orient, normalize and weight the segments.

        ``range_scale``: weights fall off as exp(-r / range_scale) with the distance r of the
        segment's middle (nearer ground is measured more precisely).
        """
        p, q = segs.points[:, 0], segs.points[:, 1]
        t = q - p
        t = t * np.where(t[:, :1] < 0, -1.0, 1.0)  # orient forward
        L = np.maximum(np.linalg.norm(t, axis=1), 1e-12)
        t = t / L[:, None]
        n = np.column_stack([-t[:, 1], t[:, 0]])  # left normal
        m = 0.5 * (p + q)
        y_e = geometry.edge_offsets()[segs.color, segs.paint_left.astype(np.int64)]
        heading = np.arctan2(t[:, 1], t[:, 0])
        r = np.hypot(m[:, 0], m[:, 1])
        w = segs.weight * (np.abs(heading) <= max_heading) * (r <= range_max)
        if math.isfinite(range_scale):
            w = w * np.exp(-r / range_scale)
        return cls(m, n, heading, y_e, w)


def piece_vote(sf: SegmentFrame, p0x: FloatArray, p0y: FloatArray, h0: FloatArray,
               k: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """(d, phi) putting each segment on its edge of a lane piece that starts at (p0x, p0y)
    with heading h0 and curvature k (lane frame: origin at the robot's foot point on the lane
    centre line, x along the lane).

    Shapes broadcast: hypotheses (H, 1) against segments (N,). Also returns a validity mask.
    """
    mx, my, nx, ny = sf.m[:, 0], sf.m[:, 1], sf.n[:, 0], sf.n[:, 1]
    y_e = sf.y_e
    # straight piece: the edge is the line nu . X = nu . P0 + y_e with nu = (-sin h0, cos h0);
    # the robot at (0, d) with heading phi sees it at X = (0, d) + R(phi) m
    phi_s = h0 - sf.heading
    c, s = np.cos(phi_s), np.sin(phi_s)
    rx, ry = c * mx - s * my, s * mx + c * my  # R(phi) m
    nux, nuy = -np.sin(h0), np.cos(h0)
    d_s = (nux * p0x + nuy * p0y + y_e - nux * rx - nuy * ry) / np.where(nuy > 1e-6, nuy, 1e-6)
    # arc: the edge is a circle of signed radius 1/k - y_e about C = P0 + nu / k, whose centre
    # is seen at C_r = m + rho n; rotating C_r onto C - (0, d) gives (d, phi)
    ks = np.where(k == 0.0, 1.0, k)
    Cx, Cy = p0x + nux / ks, p0y + nuy / ks
    rho = 1.0 / ks - y_e
    crx, cry = mx + rho * nx, my + rho * ny
    under = crx**2 + cry**2 - Cx**2
    d_a = Cy - np.sign(ks) * np.sqrt(np.maximum(under, 0.0))
    phi_a = np.arctan2(Cy - d_a, Cx) - np.arctan2(cry, crx)
    line = k == 0.0
    d = np.where(line, d_s, d_a)
    phi = np.mod(np.where(line, phi_s, phi_a) + np.pi, 2 * np.pi) - np.pi
    ok = np.where(line, nuy > 1e-6, under >= 0.0)
    return d, phi, ok


def arc_position(d: FloatArray, phi: FloatArray, m: FloatArray, k: FloatArray) -> FloatArray:
    """Arc length along the lane centre line (curvature k, from the robot's foot point) of the
    foot point of m seen from lane pose (d, phi)."""
    c, s = np.cos(phi), np.sin(phi)
    qx, qy = c * m[:, 0] - s * m[:, 1], d + s * m[:, 0] + c * m[:, 1]
    ks = np.where(k == 0.0, 1.0, k)
    ang = np.arctan2(qy - 1.0 / ks, qx) - np.arctan2(-1.0 / ks, 0.0)
    ang = np.mod(ang + np.pi, 2 * np.pi) - np.pi
    return np.where(k == 0.0, qx, ang / ks)


def shape_votes(sf: SegmentFrame, k1: FloatArray, k2: FloatArray, lc: FloatArray,
                ref: tuple[float, float] | None = None
                ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Votes (d, phi) and validity, (H, N), of the segments under shape hypotheses (H,) each:
    curvature k1 up to arc length lc ahead (``inf``: no change), k2 beyond.

    Which piece a segment lies on is decided from its position along the lane seen from
    ``ref`` = (d, phi) (the predicted pose) when given, else from its own first-piece vote.
    """
    k1c, k2c, lcc = k1[:, None], k2[:, None], lc[:, None]
    zero = np.zeros_like(k1c)
    d1, phi1, ok1 = piece_vote(sf, zero, zero, zero, k1c)
    change = np.isfinite(lcc)
    if not change.any():
        return d1, phi1, ok1
    # the second piece starts where the first ends, at arc length lc along the lane centre
    lcf = np.where(change, lcc, 0.0)
    k1s = np.where(k1c == 0.0, 1.0, k1c)
    h0 = k1c * lcf
    p0x = np.where(k1c == 0.0, lcf, np.sin(h0) / k1s)
    p0y = np.where(k1c == 0.0, 0.0, (1.0 - np.cos(h0)) / k1s)
    d2, phi2, ok2 = piece_vote(sf, p0x, p0y, h0, k2c)
    if ref is None:
        along = arc_position(d1, phi1, sf.m, k1c)
    else:
        rd, rp = np.full_like(d1, ref[0]), np.full_like(d1, ref[1])
        along = arc_position(rd, rp, sf.m, k1c)
    first = along <= lcc  # the segment lies on the first piece
    return np.where(first, d1, d2), np.where(first, phi1, phi2), np.where(first, ok1, ok2)
