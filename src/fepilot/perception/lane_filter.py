"""Histogram lane filter over (d, phi), as Duckietown's lane filter, extended to curves.

The belief is a normalized histogram over a (d, phi) grid: ``predict(dt, v, omega)`` moves it
with the unicycle model and blurs it (process noise), ``update(segments)`` multiplies it by the
vote histogram, ``estimate()`` returns the refined mode and a confidence. Because the camera
sees the road 0.13-0.55 m ahead while (d, phi) refer to the piece under the robot, the road's
shape ahead is a second hidden state (``fepilot.perception.road_shape``): each frame scores the
shape hypotheses by how well their votes agree with the predicted belief, and the most probable
one's votes update the belief (``fepilot.perception.votes``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.perception.road_shape import RoadShapes
from fepilot.perception.votes import (
    GroundSegments,
    LaneGeometry,
    SegmentFrame,
    ShapeTable,
    arc_position,
    from_dict,
    shape_votes,
)

FloatArray = NDArray[np.float64]
#: cell offsets (di, dj) of the four bilinear neighbours, shaped to broadcast over (K, N)
_CORNERS = (np.array([0.0, 0.0, 1.0, 1.0])[:, None, None],
            np.array([0.0, 1.0, 0.0, 1.0])[:, None, None])


def _gauss_kernel(sigma: float) -> FloatArray:
    """The 1-D Gaussian kernel cv2.GaussianBlur uses for a float64 image (4 sigma each side)."""
    return np.asarray(cv2.getGaussianKernel(round(sigma * 8 + 1) | 1, sigma, cv2.CV_64F))


def _blur(img: FloatArray, kx: FloatArray, ky: FloatArray,
          border: int = cv2.BORDER_REFLECT_101) -> FloatArray:
    """Separable Gaussian blur (kernel kx along rows, ky along columns)."""
    return np.asarray(cv2.sepFilter2D(img, -1, kx, ky, borderType=border))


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
    range_scale : float
        Vote weights fall off as exp(-r / range_scale) with distance r, m (inf: no fall-off).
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
    change_step, change_max : float
        Spacing and reach of the change-point grid of the road-shape hypotheses, m
        (change_max = 0: pure pieces only).
    change_rate : float
        Probability per metre driven that a change point appears ahead.
    shape_jump : float
        Probability per frame that the road shape jumps to any hypothesis.
    shape_blur : float
        Odometry noise of a change point's position: share moved to each neighbouring cell
        per cell driven.
    shape_gain : float
        Weight of a frame's evidence on the shape (effective number of independent votes).
    shape_floor : float
        Relative belief below which a vote counts as an outlier in the shape evidence.
    shape_prune, shape_coarse : float, int
        Shape hypotheses scored per frame: those with prob >= prune x max, all pure pieces,
        and every coarse-th change point leaving the current piece.
    shape_mix : float
        The belief is updated by the vote histograms of the scored shapes with posterior >=
        shape_mix x the largest one, mixed by their posterior (the pose evidence marginalized
        over the shape), in [0, 1].
    free_speed, free_speed_sigma : float
        Speed assumed when the motion is unknown and none is measured (``diffuse`` without
        ``speed``), and the speed's uncertainty either way (the change points ahead are
        blurred by ``free_speed_sigma x dt`` per frame), m/s.
    free_rate_d, free_rate_phi : float
        Standard deviation of the lateral and heading rates when the motion is unknown,
        m/s and rad/s: the belief spreads by ``rate x dt`` per frame.
    frame_dt : float
        Frame period assumed when ``process`` is given no time step at all, s.
    exit_sigma : float
        Residual scale of the votes through the straight after an entered curve, m.
    command_share : float
        Standard deviation of the executed motion relative to the command given to
        ``predict`` (a robot's gains, delays and lags): the process noise grows by this share
        of each move.
    other_lane_weight : float
        Prior weight of a white segment's reading as the left lane's white line
        (``LaneGeometry.other_lane``) against 1 for its reading as the robot's own, in [0, 1]
        (the far line is in view less often; docs/perception.md, "The far white line").
    """

    d_range: tuple[float, float] = (-0.25, 0.35)
    phi_range: tuple[float, float] = (-1.2, 1.2)
    delta_d: float = 0.01
    delta_phi: float = 0.04
    sigma_d: float = 0.01
    sigma_phi: float = 0.06
    range_max: float = 0.55
    range_scale: float = 0.4
    max_segment_heading: float = 1.3
    vote_floor: float = 0.05
    min_votes: float = 4.0
    min_confidence: float = 0.2
    max_blind_steps: int = 3
    change_step: float = 0.02
    change_max: float = 0.56
    change_rate: float = 1.0
    shape_jump: float = 0.01
    shape_blur: float = 0.05
    shape_gain: float = 10.0
    shape_floor: float = 0.02
    shape_prune: float = 1e-3
    shape_mix: float = 0.05
    shape_coarse: int = 3
    free_speed: float = 0.2
    free_speed_sigma: float = 0.1
    free_rate_d: float = 0.1
    free_rate_phi: float = 1.5
    frame_dt: float = 0.05
    exit_sigma: float = 0.01
    command_share: float = 0.5
    other_lane_weight: float = 0.5

    def __post_init__(self) -> None:
        for name in ("d_range", "phi_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"LaneFilterConfig.{name} must be (lo, hi) with lo < hi")
        for name in ("delta_d", "delta_phi", "range_max", "max_segment_heading", "min_votes",
                     "change_step", "range_scale", "shape_floor", "frame_dt", "exit_sigma"):
            v = getattr(self, name)
            if not (not math.isnan(v) and v > 0):
                raise ValueError(f"LaneFilterConfig.{name} must be positive, got {v!r}")
        for name in ("sigma_d", "sigma_phi", "vote_floor", "change_max", "change_rate",
                     "shape_blur", "shape_gain", "shape_prune", "free_speed", "free_speed_sigma",
                     "free_rate_d", "free_rate_phi", "command_share"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"LaneFilterConfig.{name} must be >= 0, got {v!r}")
        if not 0 <= self.min_confidence <= 1 or self.max_blind_steps < 0:
            raise ValueError("LaneFilterConfig: min_confidence in [0, 1], max_blind_steps >= 0")
        for name in ("shape_mix", "other_lane_weight"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"LaneFilterConfig.{name} must be in [0, 1], got "
                                 f"{getattr(self, name)!r}")
        if not 0 <= self.shape_jump < 1 or self.shape_coarse < 1:
            raise ValueError("LaneFilterConfig: shape_jump in [0, 1), shape_coarse >= 1")

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> LaneFilterConfig:
        """Build from a mapping; an unknown key is an error that names it."""
        out: LaneFilterConfig = from_dict(cls, data)
        return out


@dataclass(frozen=True)
class FilterEstimate:
    """Mode of the belief: d (m), phi (rad), confidence in [0, 1], curvature (1/m), known."""

    d: float
    phi: float
    confidence: float
    curvature: float
    known: bool


class HistogramLaneFilter:
    """Belief over a (d, phi) grid with ``predict`` / ``update`` / ``estimate``.

    Parameters
    ----------
    geometry : LaneGeometry, optional
    config : LaneFilterConfig, optional
    """

    def __init__(self, geometry: LaneGeometry | None = None,
                 config: LaneFilterConfig | None = None) -> None:
        self._geometry = geometry or LaneGeometry()
        self.config = config or LaneFilterConfig()
        c = self.config
        self.n_d = round((c.d_range[1] - c.d_range[0]) / c.delta_d)
        self.n_phi = round((c.phi_range[1] - c.phi_range[0]) / c.delta_phi)
        self.d_centres = c.d_range[0] + (np.arange(self.n_d) + 0.5) * c.delta_d  # (n_d,)
        self.phi_centres = c.phi_range[0] + (np.arange(self.n_phi) + 0.5) * c.delta_phi
        self._D, self._P = np.meshgrid(self.d_centres, self.phi_centres, indexing="ij")
        self._tables: dict[tuple[object, ...], tuple[RoadShapes, ShapeTable]] = {}
        self.shapes, self._table = self._shapes_of(self.geometry)
        # fixed per-frame geometry: the grid's cell indices and the Gaussian kernels (as
        # cv2.GaussianBlur builds them, applied by the cheaper cv2.sepFilter2D)
        self._cols = np.broadcast_to(np.arange(self.n_phi, dtype=np.float64),
                                     (self.n_d, self.n_phi))
        self._rows = np.arange(self.n_d, dtype=np.float64)[:, None]
        self._k_noise = self._noise_kernels(c.sigma_d, c.sigma_phi)
        self._k_vote = _gauss_kernel(0.7)
        self.reset()

    def reset(self) -> None:
        """Uniform belief; nothing known."""
        self.belief = np.full((self.n_d, self.n_phi), 1.0 / (self.n_d * self.n_phi))
        self.shapes.reset()
        self.curvature = 0.0
        self.shape = int(np.argmin(np.abs(self.shapes.k1[: self.shapes.K])))
        self.blind = self.config.max_blind_steps + 1
        self.informed = False  # whether the belief has been updated since the reset
        self.last_votes = 0.0

    @property
    def geometry(self) -> LaneGeometry:
        """The lane geometry the votes use. Assigning one whose road shapes have the same
        structure (the same number of curvatures, the same transitions) keeps the belief over
        the shapes and re-evaluates them with the new curvatures (a lane width found online
        moves the curves: ``LaneGeometry.lane_curvatures``); another structure resets it."""
        return self._geometry

    @geometry.setter
    def geometry(self, value: LaneGeometry) -> None:
        self._geometry = value
        shapes, self._table = self._shapes_of(value)
        if shapes is self.shapes:
            return
        if _same_structure(shapes, self.shapes):
            shapes.prob = self.shapes.prob
            self.curvature = float(shapes.k1[self.shape])
        else:
            shapes.reset()
            self.shape = int(np.argmin(np.abs(shapes.k1[: shapes.K])))
            self.curvature = 0.0
        self.shapes = shapes

    def _shapes_of(self, geometry: LaneGeometry) -> tuple[RoadShapes, ShapeTable]:
        """The road-shape hypotheses of a geometry and their piece table (cached: they depend
        only on its curvatures and curve angle)."""
        key = (geometry.lane_curvatures, geometry.curve_angle, geometry.curve_joins)
        if key not in self._tables:
            c = self.config
            near, far = geometry.transition_types()
            shapes = RoadShapes(np.array(key[0], dtype=np.float64), near, far, c.change_step,
                                round(c.change_max / c.change_step), c.change_rate,
                                c.shape_jump, c.shape_blur)
            self._tables[key] = (shapes, ShapeTable(shapes.k1, shapes.k2, shapes.lc,
                                                    geometry.curve_angle))
        return self._tables[key]

    @property
    def belief(self) -> FloatArray:
        """The normalized histogram (n_d, n_phi); assign a new array rather than editing it in
        place (the mode is cached per belief)."""
        return self._belief

    @belief.setter
    def belief(self, value: FloatArray) -> None:
        self._belief = value
        self._mode: tuple[float, float, float] | None = None  # (d, phi, confidence)

    @property
    def change_ahead(self) -> float:
        """Distance to the change point of the current shape hypothesis, m (inf: none)."""
        return float(self.shapes.lc[self.shape])

    # ------------------------------------------------------------------ predict
    def predict(self, dt: float, v: float, omega: float) -> None:
        """Move the belief by the unicycle model over ``dt`` and add process noise.

        d' = d + v sin(phi) dt, phi' = phi + (omega - v kappa) dt (kappa: the current piece);
        change points ahead come v cos(phi) dt closer. The command is what the robot was told,
        not what it did (gains, delays, lags): the executed speed and turn rate are taken as
        the command times 1 + e, e ~ N(0, ``command_share``^2), which adds
        command_share x |the move| to the process noise of each.
        """
        if not all(math.isfinite(a) for a in (dt, v, omega)) or dt < 0:
            raise ValueError("predict: dt, v and omega must be finite, dt >= 0")
        c = self.config
        phi_mode = self.estimate().phi
        kernels = self._k_noise
        if c.command_share > 0:
            sd = math.hypot(c.sigma_d, c.command_share * v * math.sin(phi_mode) * dt)
            sp = math.hypot(c.sigma_phi, c.command_share * math.hypot(omega, v * self.curvature)
                            * dt)
            kernels = self._noise_kernels(sd, sp)
        self._move(dt, v, (omega - v * self.curvature) * dt, kernels)
        # progress along the lane
        self.shapes.predict(v * math.cos(phi_mode) * dt, c.command_share * abs(v) * dt)

    def diffuse(self, dt: float, speed: float | None = None) -> None:
        """Move the belief over ``dt`` when the steering is unknown (a plain video).

        The robot is assumed to follow the road at ``speed`` (measured, e.g. by
        ``FloorOdometry``; default ``free_speed``) with unknown steering: the heading
        relative to the lane keeps its mean, d drifts by speed sin(phi) dt, and the belief
        spreads by ``free_rate_d dt`` and ``free_rate_phi dt`` on top of the process noise (a
        random walk of the rates, so a weaving robot stays inside it). The change points
        ahead move by speed cos(phi) dt, blurred by ``free_speed_sigma dt``.
        """
        if not math.isfinite(dt) or dt < 0:
            raise ValueError("diffuse: dt must be finite and >= 0")
        c = self.config
        kernels = self._noise_kernels(math.hypot(c.sigma_d, c.free_rate_d * dt),
                                      math.hypot(c.sigma_phi, c.free_rate_phi * dt))
        v = c.free_speed if speed is None or not math.isfinite(speed) else max(float(speed), 0.0)
        phi_mode = self.estimate().phi
        self._move(dt, v, 0.0, kernels)
        self.shapes.predict(v * math.cos(phi_mode) * dt, c.free_speed_sigma * dt)

    def _noise_kernels(self, sigma_d: float, sigma_phi: float) -> tuple[FloatArray, FloatArray]:
        """The blur kernels (along phi, along d) of Gaussian noise with these standard
        deviations, m and rad."""
        c = self.config
        return (_gauss_kernel(max(sigma_phi / c.delta_phi, 1e-3)),
                _gauss_kernel(max(sigma_d / c.delta_d, 1e-3)))

    def _move(self, dt: float, v: float, dphi: float,
              kernels: tuple[FloatArray, FloatArray]) -> None:
        """Pull form of the unicycle move plus a Gaussian blur (process noise): the mass now
        at (d, phi) came from (d - v sin(phi0) dt, phi0) with phi0 = phi - dphi (bilinear, no
        mass enters from outside the grid)."""
        c = self.config
        phi0 = self.phi_centres - dphi
        col = (self._cols - dphi / c.delta_phi).astype(np.float32)
        row = (self._rows - (v * dt / c.delta_d) * np.sin(phi0)).astype(np.float32)
        moved = cv2.remap(self.belief, col, row, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0,))
        self.belief = np.asarray(moved, dtype=np.float64)
        if c.sigma_d > 0 or c.sigma_phi > 0 or kernels is not self._k_noise:
            self.belief = _blur(self.belief, *kernels, cv2.BORDER_CONSTANT)
        self._normalize()

    def _splat(self, d: FloatArray, phi: FloatArray, w: FloatArray) -> FloatArray:
        """Bilinear accumulation of weights at (d, phi) (K, N) into grids (K, n_d, n_phi)."""
        c = self.config
        K = d.shape[0]
        fd = (d - c.d_range[0]) / c.delta_d - 0.5
        fp = (phi - c.phi_range[0]) / c.delta_phi - 0.5
        i0, j0 = np.floor(fd), np.floor(fp)
        ad, ap = fd - i0, fp - j0
        # the four neighbouring cells of every vote at once, (4, K, N): offsets (0|1, 0|1)
        di, dj = _CORNERS
        i, j = i0 + di, j0 + dj
        wt = ((1 - ad) + di * (2 * ad - 1)) * ((1 - ap) + dj * (2 * ap - 1)) * w
        ok = (i >= 0) & (i < self.n_d) & (j >= 0) & (j < self.n_phi)
        cells = self.n_d * self.n_phi
        flat = (np.arange(K) * cells)[:, None] + i * self.n_phi + j
        out = np.bincount(flat[ok].astype(np.int64), wt[ok], minlength=K * cells)
        return np.asarray(out, np.float64).reshape(K, self.n_d, self.n_phi)

    def _lookup(self, grid: FloatArray, d: FloatArray, phi: FloatArray) -> FloatArray:
        """Bilinear interpolation of a (n_d, n_phi) grid at (d, phi) (any shape); 0 outside."""
        c = self.config
        fd = ((d - c.d_range[0]) / c.delta_d - 0.5).astype(np.float32)
        fp = ((phi - c.phi_range[0]) / c.delta_phi - 0.5).astype(np.float32)
        out = cv2.remap(grid.astype(np.float32), fp, fd, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=(0.0,))
        return np.asarray(out, dtype=np.float64).reshape(d.shape)

    # ------------------------------------------------------------------ update
    def update(self, segs: GroundSegments) -> float:
        """Choose the road shape, then multiply the belief by its vote histogram.

        Returns the weighted number of in-grid votes used (0: no update).
        """
        c = self.config
        if len(segs.color) == 0:
            return self._blind()
        sf = SegmentFrame.build(segs, self.geometry, c.range_max, c.max_segment_heading,
                                c.range_scale, c.other_lane_weight)
        total_w = float(sf.weight.sum())
        if total_w < c.min_votes:
            return self._blind()
        sf = sf.select(sf.weight_any > 0)  # segments that do not vote need no votes
        sh = self.shapes
        idx = sh.candidates(c.shape_prune, c.shape_coarse)
        mode = self.estimate()
        v = self._table.evaluate(sf, idx, (mode.d, mode.phi))
        d, phi, ok, use = v.d, v.phi, v.ok, v.use
        if self.informed:
            # evidence of each shape: how well its votes agree with the predicted belief
            # (smoothed by the vote kernel); outliers are floored (robust mean log-likelihood
            # over the segments the hypothesis speaks about)
            b = _blur(self.belief, self._k_vote, self._k_vote)
            b *= 1.0 / max(float(b.max()), 1e-300)
            like = np.log(c.shape_floor + ok * self._lookup(b, d, phi))
            wu = use * sf.weight  # (E, N)
            den = wu.sum(axis=1)
            ll = c.shape_gain * (like * wu).sum(axis=1) / np.maximum(den, 1e-9 * total_w)
            ll = self._tie_hidden(sf, idx, ll, (mode.d, mode.phi), v.on_exit.any(axis=1))
            if v.on_exit.any():
                # votes through the straight after an entered curve: phi against the
                # belief's profile over d, the residual against where the hypothesis puts
                # the line; they join the (tied) mean of the other votes, but the tie does
                # not apply to them (they tell where the change point is)
                wx = v.on_exit * sf.weight_any
                gx = np.exp(-0.5 * np.square(v.res_exit / c.exit_sigma))
                bx = np.interp(v.phi_exit, self.phi_centres, b.max(axis=0), left=0.0,
                               right=0.0)
                num_x = (np.log(c.shape_floor + bx * gx) * wx).sum(axis=1)
                den_x = wx.sum(axis=1)
                ll = (den * ll + c.shape_gain * num_x) / np.maximum(den + den_x, 1e-9 * total_w)
            k = sh.update(idx, ll)
            # the pose evidence marginalized over the shape: the vote histograms of the
            # probable hypotheses, mixed by their posterior (votes every hypothesis agrees on,
            # such as those of the near field, keep their full weight; votes that depend on
            # an uncertain change point are spread over its possible places)
            post = sh.prob[idx]
            mix = np.flatnonzero(post >= c.shape_mix * float(post.max()))
            wm = post[mix] / float(post[mix].sum())
            w = (ok & use)[mix] * sf.weight  # (M, N)
            hist = np.tensordot(wm, self._splat(d[mix], phi[mix], w), axes=1)
        else:
            # nothing known yet: the pure piece whose votes are the most consistent
            pure = np.flatnonzero(~np.isfinite(sh.lc[idx]))
            hists = self._splat(d[pure], phi[pure], ok[pure] * sf.weight)
            peak = cv2.GaussianBlur(hists.transpose(1, 2, 0), (0, 0), 1.5)
            peak = peak.reshape(-1, len(pure)).max(axis=0)
            j = int(np.argmax(peak))
            k = int(idx[pure[j]])
            sh.concentrate(k)
            hist = hists[j]
        total = float(hist.sum())
        if total < c.min_votes:
            return self._blind()
        like2 = _blur(hist, self._k_vote, self._k_vote) + c.vote_floor * total / hist.size
        self.belief = self.belief * like2  # Bayes: posterior ∝ prior x likelihood
        self.curvature = float(sh.k1[k])
        self.shape = k
        self._normalize()
        self.blind = 0
        self.informed = True
        self.last_votes = total
        return total

    def agreement(self, segs: GroundSegments, shape: int, ref: tuple[float, float],
                  geometry: LaneGeometry | None = None) -> float | None:
        """How well a frame's floor segments agree on one pose under road shape ``shape``:
        the peak of their vote histogram, smoothed by the vote kernel, over their total vote
        (in (0, 1]; None when they cast fewer than ``min_votes``). ``ref`` (d, phi) places
        segments beyond an entered curve, as in ``update``; ``geometry`` replaces the
        filter's geometry (its lane and line widths and the curvatures they give; default the
        filter's; its road shapes must have the filter's structure). The belief
        is not changed (the pitch and lane-width searches' score: docs/perception.md, "The
        calibration's pitch")."""
        c = self.config
        if len(segs.color) == 0:
            return None
        g = geometry or self.geometry
        shapes, table = self._shapes_of(g)
        if not _same_structure(shapes, self.shapes):
            raise ValueError("agreement: the geometry's road shapes differ in structure from "
                             "the filter's")
        sf = SegmentFrame.build(segs, g, c.range_max, c.max_segment_heading, c.range_scale,
                                c.other_lane_weight)
        sf = sf.select(sf.weight_any > 0)
        v = table.evaluate(sf, np.array([shape], np.int64), ref)
        hist = self._splat(v.d, v.phi, (v.ok & v.use) * sf.weight)[0]
        total = float(hist.sum())
        if total < c.min_votes:
            return None
        return float(_blur(hist, self._k_vote, self._k_vote).max()) / total

    def _tie_hidden(self, sf: SegmentFrame, idx: NDArray[np.int64], ll: FloatArray,
                    ref: tuple[float, float], exit_seen: NDArray[np.bool_]) -> FloatArray:
        """Tie the evidence of hypotheses whose change point lies nearer than every segment.

        Such a hypothesis puts all of the frame's segments on its second piece: its votes
        are those of that piece alone, moved by a rigid pose shift, so the frame cannot tell
        where its change point is (an agreement with the belief would only echo the
        hypothesis the belief was built with). Each gets the best evidence of its group (the
        pure piece it becomes, and the other hidden change points leading to it): where the
        change point lies is left to the motion model. When the straight after an entered
        curve is in view for a hidden change point, the frame does tell where the curve
        begins (its residuals, added by ``update``): the pure piece of that group then keeps
        its own evidence (it would otherwise take the best of hypotheses it contradicts).

        Parameters
        ----------
        sf : SegmentFrame
            The frame's voting segments.
        idx : array (E,) int
            The scored hypotheses.
        ll : array (E,)
            Their log-likelihoods.
        ref : (float, float)
            The predicted pose (d, phi) the segments are placed along the lane from.
        exit_seen : array (E,) bool
            Whether segments lie on the straight after the curve a hypothesis enters.

        Returns
        -------
        array (E,)
            The log-likelihoods with the hidden change points' groups tied.
        """
        sh, table = self.shapes, self._table
        ku = table.pieces[:, None]
        m = sf.m[sf.weight > 0]  # the segments that vote (d, phi)
        if len(m) == 0:
            return ll
        along = arc_position(np.full_like(ku, ref[0]), np.full_like(ku, ref[1]), m, ku)
        nearest = along.min(axis=1)[table.first[idx]]  # (E,): the nearest segment, each k1
        hidden = sh.lc[idx] < nearest  # pure pieces: lc = inf, never hidden
        if not hidden.any():
            return ll
        group = sh.settled[idx]
        told = np.zeros(sh.K, bool)  # groups whose change point the exit straight tells
        told[group[hidden & exit_seen]] = True
        members = hidden | (~np.isfinite(sh.lc[idx]) & ~told[group])
        best = np.full(sh.K, -np.inf)
        np.maximum.at(best, group[members], ll[members])
        out = ll.copy()
        out[members] = best[group[members]]
        return out

    def _blind(self) -> float:
        self.blind += 1
        self.last_votes = 0.0
        return 0.0

    def _normalize(self) -> None:
        s = float(self.belief.sum())
        if not math.isfinite(s) or s <= 1e-300:
            self.belief = np.full_like(self.belief, 1.0 / self.belief.size)
            self.informed = False
        else:
            self.belief = self.belief / s

    # ------------------------------------------------------------------ estimate
    def estimate(self) -> FilterEstimate:
        """Refined mode of the belief and its confidence.

        The mode cell is refined by the belief-weighted mean over its 3 x 3 neighbourhood;
        the confidence is the belief mass within two cells of the mode.
        """
        if self._mode is None:
            self._mode = self._refined_mode()
        d, phi, conf = self._mode
        known = self.blind <= self.config.max_blind_steps and conf >= self.config.min_confidence
        return FilterEstimate(d, phi, conf, self.curvature, bool(known))

    def _refined_mode(self) -> tuple[float, float, float]:
        b = self.belief
        i, j = np.unravel_index(int(np.argmax(b)), b.shape)
        i0, i1 = max(i - 1, 0), min(i + 2, self.n_d)
        j0, j1 = max(j - 1, 0), min(j + 2, self.n_phi)
        win = b[i0:i1, j0:j1]
        s = float(win.sum())
        d = float((win * self._D[i0:i1, j0:j1]).sum() / s)
        phi = float((win * self._P[i0:i1, j0:j1]).sum() / s)
        conf = float(b[max(i - 2, 0) : i + 3, max(j - 2, 0) : j + 3].sum())
        return d, phi, conf


def _same_structure(a: RoadShapes, b: RoadShapes) -> bool:
    """Whether two sets of road-shape hypotheses differ only in their curvatures (the same
    pure pieces, transitions and change points: a belief over one is one over the other)."""
    return (a.K, a.T, a.L) == (b.K, b.T, b.L)


def votes(segs: GroundSegments, geometry: LaneGeometry, cfg: LaneFilterConfig
          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Votes (d, phi) and weights, (K, N), of the segments under each pure piece of
    ``geometry.lane_curvatures`` (in that order)."""
    sf = SegmentFrame.build(segs, geometry, cfg.range_max, cfg.max_segment_heading,
                            cfg.range_scale, cfg.other_lane_weight)
    k = np.array(geometry.lane_curvatures, dtype=np.float64)
    d, phi, ok = shape_votes(sf, k, k, np.full(len(k), math.inf))
    return d, phi, np.where(ok, sf.weight[None, :], 0.0)


__all__ = [
    "FilterEstimate",
    "GroundSegments",
    "HistogramLaneFilter",
    "LaneFilterConfig",
    "LaneGeometry",
    "votes",
]
