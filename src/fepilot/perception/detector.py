"""White and yellow line segments in a camera frame (Duckietown's line detector, restated).

A frame is shrunk to the processing size (160 x 120 by default, as Duckietown does), converted
to HSV and thresholded for white (low saturation, bright) and yellow (yellow hue, saturated,
bright). Brightness thresholds are relative to the median brightness of the floor region, so
that the detector follows lighting changes. Canny edges that lie within a dilated colour mask
are grouped into line segments by the probabilistic Hough transform. For every segment the
detector also records on which side of it the paint lies (``side``), which tells the lane
filter whether the segment is the left or the right edge of its line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

WHITE, YELLOW = 0, 1


@dataclass(frozen=True)
class DetectorConfig:
    """Line detector settings (HSV in OpenCV units: H 0..180, S and V 0..255).

    Attributes
    ----------
    proc_width, proc_height : int
        Processing image size, pixels.
    white_s_max : int
        Maximal saturation of white paint.
    white_v_above : float
        White paint is at least this much brighter than the floor's median brightness.
    yellow_h : (int, int)
        Hue range of yellow paint.
    yellow_s_min : int
        Minimal saturation of yellow paint.
    yellow_v_above : float
        Yellow paint is at least this much brighter than the floor's median brightness.
    canny : (float, float)
        Canny hysteresis thresholds.
    dilate : int
        Size of the square kernel that dilates the colour masks before they gate the edges.
    hough_threshold, hough_min_length, hough_max_gap : int
        ``cv2.HoughLinesP`` accumulator threshold, minimal segment length and maximal gap (px).
    side_offset : float
        Distance (processing px) at which the paint is looked for on each side of a segment.
    """

    proc_width: int = 160
    proc_height: int = 120
    white_s_max: int = 85
    white_v_above: float = 55.0
    yellow_h: tuple[int, int] = (15, 45)
    yellow_s_min: int = 90
    yellow_v_above: float = 35.0
    canny: tuple[float, float] = (60.0, 160.0)
    dilate: int = 3
    hough_threshold: int = 2
    hough_min_length: int = 3
    hough_max_gap: int = 1
    side_offset: float = 1.5

    def __post_init__(self) -> None:
        if not (16 <= self.proc_width <= 4096 and 16 <= self.proc_height <= 4096):
            raise ValueError("DetectorConfig: processing size must be within 16..4096 pixels")
        if not (0 <= self.yellow_h[0] < self.yellow_h[1] <= 180):
            raise ValueError(f"DetectorConfig.yellow_h must be a hue range in 0..180, got "
                             f"{self.yellow_h!r}")
        if not (0 < self.canny[0] <= self.canny[1]):
            raise ValueError("DetectorConfig.canny must be 0 < low <= high")
        for name in ("dilate", "hough_threshold", "hough_min_length"):
            if getattr(self, name) < 1:
                raise ValueError(f"DetectorConfig.{name} must be >= 1")
        if self.hough_max_gap < 0 or self.side_offset <= 0:
            raise ValueError("DetectorConfig: hough_max_gap >= 0 and side_offset > 0 required")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectorConfig:
        """Build from a mapping; an unknown key is an error that names it."""
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ValueError(f"unknown DetectorConfig key {key!r}")
        values: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                  for k, v in data.items()}
        return cls(**values)


@dataclass(frozen=True)
class Segments:
    """Detected line segments in the processing image.

    Attributes
    ----------
    points : array (N, 2, 2) float
        Segment end points (u, v), processing-image pixels.
    color : array (N,) int
        ``WHITE`` (0) or ``YELLOW`` (1).
    paint : array (N, 2) float
        A point just beside the segment's middle on the side where the paint lies; for an
        ambiguous segment (paint on both sides or none) it equals the middle.
    """

    points: NDArray[np.float64]
    color: NDArray[np.int64]
    paint: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.color)

    @classmethod
    def empty(cls) -> Segments:
        """No segments."""
        return cls(np.zeros((0, 2, 2)), np.zeros(0, np.int64), np.zeros((0, 2)))


class LineDetector:
    """Colour-gated edge segments (see the module docstring).

    Parameters
    ----------
    config : DetectorConfig, optional
    roi : array (proc_height, proc_width) bool, optional
        Pixels of the processing image that see the floor within range; others are ignored.
    """

    def __init__(self, config: DetectorConfig | None = None,
                 roi: NDArray[np.bool_] | None = None) -> None:
        self.config = config or DetectorConfig()
        c = self.config
        shape = (c.proc_height, c.proc_width)
        if roi is not None and roi.shape != shape:
            raise ValueError(f"roi must have shape {shape}, got {roi.shape}")
        self.roi = np.ones(shape, bool) if roi is None else roi.astype(bool)
        rows = np.flatnonzero(self.roi.any(axis=1))
        #: first processing row that sees the floor in range: rows above it are never processed
        self.row0 = int(rows[0]) if len(rows) else 0
        band = self.roi[self.row0 :]
        self._roi8 = band.astype(np.uint8) * 255
        self._roi_idx = np.flatnonzero(band.ravel())[::3]  # sample for the median
        self._kernel = np.ones((c.dilate, c.dilate), np.uint8)
        self.masks: dict[str, NDArray[np.uint8]] = {}

    def shrink(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Resize a BGR frame to the processing size (area averaging), keeping only the rows
        from ``row0`` down (the band that sees the floor in range)."""
        c = self.config
        if frame.shape[1] == c.proc_width and frame.shape[0] == c.proc_height:
            return frame[self.row0 :]
        top = round(self.row0 * frame.shape[0] / c.proc_height)  # the band's first frame row
        small = cv2.resize(frame[top:], (c.proc_width, c.proc_height - self.row0),
                           interpolation=cv2.INTER_AREA)
        return np.asarray(small, np.uint8)

    def detect(self, small: NDArray[np.uint8]) -> Segments:
        """Segments of the processing band from ``shrink`` (a full processing-size image is
        cropped to the band); coordinates are in the full processing image."""
        c = self.config
        if small.shape[0] == c.proc_height and self.row0 > 0:
            small = small[self.row0 :]
        if small.shape[:2] != self._roi8.shape:
            raise ValueError(f"detect: expected a {self._roi8.shape[1]}x{self._roi8.shape[0]} "
                             f"band, got {small.shape[1]}x{small.shape[0]}")
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        v = hsv[..., 2].ravel()[self._roi_idx]
        v_floor = float(np.median(v)) if len(v) else 0.0
        lo_w = np.array([0, 0, min(v_floor + c.white_v_above, 254)], np.float64)
        hi_w = np.array([180, c.white_s_max, 255], np.float64)
        lo_y = np.array([c.yellow_h[0], c.yellow_s_min, min(v_floor + c.yellow_v_above, 254)],
                        np.float64)
        hi_y = np.array([c.yellow_h[1], 255, 255], np.float64)
        white: NDArray[np.uint8] = np.bitwise_and(
            np.asarray(cv2.inRange(hsv, lo_w, hi_w), np.uint8), self._roi8)
        yellow: NDArray[np.uint8] = np.bitwise_and(
            np.asarray(cv2.inRange(hsv, lo_y, hi_y), np.uint8), self._roi8)
        gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        edges = np.asarray(cv2.Canny(gray, c.canny[0], c.canny[1]), np.uint8)
        self.masks = {"white": white, "yellow": yellow, "edges": edges}
        parts = []
        for code, mask in ((WHITE, white), (YELLOW, yellow)):
            gated = np.bitwise_and(edges, np.asarray(cv2.dilate(mask, self._kernel), np.uint8))
            lines = cv2.HoughLinesP(gated, 1, math.pi / 180, c.hough_threshold,
                                    minLineLength=c.hough_min_length, maxLineGap=c.hough_max_gap)
            if lines is not None:
                pts = lines.reshape(-1, 2, 2).astype(np.float64)
                parts.append((pts, np.full(len(pts), code, np.int64), mask))
        if not parts:
            return Segments.empty()
        points = np.concatenate([p[0] for p in parts])
        color = np.concatenate([p[1] for p in parts])
        paint = np.concatenate([self._paint_side(p[0], p[2]) for p in parts])
        shift = np.array([0.0, float(self.row0)])  # band -> full processing image
        return Segments(points + shift, color, paint + shift)

    def _paint_side(self, pts: NDArray[np.float64], mask: NDArray[np.uint8]) -> NDArray[np.float64]:
        """For segments (N, 2, 2): a point beside each middle on the painted side (N, 2)."""
        mid = pts.mean(axis=1)
        t = pts[:, 1] - pts[:, 0]
        n = np.column_stack([-t[:, 1], t[:, 0]]) / np.maximum(
            np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        off = self.config.side_offset * n
        h, w = mask.shape

        def at(p: NDArray[np.float64]) -> NDArray[np.bool_]:
            u = np.clip(np.rint(p[:, 0]).astype(np.int64), 0, w - 1)
            vv = np.clip(np.rint(p[:, 1]).astype(np.int64), 0, h - 1)
            return np.asarray(mask[vv, u] > 0)

        plus, minus = at(mid + off), at(mid - off)
        side = plus.astype(np.float64) - minus.astype(np.float64)  # +1, -1 or 0 (ambiguous)
        return np.asarray(mid + side[:, None] * off)
