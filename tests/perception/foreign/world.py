"""A Duckietown tile world, from its own specification: tiles, a closed route, paint, lane pose.

World frame: ``X`` east, ``Y`` north (m); headings counter-clockwise from east (rad). The map
is a grid of square tiles of side ``RoadSpec.tile``; cell ``(row, col)`` spans
``X in [col T, (col + 1) T]``, ``Y in [row T, (row + 1) T]``.

A map is written as a *route*: the kinds of the road tiles met along the loop, ``S``
(straight), ``L`` (quarter circle turning left), ``R`` (turning right), from a start cell and
heading. A curve is a quarter circle about the tile's inner corner (the corner on the turning
side of the entry edge); the road centre line (yellow) runs at radius ``T / 2``.

Road coordinates of a point in a road tile, for a direction of travel: ``lat`` (m, left of
the yellow centre line positive) and ``a`` (m, arc length along the centre line from the
tile's entry edge). The robot drives in the right lane, whose centre is at
``lat = -RoadSpec.lane_offset``; ``d = lat + lane_offset`` (Duckietown's convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Unit vectors of the four grid headings: east, north, west, south.
HEADINGS: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))

#: Closed loops, as (route, start cell (row, col), start heading index), all counter-clockwise.
MAPS: dict[str, tuple[str, tuple[int, int], int]] = {
    "loop3x4": ("SSLSLSSLSL", (0, 1), 0),
    "loop4x5": ("SSSLSSLSSSLSSL", (0, 1), 0),
    "sbend4x5": ("SSSLSSLSLRSLSL", (0, 1), 0),  # a notch in the top edge: left-right S-bend
}


@dataclass(frozen=True)
class RoadSpec:
    """Paint geometry of the road (Duckietown's appearance specification, as parameters).

    Attributes
    ----------
    tile : float
        Tile side, m.
    lane_width : float
        Width of one lane between the inner paint edges (white to yellow), m.
    white_width : float
        Width of the solid white outer lines, m.
    yellow_width : float
        Width of the dashed yellow centre line, m.
    dash_on, dash_off : float
        Length of a yellow dash and of the gap after it, along the centre line, m.
    dash_phase : float
        Arc length from a tile's entry edge to the start of its first dash, m.
    """

    tile: float = 0.585
    lane_width: float = 0.22
    white_width: float = 0.048
    yellow_width: float = 0.025
    dash_on: float = 0.08
    dash_off: float = 0.08
    dash_phase: float = 0.04

    def __post_init__(self) -> None:
        for name in ("tile", "lane_width", "white_width", "yellow_width", "dash_on", "dash_off"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"RoadSpec.{name} must be positive, got {v!r}")
        if not math.isfinite(self.dash_phase):
            raise ValueError("RoadSpec.dash_phase must be finite")
        if self.white_outer > 0.5 * self.tile + 1e-9:
            raise ValueError(
                f"the white lines ({self.white_outer:.4f} m from the centre) do not fit in a "
                f"tile of {self.tile} m")

    @property
    def lane_offset(self) -> float:
        """Distance from the yellow centre line to the centre of a lane, m."""
        return 0.5 * self.yellow_width + 0.5 * self.lane_width

    @property
    def white_centre(self) -> float:
        """Distance from the yellow centre line to the middle of a white line, m."""
        return 0.5 * self.yellow_width + self.lane_width + 0.5 * self.white_width

    @property
    def white_outer(self) -> float:
        """Distance from the yellow centre line to a white line's outer edge, m."""
        return self.white_centre + 0.5 * self.white_width


@dataclass(frozen=True)
class Tile:
    """One road tile as met along a direction of travel.

    Attributes
    ----------
    cell : (int, int)
        (row, col) of the tile.
    heading : int
        Index into ``HEADINGS`` of the direction of travel on entry.
    turn : int
        0 straight, +1 left (counter-clockwise), -1 right.
    """

    cell: tuple[int, int]
    heading: int
    turn: int

    @property
    def exit_heading(self) -> int:
        return (self.heading + self.turn) % 4

    def frame(self, T: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Entry-edge midpoint ``m``, travel direction ``e`` and left normal ``n`` (world)."""
        row, col = self.cell
        e = np.array(HEADINGS[self.heading], dtype=np.float64)
        n = np.array([-e[1], e[0]])
        centre = np.array([(col + 0.5) * T, (row + 0.5) * T])
        return centre - 0.5 * T * e, e, n

    def corner(self, T: float) -> FloatArray:
        """Centre of the quarter circle of a curve tile (its inner corner)."""
        m, _, n = self.frame(T)
        return m + self.turn * 0.5 * T * n

    def road_coords(self, X: FloatArray, Y: FloatArray, T: float) -> tuple[FloatArray, FloatArray]:
        """Road coordinates ``(lat, a)`` (m) of world points, for this direction of travel.

        ``lat`` is left of the centre line positive; ``a`` the arc length along the centre
        line from the entry edge (outside ``[0, length]`` for points beyond the tile).
        """
        m, e, n = self.frame(T)
        if self.turn == 0:
            dx, dy = X - m[0], Y - m[1]
            return dx * n[0] + dy * n[1], dx * e[0] + dy * e[1]
        c = self.corner(T)
        qx, qy = X - c[0], Y - c[1]
        r = np.hypot(qx, qy)
        s0 = (m - c) / (0.5 * T)  # unit radial direction at the entry edge
        # angle from the entry radius, measured in the turning direction
        alpha = np.arctan2(self.turn * (s0[0] * qy - s0[1] * qx), s0[0] * qx + s0[1] * qy)
        lat = self.turn * (0.5 * T - r)
        return lat, alpha * 0.5 * T

    def reversed(self) -> Tile:
        """The same tile driven the other way."""
        return Tile(self.cell, (self.exit_heading + 2) % 4, -self.turn)


def trace_route(route: str, start: tuple[int, int], heading: int) -> list[Tile]:
    """Tiles of a route string (``S``/``L``/``R``), checking that it closes on itself."""
    tiles: list[Tile] = []
    cell, h = start, heading
    for k, ch in enumerate(route):
        turn = {"S": 0, "L": 1, "R": -1}.get(ch)
        if turn is None:
            raise ValueError(f"route character {k} is {ch!r}; use S, L or R")
        t = Tile(cell, h, turn)
        tiles.append(t)
        h = t.exit_heading
        cell = (cell[0] + HEADINGS[h][1], cell[1] + HEADINGS[h][0])
    if (cell, h) != (start, heading):
        raise ValueError(f"route {route!r} does not close: ends at {cell} heading {h}")
    cells = [t.cell for t in tiles]
    if len(set(cells)) != len(cells):
        raise ValueError(f"route {route!r} visits a cell twice")
    rows = [c[0] for c in cells]
    cols = [c[1] for c in cells]
    shift = (-min(rows), -min(cols))
    return [Tile((t.cell[0] + shift[0], t.cell[1] + shift[1]), t.heading, t.turn) for t in tiles]


@dataclass(frozen=True)
class LanePiece:
    """A piece of a lane centre line: start point, start heading, length, curvature."""

    x0: float
    y0: float
    h0: float
    length: float
    kappa: float

    def at(self, s: float) -> tuple[float, float, float]:
        """Point and tangent heading at arc length ``s`` from the piece's start."""
        k = self.kappa
        if k == 0.0:
            return self.x0 + s * math.cos(self.h0), self.y0 + s * math.sin(self.h0), self.h0
        h = self.h0 + k * s
        return (self.x0 + (math.sin(h) - math.sin(self.h0)) / k,
                self.y0 - (math.cos(h) - math.cos(self.h0)) / k, h)


@dataclass(frozen=True)
class LanePose:
    """Ground truth of one pose: lane pose and where it is on the road."""

    d: float  # m, left of the right-lane centre positive
    phi: float  # rad, heading minus lane direction, counter-clockwise positive
    curvature: float  # 1/m of the lane centre at the projection, left turns positive
    segment: str  # "straight", "curve_left" or "curve_right"
    to_boundary: float  # m along the lane centre to the end of the current tile
    tile_index: int  # index of the tile in the direction's tile list
    s: float  # m, arc length of the projection along the lane centre from the route start


class World:
    """A map, its road paint and the lane of each direction of travel.

    Parameters
    ----------
    map_name : str
        A key of ``MAPS``, or a route string (then ``start`` and ``heading`` apply).
    road : RoadSpec
    """

    def __init__(self, map_name: str = "loop3x4", road: RoadSpec | None = None,
                 start: tuple[int, int] = (0, 1), heading: int = 0) -> None:
        self.road = road or RoadSpec()
        route, start, heading = MAPS.get(map_name, (map_name, start, heading))
        self.map_name = map_name
        self.route = route
        self.tiles = trace_route(route, start, heading)
        self.rows = 1 + max(t.cell[0] for t in self.tiles)
        self.cols = 1 + max(t.cell[1] for t in self.tiles)

    # ------------------------------------------------------------------ map
    @property
    def size(self) -> tuple[float, float]:
        """Extent of the tile grid (X, Y), m."""
        return self.cols * self.road.tile, self.rows * self.road.tile

    def ascii(self) -> str:
        """The map as text, north up: ``-``/``|`` straights, ``L``/``R`` curves, ``.`` none."""
        grid = [["." for _ in range(self.cols)] for _ in range(self.rows)]
        for t in self.tiles:
            ch = ("-" if t.heading % 2 == 0 else "|") if t.turn == 0 else "LR"[t.turn < 0]
            grid[t.cell[0]][t.cell[1]] = ch
        return "\n".join("".join(r) for r in reversed(grid))

    def direction_tiles(self, direction: str) -> list[Tile]:
        """Tiles in driving order: ``"ccw"`` along the route, ``"cw"`` against it."""
        if direction == "ccw":
            return list(self.tiles)
        if direction == "cw":
            return [t.reversed() for t in reversed(self.tiles)]
        raise ValueError(f"direction must be 'ccw' or 'cw', got {direction!r}")

    @cached_property
    def _cell_index(self) -> dict[tuple[int, int], int]:
        return {t.cell: i for i, t in enumerate(self.tiles)}

    def tile_at(self, x: float, y: float) -> int | None:
        """Index (route order) of the road tile containing a world point, else None."""
        T = self.road.tile
        return self._cell_index.get((math.floor(y / T), math.floor(x / T)))

    # ------------------------------------------------------------------ lanes
    def lane_pieces(self, direction: str) -> list[LanePiece]:
        """Centre line of the right lane, piece by piece, in driving order."""
        T, c = self.road.tile, self.road.lane_offset
        out = []
        for t in self.direction_tiles(direction):
            m, e, n = t.frame(T)
            p0 = m - c * n
            h0 = math.atan2(e[1], e[0])
            if t.turn == 0:
                out.append(LanePiece(p0[0], p0[1], h0, T, 0.0))
            else:
                R = 0.5 * T + c if t.turn > 0 else 0.5 * T - c
                out.append(LanePiece(p0[0], p0[1], h0, 0.5 * math.pi * R, t.turn / R))
        return out

    def lane_length(self, direction: str) -> float:
        """Length of the right lane's centre line around the loop, m."""
        return sum(p.length for p in self.lane_pieces(direction))

    def lane_pose(self, x: float, y: float, theta: float, direction: str) -> LanePose:
        """Ground-truth lane pose of a robot whose reference point is at (x, y), heading theta.

        Computed from the tile under the point: straight tiles by projection on the tile's
        axis, curve tiles from the distance to the tile's inner corner.
        """
        T, c = self.road.tile, self.road.lane_offset
        i = self.tile_at(x, y)
        if i is None:
            raise ValueError(f"({x:.3f}, {y:.3f}) is not on a road tile")
        tiles = self.direction_tiles(direction)
        k = i if direction == "ccw" else len(tiles) - 1 - i
        t = tiles[k]
        pieces = self.lane_pieces(direction)
        s_before = sum(p.length for p in pieces[:k])
        _, e, _ = t.frame(T)
        h_in = math.atan2(e[1], e[0])
        lat, a = t.road_coords(np.array([x]), np.array([y]), T)
        lat_f, a_f = float(lat[0]), float(a[0])
        d = lat_f + c  # d = lat + lane offset: left of the right-lane centre positive
        if t.turn == 0:
            tangent, kappa, s_in = h_in, 0.0, a_f
            segment = "straight"
        else:
            R = 0.5 * T + c if t.turn > 0 else 0.5 * T - c
            alpha = a_f / (0.5 * T)
            tangent, kappa, s_in = h_in + t.turn * alpha, t.turn / R, alpha * R
            segment = "curve_left" if t.turn > 0 else "curve_right"
        phi = (theta - tangent + math.pi) % (2 * math.pi) - math.pi
        length = pieces[k].length
        return LanePose(d, phi, kappa, segment, length - s_in, k, s_before + s_in)

    def pose_at(self, s: float, d: float, phi: float, direction: str) -> tuple[float, float, float]:
        """World pose (x, y, theta) at lane arc length ``s`` (wrapped), offset ``d``, ``phi``."""
        pieces = self.lane_pieces(direction)
        s = s % sum(p.length for p in pieces)
        for p in pieces:
            if s <= p.length:
                break
            s -= p.length
        x, y, h = p.at(s)
        return x - d * math.sin(h), y + d * math.cos(h), h + phi

    def curvature_at(self, s: FloatArray, direction: str) -> FloatArray:
        """Curvature (1/m) of the right-lane centre at arc lengths ``s`` (wrapped)."""
        pieces = self.lane_pieces(direction)
        ends = np.cumsum([p.length for p in pieces])
        k = np.searchsorted(ends, np.asarray(s, dtype=np.float64) % ends[-1], side="right")
        return np.array([p.kappa for p in pieces])[np.minimum(k, len(pieces) - 1)]
