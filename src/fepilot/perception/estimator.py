"""Camera frame -> lane pose (d, phi, confidence): detector, ground projection, lane filter."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.perception.detector import DetectorConfig, LineDetector, Segments
from fepilot.perception.lane_filter import (
    GroundSegments,
    HistogramLaneFilter,
    LaneFilterConfig,
    LaneGeometry,
)
from fepilot.perception.odometry import FloorOdometry
from fepilot.perception.pitch_search import (
    LaneWidthSearch,
    LaneWidthSearchConfig,
    PitchSearch,
    PitchSearchConfig,
)
from fepilot.rover.camera import CameraCalibration

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LaneEstimate:
    """One frame's estimate.

    Attributes
    ----------
    d : float
        Lateral deviation from the right-lane centre, left positive, m (always finite).
    phi : float
        Heading error, counter-clockwise positive, rad (always finite).
    confidence : float
        Belief mass near the mode, in [0, 1].
    known : bool
        False when the evidence is too weak: do not trust d and phi ("unknown").
    curvature : float
        Curvature hypothesis of the last update, 1/m.
    n_segments : int
        Segments detected in the frame.
    """

    d: float
    phi: float
    confidence: float
    known: bool
    curvature: float
    n_segments: int


class _Floor(NamedTuple):
    """The floor point (robot frame, float32 (h, w, 2)) and validity (h, w) of every
    processing pixel under one calibration: projecting a segment's end points is a bilinear
    look-up in this table."""

    ground: NDArray[np.float32]
    ok: NDArray[np.bool_]
    calibration: CameraCalibration


class LanePoseEstimator:
    """The lane-pose pipeline for frames of any size.

    Parameters
    ----------
    calibration : CameraCalibration, optional
        Default ``CameraCalibration.default()``; rescaled to each frame's size.
    geometry : LaneGeometry, optional
    detector : DetectorConfig, optional
    filter_config : LaneFilterConfig, optional
    pitch_search : PitchSearchConfig, optional
        The online correction of the calibration's pitch (``PitchSearch``; ``span_deg=0``
        turns it off).
    lane_width_search : LaneWidthSearchConfig, optional
        The online correction of the geometry's lane width (``LaneWidthSearch``;
        ``span_m=0`` turns it off). Both corrections are kept by ``reset``.

    Attributes
    ----------
    pitch_search : PitchSearch
        Its state; ``pitch_search.correction_deg`` is the correction in use.
    lane_width_search : LaneWidthSearch
        Its state; ``filter.geometry.lane_width`` is the lane width in use.
    """

    def __init__(
        self,
        calibration: CameraCalibration | None = None,
        geometry: LaneGeometry | None = None,
        detector: DetectorConfig | None = None,
        filter_config: LaneFilterConfig | None = None,
        pitch_search: PitchSearchConfig | None = None,
        lane_width_search: LaneWidthSearchConfig | None = None,
    ) -> None:
        self.calibration = calibration or CameraCalibration.default()
        self.detector_config = detector or DetectorConfig()
        self.filter = HistogramLaneFilter(geometry, filter_config)
        self._size: tuple[int, int] | None = None
        self._cal = self.calibration
        self._detector = LineDetector(self.detector_config)
        self.pitch_search = PitchSearch(pitch_search)
        self._round: tuple[Segments, int, tuple[float, float]] | None = None
        self.lane_width_search = LaneWidthSearch(lane_width_search)
        g = self.filter.geometry
        self._geometries = [replace(g, lane_width=g.lane_width + float(o))
                            for o in self.lane_width_search.candidates]
        self._width_round: tuple[GroundSegments, int, tuple[float, float]] | None = None
        self.segments = Segments.empty()
        self.ground = GroundSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64),
                                     np.zeros(0, bool), np.zeros(0))

    def reset(self) -> None:
        """Forget the belief (uniform, unknown) and the measured speed (the pitch correction
        found is kept: it belongs to the camera)."""
        self.filter.reset()
        self._round = self._width_round = None
        self.pitch_search.abandon()
        self.lane_width_search.abandon()
        if self._size is not None:
            self._odometry.reset()

    def _prepare(self, width: int, height: int) -> None:
        if self._size == (width, height):
            return
        c = self.detector_config
        self._cal = self.calibration.scaled(width, height)
        self._sx, self._sy = width / c.proc_width, height / c.proc_height
        uu, vv = np.meshgrid(np.arange(c.proc_width, dtype=np.float64),
                             np.arange(c.proc_height, dtype=np.float64))
        uv = self._to_frame(np.column_stack([uu.ravel(), vv.ravel()]))
        shape = (c.proc_height, c.proc_width)
        g, ok = self._cal.image_to_ground(uv)
        self._floors: list[_Floor] = []
        for delta in self.pitch_search.candidates_deg:  # one table per pitch correction
            cal = self._cal.pitched(float(delta))
            gd, okd = (g, ok) if cal is self._cal else cal.image_to_ground(uv)
            self._floors.append(_Floor(gd.reshape(*shape, 2).astype(np.float32),
                                       okd.reshape(shape).copy(), cal))
        self._floor = self._floors[self.pitch_search.index]
        self._orient = self._orientation(g.reshape(*shape, 2), ok)  # of the calibration
        reach = self.filter.config.range_max + 0.1
        ok &= (g[:, 0] > 0) & (np.hypot(g[:, 0], g[:, 1]) <= reach)
        self._detector = LineDetector(c, ok.reshape(c.proc_height, c.proc_width))
        self._odometry = FloorOdometry(self.calibration.scaled(c.proc_width, c.proc_height),
                                       top=self._detector.row0)
        self._size = (width, height)

    @staticmethod
    def _orientation(g: FloatArray, ok: NDArray[np.bool_]) -> float:
        """Sign of the Jacobian determinant of the processing image -> floor map over the
        floor it sees (+1 or -1; the map does not fold there): it tells on which side of a
        floor segment a point beside the image segment lands."""
        gu, gv = g[:-1, 1:] - g[:-1, :-1], g[1:, :-1] - g[:-1, :-1]  # d/du, d/dv
        det = gu[..., 0] * gv[..., 1] - gu[..., 1] * gv[..., 0]
        okk = ok.reshape(g.shape[:2])
        sel = okk[:-1, :-1] & okk[1:, :-1] & okk[:-1, 1:]
        return 1.0 if float(np.median(det[sel])) >= 0 else -1.0 if sel.any() else 1.0

    def _to_frame(self, uv: FloatArray) -> FloatArray:
        """Processing-image pixels -> frame pixels (pixel centres aligned)."""
        return np.column_stack([(uv[:, 0] + 0.5) * self._sx - 0.5,
                                (uv[:, 1] + 0.5) * self._sy - 0.5])

    @staticmethod
    def _lookup(p: FloatArray, floor: _Floor) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Floor points of processing-image points (N, 2, 2) inside the image, interpolated
        bilinearly in the per-pixel table (``cv2.remap``), and whether both ends of each
        segment see the floor (at their nearest pixels)."""
        n = len(p)
        mu = p[..., 0].reshape(-1, 1).astype(np.float32)
        mv = p[..., 1].reshape(-1, 1).astype(np.float32)
        g = cv2.remap(floor.ground, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ui = np.rint(p[..., 0]).astype(np.intp)
        vi = np.rint(p[..., 1]).astype(np.intp)
        return np.asarray(g, np.float64).reshape(n, 2, 2), floor.ok[vi, ui].all(axis=1)

    def project(self, segs: Segments) -> GroundSegments:
        """Detected segments -> floor segments in the robot frame (vectorized), through the
        calibration with the pitch correction in use."""
        return self._project(segs, self._floor)

    def _project(self, segs: Segments, floor: _Floor) -> GroundSegments:
        """``project`` through one floor table (the pitch search's candidates)."""
        n = len(segs)
        if n == 0:
            return GroundSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64),
                                  np.zeros(0, bool), np.zeros(0))
        p = segs.points
        h, w = floor.ok.shape
        if p[..., 0].min() >= 0 and p[..., 1].min() >= 0 and p[..., 0].max() <= w - 1 \
                and p[..., 1].max() <= h - 1:
            g, valid = self._lookup(p, floor)  # the table of ``_prepare``
        else:
            gg, ok = floor.calibration.image_to_ground(self._to_frame(p.reshape(-1, 2)))
            g, valid = gg.reshape(n, 2, 2), ok.reshape(n, 2).all(axis=1)
        t = g[:, 1] - g[:, 0]
        forward = np.where(t[:, 0] < 0, -1.0, 1.0)  # orientation the vote uses
        # side of the paint: the image normal (-t_v, t_u) maps to the floor segment's left
        # when the map's Jacobian determinant is positive (cross(J a, J b) = det J cross(a, b))
        paint_left = segs.side * forward * self._orient > 0
        ti = p[:, 1] - p[:, 0]
        length = np.hypot(ti[:, 0], ti[:, 1])
        weight = np.where(valid & (segs.side != 0), length, 0.0)  # evidence: edge pixels
        pts = np.where(valid[:, None, None], g, 0.0)
        return GroundSegments(pts, segs.color, paint_left, weight)

    def process(
        self,
        frame: NDArray[np.uint8],
        dt: float | None = None,
        v: float | None = None,
        omega: float | None = None,
    ) -> LaneEstimate:
        """Estimate the lane pose from one BGR uint8 frame.

        Parameters
        ----------
        frame : array (H, W, 3) uint8, BGR
        dt, v, omega : float, optional
            Time since the previous frame (s) and the command held over it (m/s, rad/s). With
            ``v`` and ``omega`` the belief is first moved by the motion model (``predict``);
            without them (a plain video) it diffuses over ``dt`` (``diffuse``; default dt: the
            filter's ``frame_dt``), so that it follows a robot whose steering is unknown, at
            the speed the floor's motion between frames shows (``FloorOdometry``).
        """
        if not (isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3
                and frame.shape[2] == 3 and frame.shape[0] >= 8 and frame.shape[1] >= 8):
            raise ValueError("frame must be an (H, W, 3) uint8 BGR image")
        step = self.filter.config.frame_dt if dt is None else float(dt)
        self._prepare(frame.shape[1], frame.shape[0])
        small = self._detector.shrink(frame)
        command = ((float(v), float(omega)) if v is not None and omega is not None
                   and math.isfinite(v) and math.isfinite(omega) else None)
        speed = None
        if command is not None:
            self._odometry.reset()
        else:  # motion unknown (or not finite): the speed from the floor's motion
            gray = np.asarray(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), np.uint8)
            speed = self._odometry.update(gray, step)
        if self.filter.informed and math.isfinite(step) and step >= 0:
            if command is not None:
                self.filter.predict(step, *command)
            else:
                self.filter.diffuse(step, speed)
        self.segments = self._detector.detect(small)
        self.ground = self.project(self.segments)
        self.filter.update(self.ground)
        e = self.filter.estimate()
        if e.known:
            self._search_pitch((e.d, e.phi))
            self._search_lane_width((e.d, e.phi))
        return LaneEstimate(e.d, e.phi, e.confidence, e.known, e.curvature, len(self.segments))

    def _search_pitch(self, mode: tuple[float, float]) -> None:
        """Score this frame's candidate of the pitch search (``PitchSearch``) on the segments
        of the frame its round started with; switch tables when the correction changes."""
        due = self.pitch_search.due()
        if due is None:
            return
        j, start = due
        if start:  # a round keeps the segments of its first frame
            self._round = (self.segments, self.filter.shape, mode)
        assert self._round is not None  # a round always starts with its first frame
        segs, shape, ref = self._round
        ground = self.ground if start else self._project(segs, self._floors[j])  # same floor
        score = self.filter.agreement(ground, shape, ref)
        if self.pitch_search.record(score):
            self._floor = self._floors[self.pitch_search.index]

    def _search_lane_width(self, mode: tuple[float, float]) -> None:
        """Score this frame's candidate of the lane-width search (``LaneWidthSearch``) on the
        floor segments of the frame its round started with; switch the filter's geometry
        when the correction changes."""
        due = self.lane_width_search.due()
        if due is None:
            return
        j, start = due
        if start:
            self._width_round = (self.ground, self.filter.shape, mode)
        assert self._width_round is not None
        ground, shape, ref = self._width_round
        score = self.filter.agreement(ground, shape, ref, self._geometries[j])
        if self.lane_width_search.record(score):
            self.filter.geometry = self._geometries[self.lane_width_search.index]

    @property
    def masks(self) -> dict[str, NDArray[np.uint8]]:
        """The last frame's white / yellow / edge masks (processing size), for overlays."""
        return self._detector.masks

    @property
    def proc_to_frame(self) -> tuple[float, float]:
        """Scale factors (sx, sy) from processing pixels to frame pixels."""
        return self._sx, self._sy
