"""Histogram lane filter over (d, phi), as Duckietown's lane filter, extended to curves.

Every ground segment votes for the lane pose that would put it on the edge of the line it
belongs to (white: the right outer line; yellow: the centre line; which edge, from the side
the paint is on). On a curve the lines are arcs, so each segment votes once per curvature
hypothesis ``kappa`` (the lane centre line is taken as a circle of curvature kappa through the
robot's foot point); the hypothesis with the strongest peak is the measurement. The belief is
a normalized histogram over a (d, phi) grid: ``predict(dt, v, omega)`` moves it with the
unicycle model and blurs it (process noise), ``update(votes)`` multiplies it by the vote
histogram, ``estimate()`` returns the refined mode and a confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter

from fepilot.perception.detector import WHITE

FloatArray = NDArray[np.float64]


def _from_dict(cls: Any, data: dict[str, Any]) -> Any:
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
        Curvature hypotheses of the right-lane centre line, 1/m (left turns positive). The
        default holds the paper's loop: straights (0), the outer lane of its 0.30 m corners
        (1 / 0.417 m = 2.4) and the inner lane (1 / 0.183 m = 5.46), both turning directions.
    transitions : tuple of float
        Distances ahead (m, along the lane) at which a straight may turn into a curve or a
        curve into a straight; each curvature gets an entry and an exit hypothesis per value.
    """

    lane_width: float = 0.21
    white_width: float = 0.048
    yellow_width: float = 0.024
    dash_on: float = 0.1
    dash_off: float = 0.1
    curvatures: tuple[float, ...] = (-5.46, -2.4, 0.0, 2.4, 5.46)
    transitions: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("lane_width", "white_width", "yellow_width", "dash_on", "dash_off"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LaneGeometry.{name} must be positive, got {v!r}")
        if not self.curvatures or not all(map(math.isfinite, self.curvatures)):
            raise ValueError("LaneGeometry.curvatures must be a non-empty list of numbers")
        if not all(math.isfinite(v) and v > 0 for v in self.transitions):
            raise ValueError("LaneGeometry.transitions must be positive distances")

    def hypotheses(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Road shapes ahead: curvature near (H,), curvature beyond (H,), switch distance (H,).

        Pure shapes have an infinite switch distance; entries go straight -> curve, exits
        curve -> straight.
        """
        rows: list[tuple[float, float, float]] = [(k, k, math.inf) for k in self.curvatures]
        for k in (k for k in self.curvatures if k != 0.0):
            rows += [(0.0, k, lc) for lc in self.transitions]
            rows += [(k, 0.0, lc) for lc in self.transitions]
        a = np.array(rows, dtype=np.float64)
        return a[:, 0], a[:, 1], a[:, 2]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LaneGeometry:
        """Build from a mapping; an unknown key is an error that names it."""
        out: LaneGeometry = _from_dict(cls, data)
        return out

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
class LaneFilterConfig:
    """Grid, noise and decision settings of the histogram filter.

    Attributes
    ----------
    d_range : (float, float)
        Lateral deviation grid limits, m.
    phi_range : (float, float)
        Heading error grid limits, rad.
    delta_d, delta_phi : float
        Cell sizes, m and rad.
    sigma_d, sigma_phi : float
        Process noise per ``predict`` call (standard deviation), m and rad.
    range_max : float
        Segments farther than this from the robot do not vote, m.
    max_segment_heading : float
        Segments at more than this angle to the robot's heading do not vote (dash ends), rad.
    vote_floor : float
        Likelihood of a cell without votes, relative to the mean of the vote histogram.
    min_votes : float
        Fewer (weighted) in-grid votes than this: the frame does not update the belief.
    min_confidence : float
        Below this belief mass near the mode the estimate is "unknown".
    max_blind_steps : int
        Consecutive frames without enough votes after which the estimate is "unknown".
    select_d, select_phi : float
        Half sizes of the window (m, rad) in which votes are counted to choose the curvature
        hypothesis with the most consistent votes.
    kappa_switch : float
        Probability per update that the curvature hypothesis changes (its hidden-state model).
    kappa_temperature : float
        How sharply a frame's relative vote consistency selects a hypothesis (smaller: sharper).
    """

    d_range: tuple[float, float] = (-0.25, 0.35)
    phi_range: tuple[float, float] = (-1.2, 1.2)
    delta_d: float = 0.01
    delta_phi: float = 0.04
    sigma_d: float = 0.01
    sigma_phi: float = 0.06
    range_max: float = 0.55
    max_segment_heading: float = 1.3
    vote_floor: float = 0.05
    min_votes: float = 4.0
    min_confidence: float = 0.2
    max_blind_steps: int = 3
    select_d: float = 0.02
    select_phi: float = 0.12
    kappa_switch: float = 0.1
    kappa_temperature: float = 0.1

    def __post_init__(self) -> None:
        for name in ("d_range", "phi_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"LaneFilterConfig.{name} must be (lo, hi) with lo < hi")
        for name in ("delta_d", "delta_phi", "range_max", "max_segment_heading", "min_votes"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LaneFilterConfig.{name} must be positive, got {v!r}")
        for name in ("sigma_d", "sigma_phi", "vote_floor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"LaneFilterConfig.{name} must be >= 0, got {v!r}")
        if not 0 <= self.min_confidence <= 1 or self.max_blind_steps < 0:
            raise ValueError("LaneFilterConfig: min_confidence in [0, 1], max_blind_steps >= 0")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LaneFilterConfig:
        """Build from a mapping; an unknown key is an error that names it."""
        out: LaneFilterConfig = _from_dict(cls, data)
        return out


@dataclass(frozen=True)
class GroundSegments:
    """Segments on the floor, robot frame (x forward, y left), m.

    Attributes
    ----------
    points : array (N, 2, 2)
    color : array (N,) int, ``WHITE`` or ``YELLOW``
    paint_left : array (N,) bool
        Whether the paint lies on the left of the segment (oriented forward).
    weight : array (N,)
    """

    points: FloatArray
    color: NDArray[np.int64]
    paint_left: NDArray[np.bool_]
    weight: FloatArray


@dataclass(frozen=True)
class FilterEstimate:
    """Mode of the belief: d (m), phi (rad), confidence in [0, 1], curvature (1/m), known."""

    d: float
    phi: float
    confidence: float
    curvature: float
    known: bool


def _piece_vote(m: FloatArray, n: FloatArray, heading: FloatArray, y_e: FloatArray,
                p0x: FloatArray, p0y: FloatArray, h0: FloatArray, k: FloatArray
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(d, phi) putting a segment (middle m, left normal n, heading) on the edge at offset y_e
    of a lane piece starting at (p0x, p0y) with heading h0 and curvature k (lane frame).

    Shapes broadcast: hypotheses (H, 1) against segments (N,). Also returns a validity mask.
    """
    mx, my, nx, ny = m[:, 0], m[:, 1], n[:, 0], n[:, 1]
    # straight piece: the edge is the line nu . X = nu . P0 + y_e with nu = (-sin h0, cos h0)
    phi_s = h0 - heading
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
    sgn = np.sign(ks)
    under = crx**2 + cry**2 - Cx**2
    root = np.sqrt(np.maximum(under, 0.0))
    d_a = Cy - sgn * root
    phi_a = np.arctan2(Cy - d_a, Cx) - np.arctan2(cry, crx)
    line = k == 0.0
    d = np.where(line, d_s, d_a)
    phi = np.mod(np.where(line, phi_s, phi_a) + np.pi, 2 * np.pi) - np.pi
    ok = np.where(line, nuy > 1e-6, under >= 0.0)
    return d, phi, ok


def _arc_position(d: FloatArray, phi: FloatArray, m: FloatArray, k: FloatArray) -> FloatArray:
    """Arc length along a lane piece from the foot point (curvature k) of the point m seen
    from lane pose (d, phi)."""
    c, s = np.cos(phi), np.sin(phi)
    qx, qy = c * m[:, 0] - s * m[:, 1], d + s * m[:, 0] + c * m[:, 1]
    ks = np.where(k == 0.0, 1.0, k)
    ang = np.arctan2(qy - 1.0 / ks, qx) - np.arctan2(-1.0 / ks, 0.0)
    ang = np.mod(ang + np.pi, 2 * np.pi) - np.pi
    return np.where(k == 0.0, qx, ang / ks)


def votes(segs: GroundSegments, geometry: LaneGeometry, cfg: LaneFilterConfig
          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lane poses (d, phi) each segment votes for, per road-shape hypothesis.

    Returns
    -------
    d, phi : arrays (H, N)
        Vote of segment n under hypothesis h (``LaneGeometry.hypotheses``).
    weight : array (H, N)
        Vote weights (zero for segments that must not vote).
    """
    p, q = segs.points[:, 0], segs.points[:, 1]
    t = q - p
    t = t * np.where(t[:, :1] < 0, -1.0, 1.0)  # orient forward
    L = np.maximum(np.linalg.norm(t, axis=1), 1e-12)
    t = t / L[:, None]
    n = np.column_stack([-t[:, 1], t[:, 0]])  # left normal
    m = 0.5 * (p + q)
    y_e = geometry.edge_offsets()[segs.color, segs.paint_left.astype(np.int64)]  # (N,)
    heading = np.arctan2(t[:, 1], t[:, 0])
    w = segs.weight * (np.abs(heading) <= cfg.max_segment_heading)
    w = w * (np.hypot(m[:, 0], m[:, 1]) <= cfg.range_max)
    k1, k2, lc = (a[:, None] for a in geometry.hypotheses())  # (H, 1)
    zero = np.zeros_like(k1)
    d1, phi1, ok1 = _piece_vote(m, n, heading, y_e, zero, zero, zero, k1)
    # the second piece starts where the first ends, at arc length lc
    lcf = np.where(np.isfinite(lc), lc, 0.0)
    k1s = np.where(k1 == 0.0, 1.0, k1)
    h0 = k1 * lcf
    p0x = np.where(k1 == 0.0, lcf, np.sin(h0) / k1s)
    p0y = np.where(k1 == 0.0, 0.0, (1.0 - np.cos(h0)) / k1s)
    d2, phi2, ok2 = _piece_vote(m, n, heading, y_e, p0x, p0y, h0, k2)
    first = _arc_position(d1, phi1, m, k1) <= lc
    d = np.where(first, d1, d2)
    phi = np.where(first, phi1, phi2)
    ok = np.where(first, ok1, ok2)
    return d, phi, np.where(ok, w[None, :], 0.0)


class HistogramLaneFilter:
    """Belief over a (d, phi) grid with ``predict`` / ``update`` / ``estimate``.

    Parameters
    ----------
    geometry : LaneGeometry, optional
    config : LaneFilterConfig, optional
    """

    def __init__(self, geometry: LaneGeometry | None = None,
                 config: LaneFilterConfig | None = None) -> None:
        self.geometry = geometry or LaneGeometry()
        self.config = config or LaneFilterConfig()
        c = self.config
        self.n_d = round((c.d_range[1] - c.d_range[0]) / c.delta_d)
        self.n_phi = round((c.phi_range[1] - c.phi_range[0]) / c.delta_phi)
        self.d_centres = c.d_range[0] + (np.arange(self.n_d) + 0.5) * c.delta_d  # (n_d,)
        self.phi_centres = c.phi_range[0] + (np.arange(self.n_phi) + 0.5) * c.delta_phi
        self._D, self._P = np.meshgrid(self.d_centres, self.phi_centres, indexing="ij")
        self._k_near = self.geometry.hypotheses()[0]
        self._win_d = 2 * round(c.select_d / c.delta_d) + 1  # hypothesis selection window
        self._win_phi = 2 * round(c.select_phi / c.delta_phi) + 1
        self.reset()

    def reset(self) -> None:
        """Uniform belief; nothing known."""
        self.belief = np.full((self.n_d, self.n_phi), 1.0 / (self.n_d * self.n_phi))
        self.curvature = 0.0
        self.shape = 0
        K = len(self._k_near)
        self.kappa_prob = np.full(K, 1.0 / K)
        self.blind = self.config.max_blind_steps + 1
        self.last_votes = 0.0

    # ------------------------------------------------------------------ predict
    def predict(self, dt: float, v: float, omega: float) -> None:
        """Move the belief by the unicycle model over ``dt`` and add process noise.

        d' = d + v sin(phi) dt, phi' = phi + (omega - v kappa) dt (kappa: the last curvature).
        """
        if not all(math.isfinite(a) for a in (dt, v, omega)) or dt < 0:
            raise ValueError("predict: dt, v and omega must be finite, dt >= 0")
        c = self.config
        d_new = self._D + v * np.sin(self._P) * dt  # unicycle lateral motion
        phi_new = self._P + (omega - v * self.curvature) * dt  # heading relative to the lane
        self.belief = self._splat(d_new.reshape(1, -1), phi_new.reshape(1, -1),
                                  self.belief.reshape(1, -1))[0]
        sd, sp = c.sigma_d / c.delta_d, c.sigma_phi / c.delta_phi
        if sd > 0 or sp > 0:
            self.belief = cv2.GaussianBlur(self.belief, (0, 0), sigmaX=max(sp, 1e-3),
                                           sigmaY=max(sd, 1e-3), borderType=cv2.BORDER_CONSTANT)
        self._normalize()

    def _splat(self, d: FloatArray, phi: FloatArray, w: FloatArray) -> FloatArray:
        """Bilinear accumulation of weights at (d, phi) (K, N) into grids (K, n_d, n_phi)."""
        c = self.config
        K = d.shape[0]
        w = np.broadcast_to(w, d.shape)
        fd = (d - c.d_range[0]) / c.delta_d - 0.5
        fp = (phi - c.phi_range[0]) / c.delta_phi - 0.5
        i0, j0 = np.floor(fd), np.floor(fp)
        ad, ap = fd - i0, fp - j0
        cells = self.n_d * self.n_phi
        base = (np.arange(K) * cells)[:, None]
        out = np.zeros(K * cells)
        for di, wd in ((0, 1 - ad), (1, ad)):
            for dj, wp in ((0, 1 - ap), (1, ap)):
                i, j = (i0 + di).astype(np.int64), (j0 + dj).astype(np.int64)
                ok = (i >= 0) & (i < self.n_d) & (j >= 0) & (j < self.n_phi)
                out += np.bincount((base + i * self.n_phi + j)[ok], (w * wd * wp)[ok],
                                   minlength=out.size)
        return out.reshape(K, self.n_d, self.n_phi)

    # ------------------------------------------------------------------ update
    def update(self, segs: GroundSegments) -> float:
        """Multiply the belief by the vote histogram of the best curvature hypothesis.

        Returns the weighted number of in-grid votes of that hypothesis (0: no update).
        """
        c = self.config
        if len(segs.color) == 0:
            return self._blind()
        d, phi, w = votes(segs, self.geometry, c)
        K = d.shape[0]
        hist = self._splat(d, phi, w)  # (K, n_d, n_phi) vote histograms
        win = (1, self._win_d, self._win_phi)
        peak = uniform_filter(hist, size=win, mode="constant").reshape(K, -1).max(axis=1)
        # curvature as a slowly switching hidden state: forward step of a discrete HMM whose
        # likelihood is each hypothesis' consistency (peak vote mass), sharpened by 1/temperature
        p = (1.0 - c.kappa_switch) * self.kappa_prob + c.kappa_switch / K
        rel = peak / max(float(peak.max()), 1e-12)
        p = p * np.exp((rel - 1.0) / c.kappa_temperature)
        self.kappa_prob = p / p.sum()
        k = int(np.argmax(self.kappa_prob))
        total = float(hist[k].sum())
        if total < c.min_votes:
            return self._blind()
        like = cv2.GaussianBlur(hist[k], (0, 0), 0.7) + c.vote_floor * total / hist[k].size
        self.belief = self.belief * like  # Bayes: posterior ∝ prior x likelihood
        self.curvature = float(self._k_near[k])
        self.shape = k
        self._normalize()
        self.blind = 0
        self.last_votes = total
        return total

    def _blind(self) -> float:
        self.blind += 1
        self.last_votes = 0.0
        return 0.0

    def _normalize(self) -> None:
        s = float(self.belief.sum())
        if not math.isfinite(s) or s <= 1e-300:
            self.belief = np.full_like(self.belief, 1.0 / self.belief.size)
        else:
            self.belief /= s

    # ------------------------------------------------------------------ estimate
    def estimate(self) -> FilterEstimate:
        """Refined mode of the belief and its confidence.

        The mode cell is refined by the belief-weighted mean over its 3 x 3 neighbourhood;
        the confidence is the belief mass within two cells of the mode.
        """
        b = self.belief
        i, j = np.unravel_index(int(np.argmax(b)), b.shape)
        i0, i1 = max(i - 1, 0), min(i + 2, self.n_d)
        j0, j1 = max(j - 1, 0), min(j + 2, self.n_phi)
        win = b[i0:i1, j0:j1]
        s = float(win.sum())
        d = float((win * self._D[i0:i1, j0:j1]).sum() / s)
        phi = float((win * self._P[i0:i1, j0:j1]).sum() / s)
        conf = float(b[max(i - 2, 0) : i + 3, max(j - 2, 0) : j + 3].sum())
        known = self.blind <= self.config.max_blind_steps and conf >= self.config.min_confidence
        return FilterEstimate(d, phi, conf, self.curvature, bool(known))


__all__ = [
    "WHITE",
    "FilterEstimate",
    "GroundSegments",
    "HistogramLaneFilter",
    "LaneFilterConfig",
    "LaneGeometry",
    "votes",
]
