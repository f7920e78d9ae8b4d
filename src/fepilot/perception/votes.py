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

import json
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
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
    corner_radius : float
        Radius of the road's centre line (the middle of the yellow line) in its
        quarter-circle corners, m (Duckietown's tiles: half their 0.585 m side, 0.2925; the
        paper's loop: 0.30). The robot drives in the right lane (right-hand traffic), so a
        left turn is always the outer lane of its corner and a right turn the inner one: the
        lane centre turns left on radius R + o and right on R - o, o = yellow_width / 2 +
        lane_width / 2 (``lane_curvatures``; a right turn on the outer radius or a left turn
        on the inner one cannot occur, and leaving them out removes the heading / curvature
        ambiguity they would add). The lane curvatures thus follow the lane width: a lane
        width found online (``LaneWidthSearch``) also corrects the curves.
    curvatures : tuple of float
        Curvatures of the right-lane centre line the road is made of, 1/m (left turns
        positive), given explicitly (``corner_radius`` is then not used); empty (the
        default): from ``corner_radius``. Straights and curves alternate: a straight may
        turn into any curve, a curve into a straight.
    curve_angle : float
        How far a curve turns, rad (quarter circles: pi / 2, as Duckietown's tiles and the
        paper's loop); ``inf``: unknown. A curve seen entering ahead then ends that far on,
        so a segment beyond its end (the straight after a short inner-lane curve) does not
        vote through the curve.
    other_lane : bool
        The road has a left lane whose white outer line may be in view (it is, ahead, in a
        tight right turn, where the robot's own white line is out of view): every white
        segment then also votes as an edge of that far line (``edge_offsets`` row 2), so a
        frame that shows only the far white line is not read as the near one.
    curve_joins : bool
        The road may join two curves without a straight between them (an S-bend): the
        road-shape hypotheses then include the change points curve -> other curve
        (``transition_types``). Off by default: on loops without S-bends the extra
        hypotheses cost the clockwise straights' heading (docs/perception.md).
    """

    lane_width: float = 0.21
    white_width: float = 0.048
    yellow_width: float = 0.024
    dash_on: float = 0.1
    dash_off: float = 0.1
    corner_radius: float = 0.2925
    curvatures: tuple[float, ...] = ()
    curve_angle: float = math.pi / 2
    other_lane: bool = True
    curve_joins: bool = False

    def __post_init__(self) -> None:
        for name in ("lane_width", "white_width", "yellow_width", "dash_on", "dash_off"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LaneGeometry.{name} must be positive, got {v!r}")
        if self.curvatures:
            if not all(isinstance(k, (int, float)) and math.isfinite(k) for k in self.curvatures):
                raise ValueError("LaneGeometry.curvatures must be a list of numbers")
            if len(set(self.curvatures)) != len(self.curvatures):
                raise ValueError("LaneGeometry.curvatures must not repeat a value")
        else:
            off = self.lane_offset
            if not (isinstance(self.corner_radius, (int, float))
                    and math.isfinite(self.corner_radius) and self.corner_radius > off):
                raise ValueError(f"LaneGeometry.corner_radius must exceed {off:.3f} m (half the "
                                 f"lane plus half the yellow line), got {self.corner_radius!r}")
        for name in ("other_lane", "curve_joins"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"LaneGeometry.{name} must be true or false, got "
                                 f"{getattr(self, name)!r}")
        if math.isnan(self.curve_angle) or self.curve_angle <= 0:
            raise ValueError(f"LaneGeometry.curve_angle must be positive (inf: unknown), got "
                             f"{self.curve_angle!r}")

    @property
    def lane_offset(self) -> float:
        """Distance of the lane centre from the road centre line, m: yellow_width / 2 +
        lane_width / 2."""
        return 0.5 * self.yellow_width + 0.5 * self.lane_width

    @property
    def lane_curvatures(self) -> tuple[float, ...]:
        """The curvatures in use, 1/m: ``curvatures`` if given, else the inner right turn,
        the straight and the outer left turn of ``corner_radius``: (-1 / (R - o), 0,
        1 / (R + o)), o = ``lane_offset``."""
        if self.curvatures:
            return tuple(float(k) for k in self.curvatures)
        r, off = self.corner_radius, self.lane_offset
        return (-1.0 / (r - off), 0.0, 1.0 / (r + off))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LaneGeometry:
        """Build from a mapping; an unknown key is an error that names it; ``curvatures`` and
        ``corner_radius`` exclude each other."""
        if "curvatures" in data and "corner_radius" in data:
            raise ValueError("LaneGeometry: give curvatures or corner_radius, not both")
        out: LaneGeometry = from_dict(cls, data)
        return out

    @classmethod
    def load(cls, path: str | Path) -> LaneGeometry:
        """Read a lane geometry from a JSON (``.json``) or TOML file (keys as ``from_dict``)."""
        p = Path(path)
        text = p.read_text(encoding="utf-8")
        try:
            data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{p}: not valid {'JSON' if p.suffix.lower() == '.json' else 'TOML'}"
                             f": {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{p}: expected a mapping of lane geometry keys")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: {exc}") from exc

    def transition_types(self) -> tuple[FloatArray, FloatArray]:
        """Curvature before and after each possible change point, (T,) each.

        Entries straight -> curve first, then exits curve -> straight (none without a 0 in
        ``lane_curvatures``), then, with ``curve_joins``, every curve -> other curve.
        """
        if 0.0 not in self.lane_curvatures:
            return np.zeros(0), np.zeros(0)
        curves = [k for k in self.lane_curvatures if k != 0.0]
        near = [0.0] * len(curves) + curves
        far = curves + [0.0] * len(curves)
        if self.curve_joins:  # curve -> curve (S-bends), after the others
            near += [a for a in curves for b in curves if a != b]
            far += [b for a in curves for b in curves if a != b]
        return np.array(near, dtype=np.float64), np.array(far, dtype=np.float64)

    def edge_offsets(self) -> FloatArray:
        """Lateral position (m, left of the right-lane centre) of the edge a segment lies on.

        Indexed ``[line, paint_left]``: white, yellow, the other lane's white line (row 2),
        paint on the segment's right/left.
        """
        W, ww, wy = self.lane_width, self.white_width, self.yellow_width
        far = 1.5 * W + wy  # inner edge of the left lane's white line
        return np.array([
            [-0.5 * W, -0.5 * W - ww],  # white: inner (left) edge, outer (right) edge
            [0.5 * W + wy, 0.5 * W],  # yellow: left edge, right edge
            [far + ww, far],  # the other lane's white: outer (left) edge, inner (right) edge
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
    offset : array (N,)
        ``y_e - n . m``: the lateral position of the robot relative to a straight edge through
        the segment, measured along the segment's normal, m.
    weight_any : array (N,)
        As ``weight`` at any heading: the weights of the votes through the straight after a
        quarter turn, which runs across the view (``ShapeTable.evaluate``), where a segment
        across the robot's heading lies along the line, not on a dash end.
    offset_rev : array (N,)
        ``offset`` for the segment running backwards along its line (normal and paint side
        reversed: y_e of the other edge + n . m).
    """

    m: FloatArray
    n: FloatArray
    heading: FloatArray
    y_e: FloatArray
    weight: FloatArray
    offset: FloatArray
    weight_any: FloatArray
    offset_rev: FloatArray

    @classmethod
    def build(cls, segs: GroundSegments, geometry: LaneGeometry, range_max: float,
              max_heading: float, range_scale: float = math.inf,
              other_weight: float = 1.0) -> SegmentFrame:
        """Orient, normalize and weight the segments.

        ``range_scale``: weights fall off as exp(-r / range_scale) with the distance r of the
        segment's middle (nearer ground is measured more precisely). ``other_weight``: the
        prior weight of a white segment's reading as the left lane's white line (with
        ``geometry.other_lane``), against 1 for its own white line.
        """
        if geometry.other_lane:  # white segments vote as either white line (mixture)
            w_idx = np.flatnonzero(segs.color == 0)
            segs = GroundSegments(np.concatenate([segs.points, segs.points[w_idx]]),
                                  np.concatenate([segs.color, np.full(len(w_idx), 2)]),
                                  np.concatenate([segs.paint_left, segs.paint_left[w_idx]]),
                                  np.concatenate([segs.weight,
                                                  other_weight * segs.weight[w_idx]]))
        p, q = segs.points[:, 0], segs.points[:, 1]
        t = q - p
        # orient forward and normalize
        t = t * (np.where(t[:, 0] < 0, -1.0, 1.0) / np.maximum(np.hypot(t[:, 0], t[:, 1]),
                                                              1e-12))[:, None]
        n = np.stack([-t[:, 1], t[:, 0]], axis=1)  # left normal
        m = 0.5 * (p + q)
        edges = geometry.edge_offsets()
        side = segs.paint_left.astype(np.int64)
        y_e, y_rev = edges[segs.color, side], edges[segs.color, 1 - side]
        heading = np.arctan2(t[:, 1], t[:, 0])
        r = np.hypot(m[:, 0], m[:, 1])
        w_any = segs.weight * (r <= range_max)
        if math.isfinite(range_scale):
            w_any = w_any * np.exp(-r / range_scale)
        nm = n[:, 0] * m[:, 0] + n[:, 1] * m[:, 1]
        return cls(m, n, heading, y_e, w_any * (np.abs(heading) <= max_heading), y_e - nm,
                   w_any, y_rev + nm)

    def select(self, keep: NDArray[np.bool_]) -> SegmentFrame:
        """The segments where ``keep`` (N,) is true."""
        return SegmentFrame(self.m[keep], self.n[keep], self.heading[keep], self.y_e[keep],
                            self.weight[keep], self.offset[keep], self.weight_any[keep],
                            self.offset_rev[keep])


@dataclass(frozen=True)
class HypothesisVotes:
    """The votes of a frame's segments under a set of shape hypotheses, all (E, N).

    Attributes
    ----------
    d, phi : array
        The (d, phi) vote of each segment through the piece it lies on.
    ok : array bool
        Whether that vote exists (an arc the segment cannot lie on: no).
    use : array bool
        Whether the hypothesis speaks about the segment through a (d, phi) vote: False beyond
        the end of an entered curve.
    phi_exit, res_exit : array
        The votes through the straight after an entered curve (``on_exit``), which runs
        across the view: its direction fixes phi, and where the line lies tests the
        hypothesis's change point, not d (``res_exit``: the line's distance from where the
        hypothesis puts it, m).
    on_exit : array bool
        Whether the segment lies on that straight (it then votes at any heading).
    """

    d: FloatArray
    phi: FloatArray
    ok: NDArray[np.bool_]
    use: NDArray[np.bool_]
    phi_exit: FloatArray
    res_exit: FloatArray
    on_exit: NDArray[np.bool_]


class ShapeTable:
    """The lane pieces of a set of road-shape hypotheses, computed once (they do not change
    between frames): for hypothesis h, curvature k1[h] up to arc length lc[h] ahead (``inf``:
    no change), k2[h] beyond.

    Rows 0..U-1 of the piece table are the distinct first pieces (starting at the robot's foot
    point, heading 0), rows U + h the second piece of hypothesis h (starting at the change
    point), rows U + H + h the straight after the curve hypothesis h enters (``curve_angle``
    after its change point; only for hypotheses whose second piece is a curve). A straight
    piece votes through ``a`` = nu . P0 and cos h0, an arc through its edge circle's centre
    C, 1 / k and sign(k). The straight after a quarter turn runs across the view: there a
    segment's offset says where the line lies along the lane, not d, so it votes phi and a
    residual instead (``evaluate``).
    """

    def __init__(self, k1: FloatArray, k2: FloatArray, lc: FloatArray,
                 curve_angle: float = math.inf) -> None:
        self.k1, self.k2, self.lc = (np.asarray(a, np.float64) for a in (k1, k2, lc))
        self.curve_angle = float(curve_angle)
        self.pieces, self.first = np.unique(self.k1, return_inverse=True)
        U, H = len(self.pieces), len(self.k1)
        self.change = np.isfinite(self.lc)
        # the second piece starts where the first ends, at arc length lc along the centre line
        lcf = np.where(self.change, self.lc, 0.0)
        k1s = np.where(self.k1 == 0.0, 1.0, self.k1)
        h0 = self.k1 * lcf
        p0x = np.where(self.k1 == 0.0, lcf, np.sin(h0) / k1s)
        p0y = np.where(self.k1 == 0.0, 0.0, (1.0 - np.cos(h0)) / k1s)
        k2c = np.where(self.change, self.k2, 0.0)
        # the third piece: the straight where an entered curve ends, curve_angle further on
        # (rotating P0 about the curve's centre C = P0 + nu / k2)
        self.exits = self.change & (k2c != 0.0) & math.isfinite(self.curve_angle)
        k2s = np.where(k2c == 0.0, 1.0, k2c)
        turn = np.where(self.exits, np.sign(k2s) * min(self.curve_angle, 2 * math.pi), 0.0)
        ccx, ccy = p0x - np.sin(h0) / k2s, p0y + np.cos(h0) / k2s
        ct, st = np.cos(turn), np.sin(turn)
        p1x = ccx + ct * (p0x - ccx) - st * (p0y - ccy)
        p1y = ccy + st * (p0x - ccx) + ct * (p0y - ccy)
        k = np.concatenate([self.pieces, k2c, np.zeros(H)])
        h0 = np.concatenate([np.zeros(U), h0, h0 + turn])
        p0x, p0y = np.concatenate([np.zeros(U), p0x, p1x]), np.concatenate([np.zeros(U), p0y, p1y])
        self.line = k == 0.0
        ks = np.where(self.line, 1.0, k)
        nux, nuy = -np.sin(h0), np.cos(h0)  # the piece's left normal at its start
        self.h0 = h0
        self.a = nux * p0x + nuy * p0y  # straight: the edge is nu . X = a + y_e
        self.line_ok = nuy > 1e-6
        self.cos_h0 = np.where(self.line_ok, nuy, 1e-6)
        self.cx, self.cy = p0x + nux / ks, p0y + nuy / ks  # arc: centre C = P0 + nu / k
        self._p0x, self._p0y = p0x, p0y
        self.inv_k, self.sign_k = 1.0 / ks, np.sign(ks)

    def votes(self, sf: SegmentFrame, idx: NDArray[np.int64],
              ref: tuple[float, float] | None = None
              ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """Votes (d, phi) and validity, (E, N), of the segments under hypotheses ``idx`` (E,).

        Which piece a segment lies on is decided from its position along the lane seen from
        ``ref`` = (d, phi) (the predicted pose) when given, else from its own first-piece vote.
        A segment beyond the end of an entered curve (``votes_in_range``) is not valid.
        """
        d, phi, ok, use = self.votes_in_range(sf, idx, ref)
        return d, phi, ok & use

    def votes_in_range(self, sf: SegmentFrame, idx: NDArray[np.int64],
                       ref: tuple[float, float] | None = None
                       ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
        """As ``votes``, plus ``use`` (E, N): False for the segments that lie beyond the end
        of the curve a hypothesis enters (``curve_angle`` after its change point, seen from
        ``ref``): they do not vote (d, phi) (``evaluate`` gives their votes through the
        straight after the curve)."""
        v = self.evaluate(sf, idx, ref)
        return v.d, v.phi, v.ok, v.use

    def evaluate(self, sf: SegmentFrame, idx: NDArray[np.int64],
                 ref: tuple[float, float] | None = None) -> HypothesisVotes:
        """All votes of the segments under hypotheses ``idx`` (E,) (see ``HypothesisVotes``).

        The straight after an entered curve is used only with ``ref`` (a segment is placed on
        it from the predicted pose).
        """
        U, H = len(self.pieces), len(self.k1)
        pieces, rows = np.unique(self.first[idx], return_inverse=True)  # first pieces used
        d1u, phi1u, ok1u = self._eval(sf, pieces)
        d, phi, ok = d1u[rows], phi1u[rows], ok1u[rows]
        use = np.ones(d.shape, bool)
        on_exit = np.zeros(d.shape, bool)
        phi_exit, res_exit = np.zeros(d.shape), np.zeros(d.shape)
        out = HypothesisVotes(d, phi, ok, use, phi_exit, res_exit, on_exit)
        pos = np.flatnonzero(self.change[idx])
        if len(pos) == 0:
            return out
        h = idx[pos]
        d2, phi2, ok2 = self._eval(sf, U + h)
        if ref is None:
            along = arc_position(d[pos], phi[pos], sf.m, self.k1[h][:, None])
        else:
            first, at = np.unique(self.first[h], return_inverse=True)
            ku = self.pieces[first][:, None]
            along = arc_position(np.full_like(ku, ref[0]), np.full_like(ku, ref[1]), sf.m,
                                 ku)[at]
        on1 = along <= self.lc[h][:, None]  # the segment lies on the first piece
        d[pos] = np.where(on1, d[pos], d2)
        phi[pos] = np.where(on1, phi[pos], phi2)
        ok[pos] = np.where(on1, ok[pos], ok2)
        if ref is not None and math.isfinite(self.curve_angle):
            enter = np.flatnonzero(~self.line[U + h])  # hypotheses whose second piece is a curve
            if len(enter):
                r = U + h[enter]
                # angle the curve has turned at each segment's foot point, about its centre C
                c, s_ = math.cos(ref[1]), math.sin(ref[1])
                qx = c * sf.m[:, 0] - s_ * sf.m[:, 1]
                qy = ref[0] + s_ * sf.m[:, 0] + c * sf.m[:, 1]
                cx, cy = self.cx[r][:, None], self.cy[r][:, None]
                v0x, v0y = self._p0x[r][:, None] - cx, self._p0y[r][:, None] - cy  # P0 - C
                vx, vy = qx - cx, qy - cy
                turned = np.arctan2(v0x * vy - v0y * vx, v0x * vx + v0y * vy) * \
                    self.sign_k[r][:, None]
                e = pos[enter]
                on_exit[e] = ~on1[enter] & (turned > self.curve_angle)
                phi_exit[e], res_exit[e] = self._exit(sf, U + H + h[enter], ref[0])
                use[e] &= ~on_exit[e]
        return out

    def _exit(self, sf: SegmentFrame, rows: NDArray[np.int64], d_ref: float
              ) -> tuple[FloatArray, FloatArray]:
        """(phi, residual), (R, N), of the segments on the exit straights ``rows``.

        A segment is only known up to its direction's sign: phi = h0 - heading modulo pi (|phi|
        < pi / 2), and when that reverses the segment along the piece its normal and paint
        side reverse too (``SegmentFrame.offset_rev``). The edge nu . X = a + y_e then reads
        cos(h0) d = a + offset, and its residual at d_ref is the line's distance from where
        the hypothesis puts it (for a quarter turn, cos h0 = 0: d does not enter).
        """
        s = self.h0[rows][:, None] - sf.heading
        turns = np.rint(s / np.pi)
        phi = s - np.pi * turns  # modulo pi
        rev = turns % 2 != 0  # the segment runs backwards along the piece
        offset = np.where(rev, sf.offset_rev, sf.offset)
        res = self.a[rows][:, None] + offset - np.cos(self.h0[rows])[:, None] * d_ref
        return phi, res

    def _eval(self, sf: SegmentFrame, rows: NDArray[np.int64]
              ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """(d, phi, ok), (R, N), of the segments on their edges of pieces ``rows`` (R,)."""
        line = self.line[rows]
        if line.all():
            return self._line(sf, rows)
        if not line.any():
            return self._arc(sf, rows)
        R, N = len(rows), len(sf.heading)
        d, phi, ok = np.empty((R, N)), np.empty((R, N)), np.empty((R, N), bool)
        d[line], phi[line], ok[line] = self._line(sf, rows[line])
        d[~line], phi[~line], ok[~line] = self._arc(sf, rows[~line])
        return d, phi, ok

    def _line(self, sf: SegmentFrame, rows: NDArray[np.int64]
              ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        # the robot at (0, d) with heading phi = h0 - heading sees the segment's middle at
        # X = (0, d) + R(phi) m, and nu . R(phi) m = n . m (the segment's offset along its own
        # normal), so nu . X = a + y_e gives d = (a + y_e - n . m) / cos h0
        d = (self.a[rows][:, None] + sf.offset) / self.cos_h0[rows][:, None]
        ok = np.empty(d.shape, bool)
        ok[...] = self.line_ok[rows][:, None]
        return d, wrap(self.h0[rows][:, None] - sf.heading), ok

    def _arc(self, sf: SegmentFrame, rows: NDArray[np.int64]
             ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        # the edge is a circle of signed radius 1/k - y_e about C, whose centre is seen at
        # C_r = m + rho n; rotating C_r onto C - (0, d) gives (d, phi)
        cx, cy = self.cx[rows][:, None], self.cy[rows][:, None]
        rho = self.inv_k[rows][:, None] - sf.y_e
        crx, cry = sf.m[:, 0] + rho * sf.n[:, 0], sf.m[:, 1] + rho * sf.n[:, 1]
        under = crx * crx + cry * cry - cx * cx
        ay = self.sign_k[rows][:, None] * np.sqrt(np.maximum(under, 0.0))  # C - (0, d) = (cx, ay)
        # phi: the angle from C_r to C - (0, d), as atan2(cross, dot) (already in (-pi, pi])
        phi = np.arctan2(crx * ay - cry * cx, crx * cx + cry * ay)
        return cy - ay, phi, under >= 0.0


def wrap(a: FloatArray) -> FloatArray:
    """Angles (|a| < 3 pi) wrapped to [-pi, pi]."""
    return np.asarray(a - (2 * np.pi) * np.rint(a * (0.5 / np.pi)))


def arc_position(d: FloatArray, phi: FloatArray, m: FloatArray, k: FloatArray) -> FloatArray:
    """Arc length along the lane centre line (curvature k, from the robot's foot point) of the
    foot point of m seen from lane pose (d, phi)."""
    c, s = np.cos(phi), np.sin(phi)
    qx, qy = c * m[:, 0] - s * m[:, 1], d + s * m[:, 0] + c * m[:, 1]
    ks = np.where(k == 0.0, 1.0, k)
    ang = wrap(np.arctan2(qy - 1.0 / ks, qx) - np.arctan2(-1.0 / ks, 0.0))
    return np.where(k == 0.0, qx, ang / ks)


def shape_votes(sf: SegmentFrame, k1: FloatArray, k2: FloatArray, lc: FloatArray,
                ref: tuple[float, float] | None = None, curve_angle: float = math.inf
                ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Votes (d, phi) and validity, (H, N), of the segments under shape hypotheses (H,) each:
    curvature k1 up to arc length lc ahead (``inf``: no change), k2 beyond (see
    ``ShapeTable.votes``; a filter keeps its table instead of rebuilding it per frame)."""
    return ShapeTable(k1, k2, lc, curve_angle).votes(sf, np.arange(len(k1)), ref)
