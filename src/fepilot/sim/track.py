"""Track geometry: the paper's loop and a long straight road, with the lane pose of any pose.

A track is a road centre line (the middle of the yellow dashed line) made of straight pieces
and circular arcs, traversed in the driving direction. The robot drives in the right lane
(right-hand traffic). With ``e`` the signed lateral offset from the road centre line (positive
to the left of the driving direction), the right-lane centre line lies at
``e = -(yellow_width / 2 + lane_width / 2)`` and the lane pose is, as in Duckietown,

- ``d``: lateral deviation from the right-lane centre line, positive to the left (m);
- ``phi``: heading error, the robot's heading minus the road direction, counter-clockwise
  positive, wrapped to [-pi, pi) (rad).

The exact geometry (``TrackGeometry`` defaults) is documented in docs/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from itertools import pairwise
from typing import Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.config import check_keys

FloatArray = NDArray[np.float64]

#: Arc pieces of a marking polygon span at most this angle (rad), so every polygon is convex.
ARC_PIECE_RAD = math.radians(5.0)


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi)."""
    return np.asarray((np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(frozen=True)
class TrackGeometry:
    """Cross-section and layout of the road (all lengths in metres).

    Attributes
    ----------
    lane_width : float
        Free width of one lane, between the inner edges of its yellow and white lines.
    white_width : float
        Width of the solid white outer lines.
    yellow_width : float
        Width of the dashed yellow centre line.
    dash_on, dash_off : float
        Length of a yellow dash and of the gap after it, along the road centre line.
    corner_radius : float
        Radius of the road centre line in the loop's corners.
    outer_size : tuple of float
        (x extent, y extent) of the loop, measured over the outer edges of the outer white lines.
    """

    lane_width: float = 0.21
    white_width: float = 0.048
    yellow_width: float = 0.024
    dash_on: float = 0.1
    dash_off: float = 0.1
    corner_radius: float = 0.30
    outer_size: tuple[float, float] = (2.42, 1.83)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "outer_size":
                continue
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"TrackGeometry.{f.name} must be a positive number, got {value!r}")
        if len(self.outer_size) != 2 or min(self.outer_size) <= 0:
            raise ValueError(f"TrackGeometry.outer_size must be two positive numbers, "
                             f"got {self.outer_size!r}")
        if self.corner_radius <= self.half_road:
            raise ValueError(
                f"TrackGeometry.corner_radius ({self.corner_radius}) must exceed the road's "
                f"half width ({self.half_road:.3f})"
            )
        inner = [s - 2 * (self.half_road + self.corner_radius) for s in self.outer_size]
        if min(inner) < 0:
            raise ValueError("TrackGeometry.outer_size is too small for the corner radius")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrackGeometry:
        """Build from a mapping; an unknown key is an error that names it."""
        check_keys(cls, data)
        values = dict(data)
        if "outer_size" in values:
            values["outer_size"] = tuple(float(v) for v in values["outer_size"])
        return cls(**values)

    @property
    def lane_offset(self) -> float:
        """Lateral offset of the right-lane centre line from the road centre line (< 0), m."""
        return -(0.5 * self.yellow_width + 0.5 * self.lane_width)

    @property
    def half_road(self) -> float:
        """Half width of the road over the outer edges of the white lines, m."""
        return 0.5 * self.yellow_width + self.lane_width + self.white_width


@dataclass(frozen=True)
class Marking:
    """One painted ground polygon: a convex polygon in world metres, vertices counter-clockwise.

    Attributes
    ----------
    color : "white" or "yellow"
    polygon : array (K, 2)
    """

    color: Literal["white", "yellow"]
    polygon: FloatArray


@dataclass(frozen=True)
class LanePose:
    """The lane pose of one pose (floats) or of many (arrays of equal shape).

    Attributes
    ----------
    d : float or array
        Lateral deviation from the right-lane centre line, left positive, m.
    phi : float or array
        Heading error, counter-clockwise positive, rad in [-pi, pi).
    curvature : float or array
        Signed curvature of the right-lane centre line there (left turn positive), 1/m.
    segment : str or array of str
        ``"straight"`` or ``"curve"``.
    s : float or array
        Arc length along the road centre line from the track's start, m.
    index : int or array of int
        Index of the track piece.
    """

    d: Any
    phi: Any
    curvature: Any
    segment: Any
    s: Any
    index: Any


class Track:
    """A road made of straight pieces and circular arcs (see the module docstring).

    Parameters
    ----------
    pieces : sequence of (length, curvature)
        Pieces of the road centre line in driving order (m, 1/m; left turns positive).
    start : (x, y, heading)
        Where the road centre line starts, world metres and rad.
    closed : bool
        Whether the last piece ends where the first starts.
    geometry : TrackGeometry
    name : str
    """

    def __init__(
        self,
        pieces: list[tuple[float, float]],
        start: tuple[float, float, float],
        closed: bool,
        geometry: TrackGeometry,
        name: str,
    ) -> None:
        if not pieces:
            raise ValueError("a track needs at least one piece")
        self.geometry = geometry
        self.name = name
        self.closed = closed
        self.L = np.array([p[0] for p in pieces], dtype=np.float64)  # (S,)
        self.k = np.array([p[1] for p in pieces], dtype=np.float64)  # (S,)
        if np.any(self.L <= 0):
            raise ValueError("track pieces must have positive length")
        self.s0 = np.concatenate([[0.0], np.cumsum(self.L)[:-1]])  # (S,)
        self.length = float(np.sum(self.L))
        p0 = np.zeros((len(pieces), 2))
        h0 = np.zeros(len(pieces))
        x, y, h = start
        for i in range(len(pieces)):  # construction only: a handful of pieces
            p0[i], h0[i] = (x, y), h
            (x, y), h = self._advance(np.array([x, y]), h, self.L[i], self.k[i])
        self.p0, self.h0 = p0, h0
        self._scalar_pieces = [  # per-piece constants for the scalar fast path of lane_pose
            (float(p0[i, 0]), float(p0[i, 1]), float(h0[i]), float(self.L[i]), float(self.k[i]))
            for i in range(len(pieces))
        ]
        if closed and (math.hypot(x - start[0], y - start[1]) > 1e-9
                       or abs(float(wrap_angle(h - start[2]))) > 1e-9):
            raise ValueError("the pieces of a closed track do not close")

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _advance(p: FloatArray, h: float, t: float, k: float) -> tuple[FloatArray, float]:
        if k == 0.0:
            return p + t * np.array([math.cos(h), math.sin(h)]), h
        return (
            p + np.array([math.sin(h + k * t) - math.sin(h), math.cos(h) - math.cos(h + k * t)])
            / k,
            h + k * t,
        )

    @classmethod
    def loop(cls, geometry: TrackGeometry | None = None, clockwise: bool = False) -> Track:
        """The paper's loop: a rounded rectangle of outer size 1.83 m x 2.42 m.

        The x extent is 2.42 m and the y extent 1.83 m; the world origin is the lower-left corner
        of the bounding box of the outer white lines. Counter-clockwise driving (the default)
        puts the robot's right lane on the outside; ``clockwise=True`` on the inside. The road
        starts at the left end of the bottom straight (counter-clockwise) or its right end.
        """
        g = geometry or TrackGeometry()
        R = g.corner_radius
        W, H = g.outer_size
        lx = W - 2 * (g.half_road + R)  # bottom/top straight length
        ly = H - 2 * (g.half_road + R)  # left/right straight length
        sign = -1.0 if clockwise else 1.0
        arc = (0.5 * math.pi * R, sign / R)
        pieces = [(lx, 0.0), arc, (ly, 0.0), arc, (lx, 0.0), arc, (ly, 0.0), arc]
        x0 = g.half_road + R + (lx if clockwise else 0.0)
        start = (x0, g.half_road, math.pi if clockwise else 0.0)
        return cls(pieces, start, True, g, "loop-cw" if clockwise else "loop")

    @classmethod
    def straight(cls, length_m: float, geometry: TrackGeometry | None = None) -> Track:
        """A straight two-lane road along +x whose right-lane centre line is the x axis."""
        if not (math.isfinite(length_m) and length_m > 0):
            raise ValueError(f"length_m must be positive, got {length_m!r}")
        g = geometry or TrackGeometry()
        return cls([(float(length_m), 0.0)], (0.0, -g.lane_offset, 0.0), False, g, "straight")

    # ------------------------------------------------------------------ queries
    @property
    def lane_width(self) -> float:
        """Free width of one lane, m (0.21 m)."""
        return self.geometry.lane_width

    def centre_point(self, s: ArrayLike, e: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        """Points at arc length ``s`` on the road centre line, offset ``e`` to the left.

        Returns (xy (..., 2), heading (...)). ``s`` wraps around on a closed track and is
        clamped to [0, length] on an open one.
        """
        s = np.asarray(s, dtype=np.float64)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.L) - 1)
        t, k, h0 = s - self.s0[i], self.k[i], self.h0[i]
        h = h0 + k * t  # heading along a circular arc grows linearly with arc length
        ks = np.where(k == 0.0, 1.0, k)
        dx = np.where(k == 0.0, t * np.cos(h0), (np.sin(h) - np.sin(h0)) / ks)
        dy = np.where(k == 0.0, t * np.sin(h0), (np.cos(h0) - np.cos(h)) / ks)
        e = np.asarray(e, dtype=np.float64)
        xy = np.stack([self.p0[i, 0] + dx - e * np.sin(h), self.p0[i, 1] + dy + e * np.cos(h)], -1)
        return xy, h

    def curvature_at(self, s: ArrayLike) -> FloatArray:
        """The curvature (1/m, left turns positive) of the right lane's centre line at road
        station ``s`` (wrapped on a closed track, clamped on an open one)."""
        s = np.asarray(s, dtype=np.float64)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.L) - 1)
        k = self.k[i]
        return np.asarray(k / (1.0 - self.geometry.lane_offset * k), dtype=np.float64)

    def pose_at(self, s: float, d: float = 0.0, phi: float = 0.0) -> tuple[float, float, float]:
        """The world pose (x, y, theta) with lane pose (d, phi) at station ``s``."""
        xy, h = self.centre_point(s, self.geometry.lane_offset + d)
        return float(xy[0]), float(xy[1]), float(wrap_angle(h + phi))

    def start_pose(self) -> tuple[float, float, float]:
        """On the right-lane centre line at the start of the road, aligned with it."""
        return self.pose_at(0.0)

    @overload
    def lane_pose(self, x: float, y: float, theta: float) -> LanePose: ...
    @overload
    def lane_pose(self, x: ArrayLike, y: ArrayLike, theta: ArrayLike) -> LanePose: ...

    def lane_pose(self, x: Any, y: Any, theta: Any) -> LanePose:
        """Lane pose of world poses; floats give floats, arrays (any equal shape) give arrays.

        The reference is the nearest point of the road centre line (over all pieces at once).
        """
        if np.ndim(x) == 0 and np.ndim(y) == 0 and np.ndim(theta) == 0:
            return self._lane_pose_scalar(float(x), float(y), float(theta))
        x, y, theta = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (x, y, theta)))
        shape = x.shape
        px, py = x.reshape(-1, 1), y.reshape(-1, 1)  # (N, 1) against pieces (S,)
        k, L, h0 = self.k, self.L, self.h0
        x0, y0 = self.p0[:, 0], self.p0[:, 1]
        line = k == 0.0
        ks = np.where(line, 1.0, k)
        # straight pieces: orthogonal projection clamped to the piece
        t_line = np.clip((px - x0) * np.cos(h0) + (py - y0) * np.sin(h0), 0.0, L)
        # arcs: angle around the centre c = p0 + n0 / k, measured from the start, clamped
        cx, cy = x0 - np.sin(h0) / ks, y0 + np.cos(h0) / ks
        a = np.arctan2(py - cy, px - cx) - np.arctan2(y0 - cy, x0 - cx)
        t_arc = np.clip(wrap_angle(np.sign(ks) * a) / np.abs(ks), 0.0, L)
        t = np.where(line, t_line, t_arc)  # (N, S)
        h = h0 + k * t
        fx = np.where(line, x0 + t * np.cos(h0), x0 + (np.sin(h) - np.sin(h0)) / ks)
        fy = np.where(line, y0 + t * np.sin(h0), y0 + (np.cos(h0) - np.cos(h)) / ks)
        dist2 = (px - fx) ** 2 + (py - fy) ** 2
        j = np.argmin(dist2, axis=1)  # (N,) nearest piece
        rows = np.arange(len(j))
        hj, tj, kj = h[rows, j], t[rows, j], k[j]
        e = -(px[:, 0] - fx[rows, j]) * np.sin(hj) + (py[:, 0] - fy[rows, j]) * np.cos(hj)
        off = self.geometry.lane_offset
        d = e - off  # lateral deviation from the right-lane centre line, left positive
        phi = wrap_angle(theta.reshape(-1) - hj)
        curvature = kj / (1.0 - off * kj)  # curvature of the parallel curve at offset `off`
        segment = np.where(kj == 0.0, "straight", "curve")
        s = self.s0[j] + tj
        return LanePose(d.reshape(shape), phi.reshape(shape), curvature.reshape(shape),
                        segment.reshape(shape), s.reshape(shape), j.reshape(shape))

    def _lane_pose_scalar(self, x: float, y: float, theta: float) -> LanePose:
        # The same construction as the array path, for one pose in plain floats: the control
        # loop calls it every period, where numpy's per-call overhead dominates.
        best = (math.inf, 0, 0.0, 0.0, 0.0, 0.0)
        for i, (x0, y0, h0, L, k) in enumerate(self._scalar_pieces):
            if k == 0.0:
                t = min(max((x - x0) * math.cos(h0) + (y - y0) * math.sin(h0), 0.0), L)
                h, fx, fy = h0, x0 + t * math.cos(h0), y0 + t * math.sin(h0)
            else:
                cx, cy = x0 - math.sin(h0) / k, y0 + math.cos(h0) / k
                a = math.atan2(y - cy, x - cx) - math.atan2(y0 - cy, x0 - cx)
                a = (math.copysign(1.0, k) * a + math.pi) % (2 * math.pi) - math.pi
                t = min(max(a / abs(k), 0.0), L)
                h = h0 + k * t
                fx = x0 + (math.sin(h) - math.sin(h0)) / k
                fy = y0 + (math.cos(h0) - math.cos(h)) / k
            dist2 = (x - fx) ** 2 + (y - fy) ** 2
            if dist2 < best[0]:
                best = (dist2, i, t, h, fx, fy)
        _, j, t, h, fx, fy = best
        k = self._scalar_pieces[j][4]
        off = self.geometry.lane_offset
        e = -(x - fx) * math.sin(h) + (y - fy) * math.cos(h)
        phi = (theta - h + math.pi) % (2 * math.pi) - math.pi
        return LanePose(e - off, phi, k / (1.0 - off * k), "straight" if k == 0.0 else "curve",
                        float(self.s0[j]) + t, j)

    # ------------------------------------------------------------------ drawing
    def markings(self) -> list[Marking]:
        """The painted lines as convex ground polygons (see docs/simulator.md, "Markings").

        White: the two solid outer lines, one quadrilateral per straight piece and one per arc
        step of at most 5 degrees. Yellow: dashes of ``dash_on`` every ``dash_on + dash_off``
        along the road centre line from s = 0, split the same way on arcs.
        """
        g = self.geometry
        out: list[Marking] = []
        inner = 0.5 * g.yellow_width + g.lane_width
        for e_lo, e_hi in ((-inner - g.white_width, -inner), (inner, inner + g.white_width)):
            for i in range(len(self.L)):
                out += self._band(self.s0[i], self.s0[i] + self.L[i], e_lo, e_hi, "white")
        period = g.dash_on + g.dash_off
        for s_a in np.arange(0.0, self.length, period):
            s_b = min(s_a + g.dash_on, self.length)
            cuts = [s_a, *[b for b in self.s0 if s_a < b < s_b], s_b]
            for lo, hi in pairwise(cuts):
                out += self._band(lo, hi, -0.5 * g.yellow_width, 0.5 * g.yellow_width, "yellow")
        return out

    def band(self, s_a: float, s_b: float, e_lo: float, e_hi: float,
             color: Literal["white", "yellow"]) -> list[Marking]:
        """The paint between stations ``s_a < s_b`` (within one piece, or split at the piece
        boundaries between them) and lateral offsets ``e_lo < e_hi`` from the road centre line
        (left positive), as convex quadrilaterals of at most 5 degrees of arc each."""
        if not (s_a < s_b and e_lo < e_hi):
            raise ValueError("Track.band needs s_a < s_b and e_lo < e_hi")
        cuts = [s_a, *[float(b) for b in self.s0 if s_a < b < s_b], s_b]
        out: list[Marking] = []
        for lo, hi in pairwise(cuts):
            out += self._band(lo, hi, e_lo, e_hi, color)
        return out

    def arc_centre(self, index: int) -> tuple[float, float] | None:
        """Centre (x, y) of the circle of piece ``index``, None for a straight piece."""
        k, h0 = float(self.k[index]), float(self.h0[index])
        if k == 0.0:
            return None
        return (float(self.p0[index, 0]) - math.sin(h0) / k,
                float(self.p0[index, 1]) + math.cos(h0) / k)

    def _band(self, s_a: float, s_b: float, e_lo: float, e_hi: float,
              color: Literal["white", "yellow"]) -> list[Marking]:
        i = int(np.clip(np.searchsorted(self.s0, 0.5 * (s_a + s_b), side="right") - 1,
                        0, len(self.L) - 1))
        turn = abs(self.k[i]) * (s_b - s_a)  # angle swept by the band, rad
        n = 1 if self.k[i] == 0.0 else max(1, math.ceil(turn / ARC_PIECE_RAD))
        s = np.linspace(s_a, s_b, n + 1)  # all inside piece i: no wrap at the seam
        right = self._point_in_piece(i, s, e_lo)
        left = self._point_in_piece(i, s, e_hi)
        return [
            Marking(color, np.array([right[m], right[m + 1], left[m + 1], left[m]]))
            for m in range(n)
        ]

    def _point_in_piece(self, i: int, s: FloatArray, e: float) -> FloatArray:
        t, k, h0 = s - self.s0[i], self.k[i], self.h0[i]
        h = h0 + k * t
        if k == 0.0:
            dx, dy = t * math.cos(h0), t * math.sin(h0)
        else:
            dx, dy = (np.sin(h) - math.sin(h0)) / k, (math.cos(h0) - np.cos(h)) / k
        return np.stack([self.p0[i, 0] + dx - e * np.sin(h), self.p0[i, 1] + dy + e * np.cos(h)],
                        -1)

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all markings, m."""
        pts = np.concatenate([m.polygon for m in self.markings() if m.color == "white"])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
