"""Camera frame -> lane pose (d, phi, confidence): detector, ground projection, lane filter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fepilot.perception.detector import DetectorConfig, LineDetector, Segments
from fepilot.perception.lane_filter import (
    GroundSegments,
    HistogramLaneFilter,
    LaneFilterConfig,
    LaneGeometry,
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


class LanePoseEstimator:
    """The lane-pose pipeline for frames of any size.

    Parameters
    ----------
    calibration : CameraCalibration, optional
        Default ``CameraCalibration.default()``; rescaled to each frame's size.
    geometry : LaneGeometry, optional
    detector : DetectorConfig, optional
    filter_config : LaneFilterConfig, optional
    """

    def __init__(
        self,
        calibration: CameraCalibration | None = None,
        geometry: LaneGeometry | None = None,
        detector: DetectorConfig | None = None,
        filter_config: LaneFilterConfig | None = None,
    ) -> None:
        self.calibration = calibration or CameraCalibration.default()
        self.detector_config = detector or DetectorConfig()
        self.filter = HistogramLaneFilter(geometry, filter_config)
        self._size: tuple[int, int] | None = None
        self._cal = self.calibration
        self._detector = LineDetector(self.detector_config)
        self.segments = Segments.empty()
        self.ground = GroundSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64),
                                     np.zeros(0, bool), np.zeros(0))

    def reset(self) -> None:
        """Forget the belief (uniform, unknown)."""
        self.filter.reset()

    def _prepare(self, width: int, height: int) -> None:
        if self._size == (width, height):
            return
        c = self.detector_config
        self._cal = self.calibration.scaled(width, height)
        self._sx, self._sy = width / c.proc_width, height / c.proc_height
        uu, vv = np.meshgrid(np.arange(c.proc_width, dtype=np.float64),
                             np.arange(c.proc_height, dtype=np.float64))
        g, ok = self._cal.image_to_ground(self._to_frame(np.column_stack([uu.ravel(),
                                                                           vv.ravel()])))
        reach = self.filter.config.range_max + 0.1
        ok &= (g[:, 0] > 0) & (np.hypot(g[:, 0], g[:, 1]) <= reach)
        self._detector = LineDetector(c, ok.reshape(c.proc_height, c.proc_width))
        self._size = (width, height)

    def _to_frame(self, uv: FloatArray) -> FloatArray:
        """Processing-image pixels -> frame pixels (pixel centres aligned)."""
        return np.column_stack([(uv[:, 0] + 0.5) * self._sx - 0.5,
                                (uv[:, 1] + 0.5) * self._sy - 0.5])

    def project(self, segs: Segments) -> GroundSegments:
        """Detected segments -> floor segments in the robot frame (vectorized)."""
        n = len(segs)
        if n == 0:
            return GroundSegments(np.zeros((0, 2, 2)), np.zeros(0, np.int64),
                                  np.zeros(0, bool), np.zeros(0))
        mid = segs.points.mean(axis=1)
        uv = np.concatenate([segs.points[:, 0], segs.points[:, 1], segs.paint])
        g, ok = self._cal.image_to_ground(self._to_frame(uv))
        g1, g2, gp = g[:n], g[n : 2 * n], g[2 * n :]
        valid = ok[:n] & ok[n : 2 * n] & ok[2 * n :]
        t = g2 - g1
        t = t * np.where(t[:, :1] < 0, -1.0, 1.0)  # oriented forward, as the vote does
        nl = np.column_stack([-t[:, 1], t[:, 0]])
        paint_left = np.sum(nl * (gp - 0.5 * (g1 + g2)), axis=1) > 0
        ambiguous = np.all(np.abs(segs.paint - mid) < 1e-9, axis=1)
        length = np.linalg.norm(segs.points[:, 1] - segs.points[:, 0], axis=1)
        weight = np.where(valid & ~ambiguous, length, 0.0)  # evidence: edge pixels
        pts = np.stack([g1, g2], axis=1)
        pts = np.where(valid[:, None, None], pts, 0.0)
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
            Time since the previous frame (s) and the command held over it (m/s, rad/s); when
            given, the belief is first moved by the motion model (``predict``).
        """
        if not (isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3
                and frame.shape[2] == 3 and frame.shape[0] >= 8 and frame.shape[1] >= 8):
            raise ValueError("frame must be an (H, W, 3) uint8 BGR image")
        if dt is not None:
            vv = 0.0 if v is None else float(v)
            ww = 0.0 if omega is None else float(omega)
            if math.isfinite(vv) and math.isfinite(ww) and math.isfinite(dt) and dt >= 0:
                self.filter.predict(float(dt), vv, ww)
        self._prepare(frame.shape[1], frame.shape[0])
        small = self._detector.shrink(frame)
        self.segments = self._detector.detect(small)
        self.ground = self.project(self.segments)
        self.filter.update(self.ground)
        e = self.filter.estimate()
        return LaneEstimate(e.d, e.phi, e.confidence, e.known, e.curvature, len(self.segments))

    @property
    def masks(self) -> dict[str, NDArray[np.uint8]]:
        """The last frame's white / yellow / edge masks (processing size), for overlays."""
        return self._detector.masks

    @property
    def proc_to_frame(self) -> tuple[float, float]:
        """Scale factors (sx, sy) from processing pixels to frame pixels."""
        return self._sx, self._sy
