"""The painted mat of a track: where the tape really is, as opposed to where the geometry says.

``Track.markings()`` paints the lines exactly where ``TrackGeometry`` puts them. A real mat
deviates: the yellow line sits a few millimetres off the road centre line, the other lane is a
little wider or narrower, its white line has its own width, the dashes start anywhere, and on
Duckietown's curve tiles the inner corner carries a white quarter-disc. ``Mat`` is that mat
(the camera's ``TrackLike``: ``markings()`` and ``bounds()``); the track's lane pose, the ground
truth, still refers to the geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fepilot.sim.track import ARC_PIECE_RAD, Marking, Track


@dataclass(frozen=True)
class Paint:
    """How the tape deviates from the track's geometry (all lengths in metres).

    Attributes
    ----------
    yellow_offset : float
        Painted centre of the yellow line minus the road centre line, left of the driving
        direction positive.
    other_lane_offset : float
        Painted free width of the left (other) lane minus ``TrackGeometry.lane_width``: moves
        the left white line outwards.
    other_white_width : float or None
        Width of the left white line; None: ``TrackGeometry.white_width``.
    dash_phase : float
        Start of the first full yellow dash, as a fraction of the period dash_on + dash_off,
        in [0, 1).
    inner_discs : bool
        Fill the inside of every corner with a white quarter-disc up to the inner white line
        (Duckietown's curve tiles).
    """

    yellow_offset: float = 0.0
    other_lane_offset: float = 0.0
    other_white_width: float | None = None
    dash_phase: float = 0.0
    inner_discs: bool = False

    def __post_init__(self) -> None:
        for name in ("yellow_offset", "other_lane_offset", "dash_phase"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Paint.{name} must be finite")
        if not 0.0 <= self.dash_phase < 1.0:
            raise ValueError(f"Paint.dash_phase must be in [0, 1), got {self.dash_phase!r}")
        w = self.other_white_width
        if w is not None and not (math.isfinite(w) and w > 0):
            raise ValueError(f"Paint.other_white_width must be positive, got {w!r}")


class Mat:
    """The painted floor of ``track`` (what the camera renders), see the module docstring.

    With the default ``Paint()`` the markings are exactly ``track.markings()``.

    Parameters
    ----------
    track : Track
    paint : Paint, optional
    """

    def __init__(self, track: Track, paint: Paint | None = None) -> None:
        self.track = track
        self.paint = paint or Paint()
        g, p = track.geometry, self.paint
        inner = 0.5 * g.yellow_width + g.lane_width
        if abs(p.yellow_offset) + 0.5 * g.yellow_width >= inner or \
                inner + p.other_lane_offset <= 0.5 * g.yellow_width + abs(p.yellow_offset):
            raise ValueError("Paint: the yellow line would overlap a white line")
        self._markings = self._paint()

    def markings(self) -> list[Marking]:
        """The painted polygons (convex, counter-clockwise), white lines first."""
        return list(self._markings)

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over the white polygons, m."""
        pts = np.concatenate([m.polygon for m in self._markings if m.color == "white"])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def road_polygons(self, margin: float) -> list[NDArray[np.float64]]:
        """Convex polygons covering the road surface: both lanes and lines, plus ``margin``
        beyond each outer edge of the white lines (clamped at the corners' centres)."""
        tr, g, p = self.track, self.track.geometry, self.paint
        inner = 0.5 * g.yellow_width + g.lane_width
        left_w = g.white_width if p.other_white_width is None else p.other_white_width
        e_lo = -(inner + g.white_width + margin)
        e_hi = inner + p.other_lane_offset + left_w + margin
        out: list[NDArray[np.float64]] = []
        for i in range(len(tr.L)):
            k = float(tr.k[i])
            lo = max(e_lo, 1.0 / k) if k < 0 else e_lo  # no farther than the arc's centre
            hi = min(e_hi, 1.0 / k) if k > 0 else e_hi
            out += [m.polygon for m in tr.band(float(tr.s0[i]), float(tr.s0[i] + tr.L[i]),
                                               lo, hi, "white")]
        return out

    # ------------------------------------------------------------------ painting
    def _paint(self) -> list[Marking]:
        tr, g, p = self.track, self.track.geometry, self.paint
        inner = 0.5 * g.yellow_width + g.lane_width
        left = inner + p.other_lane_offset
        left_w = g.white_width if p.other_white_width is None else p.other_white_width
        out: list[Marking] = []
        for e_lo, e_hi in ((-inner - g.white_width, -inner), (left, left + left_w)):
            for i in range(len(tr.L)):
                out += tr.band(float(tr.s0[i]), float(tr.s0[i] + tr.L[i]), e_lo, e_hi, "white")
        if p.inner_discs:
            out += self._discs(inner, left)
        period = g.dash_on + g.dash_off
        start = p.dash_phase * period
        y_lo, y_hi = p.yellow_offset - 0.5 * g.yellow_width, p.yellow_offset + 0.5 * g.yellow_width
        if start > 0.0 and start - period + g.dash_on > 0.0:  # the tail of the dash before s = 0
            out += tr.band(0.0, min(start - period + g.dash_on, tr.length), y_lo, y_hi, "yellow")
        for s_a in np.arange(start, tr.length, period):
            s_b = min(float(s_a) + g.dash_on, tr.length)
            out += tr.band(float(s_a), s_b, y_lo, y_hi, "yellow")
        return out

    def _discs(self, inner: float, left: float) -> list[Marking]:
        """White quarter-discs inside the corners, from the arc centre to the road-side edge
        of the inner white line (triangles of at most 5 degrees)."""
        tr = self.track
        out: list[Marking] = []
        for i in range(len(tr.L)):
            c = tr.arc_centre(i)
            if c is None:
                continue
            k = float(tr.k[i])
            e_edge = left if k > 0 else -inner  # the inner line is on the side of the centre
            n = max(1, math.ceil(abs(k) * float(tr.L[i]) / ARC_PIECE_RAD))
            s = np.linspace(float(tr.s0[i]), float(tr.s0[i] + tr.L[i]), n + 1)
            rim = tr._point_in_piece(i, s, e_edge)
            for m in range(n):
                tri = np.array([c, rim[m], rim[m + 1]])
                v1, v2 = tri[1] - tri[0], tri[2] - tri[0]
                if v1[0] * v2[1] - v1[1] * v2[0] < 0:  # make it counter-clockwise
                    tri = tri[[0, 2, 1]]
                out.append(Marking("white", tri))
        return out
