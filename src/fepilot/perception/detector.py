"""White and yellow line segments in a camera frame (Duckietown's line detector, restated).

A frame is shrunk to the processing size (160 x 120 by default, as Duckietown does), its colours
are normalized to the frame (in the spirit of Duckietown's anti-instagram: the road, the bulk
of the floor region, is taken as the neutral reference, so each channel is scaled to make its
median grey; this removes white-balance casts), then converted to HSV and thresholded for
white (low saturation, bright) and yellow (yellow hue, saturated, bright). Brightness
thresholds are relative to the floor's median brightness and to the spread between it and
the brightest paint (a high percentile), and the edge thresholds scale with that contrast,
so that the detector follows exposure and contrast rather than fixed grey levels. Canny edges
that lie within a dilated colour mask are grouped into line segments by the probabilistic
Hough transform. For every segment the detector also records on which side of it the paint
lies (``side``), which tells the lane filter whether the segment is the left or the right edge
of its line.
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
    white_balance : bool
        Scale the channels so that the floor region's median colour is grey (per frame).
    max_wb_gain : float
        Limit of that per-channel gain (and of its inverse).
    contrast_share : float
        White (yellow: 0.6 x) paint is at least this share of the way from the floor's median
        brightness to the bright reference (``bright_percentile`` of the floor region); the
        fixed ``*_v_above`` margins are the lower limits.
    bright_percentile : float
        Percentile of the floor region's brightness taken as the bright reference.
    canny_reference : float
        Floor-to-bright contrast (grey levels) at which the ``canny`` thresholds apply as
        given; they scale with the frame's contrast (within 0.35..1.5 x).
    refine_direction : float
        Segments take the direction of the grey-level gradient along them (sub-pixel, where a
        few-pixel segment's own end points are quantized to the pixel grid) when it is within
        this angle of the end points' direction, rad (0: off).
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
    white_balance: bool = True
    max_wb_gain: float = 1.8
    contrast_share: float = 0.35
    bright_percentile: float = 99.0
    canny_reference: float = 150.0
    refine_direction: float = 0.5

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
        if not (self.max_wb_gain >= 1 and 0 <= self.contrast_share < 1
                and 50 <= self.bright_percentile <= 100 and self.canny_reference > 0):
            raise ValueError("DetectorConfig: max_wb_gain >= 1, contrast_share in [0, 1), "
                             "bright_percentile in [50, 100], canny_reference > 0 required")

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
    side : array (N,) float
        Where the paint lies: +1 on the side of the image normal (-dv, du) of the segment
        (du, dv) = end - start, -1 opposite, 0 ambiguous (paint on both sides or none).
    """

    points: NDArray[np.float64]
    color: NDArray[np.int64]
    side: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.color)

    @classmethod
    def empty(cls) -> Segments:
        """No segments."""
        return cls(np.zeros((0, 2, 2)), np.zeros(0, np.int64), np.zeros(0))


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
        self._kernel = np.ones((c.dilate, c.dilate), np.uint8)
        self._hi_w = np.array([180, c.white_s_max, 255], np.float64)
        self._hi_y = np.array([c.yellow_h[1], 255, 255], np.float64)
        self.masks: dict[str, NDArray[np.uint8]] = {}

    def shrink(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Resize a BGR frame to the processing size (area averaging), keeping only the rows
        from ``row0`` down (the band that sees the floor in range)."""
        c = self.config
        if frame.shape[1] == c.proc_width and frame.shape[0] == c.proc_height:
            return frame[self.row0 :]
        top = round(self.row0 * frame.shape[0] / c.proc_height)  # the band's first frame row
        band: Any = frame[top:]
        size = (c.proc_width, c.proc_height - self.row0)
        # a power-of-two factor in both directions: repeated halving (2 x 2 means, OpenCV's
        # fast path) gives the same area average, within a grey level, at a third of the cost
        n = max(round(math.log2(band.shape[1] / size[0])), 0)
        if band.shape[:2] == (size[1] << n, size[0] << n):
            for _ in range(n):
                band = cv2.resize(band, (band.shape[1] // 2, band.shape[0] // 2),
                                  interpolation=cv2.INTER_AREA)
        if band.shape[:2] != (size[1], size[0]):
            band = cv2.resize(band, size, interpolation=cv2.INTER_AREA)
        return np.asarray(band, np.uint8)

    def detect(self, small: NDArray[np.uint8]) -> Segments:
        """Segments of the processing band from ``shrink`` (a full processing-size image is
        cropped to the band); coordinates are in the full processing image."""
        c = self.config
        if small.shape[0] == c.proc_height and self.row0 > 0:
            small = small[self.row0 :]
        if small.shape[:2] != self._roi8.shape:
            raise ValueError(f"detect: expected a {self._roi8.shape[1]}x{self._roi8.shape[0]} "
                             f"band, got {small.shape[1]}x{small.shape[0]}")
        if c.white_balance:
            small = self._balance(small)
        hsv = np.asarray(cv2.cvtColor(small, cv2.COLOR_BGR2HSV), np.uint8)
        v_floor, v_bright = self._floor_brightness(hsv)
        spread = max(v_bright - v_floor, 0.0)
        lo_w = np.array([0, 0, min(v_floor + max(c.white_v_above, c.contrast_share * spread),
                                   254)], np.float64)
        lo_y = np.array([c.yellow_h[0], c.yellow_s_min,
                         min(v_floor + max(c.yellow_v_above, 0.6 * c.contrast_share * spread),
                             254)], np.float64)
        masks = np.empty((2, *self._roi8.shape), np.uint8)  # white, yellow
        white, yellow = masks[WHITE], masks[YELLOW]
        cv2.bitwise_and(cv2.inRange(hsv, lo_w, self._hi_w), self._roi8, dst=white)
        cv2.bitwise_and(cv2.inRange(hsv, lo_y, self._hi_y), self._roi8, dst=yellow)
        scale = min(max(spread / c.canny_reference, 0.35), 1.5)  # edges follow the contrast
        grey = np.asarray(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), np.uint8)
        edges = np.asarray(cv2.Canny(grey, c.canny[0] * scale, c.canny[1] * scale), np.uint8)
        self.masks = {"white": white, "yellow": yellow, "edges": edges}
        pts_l, col_l = [], []
        for code in (WHITE, YELLOW):
            gated = cv2.bitwise_and(edges, cv2.dilate(masks[code], self._kernel))
            lines = cv2.HoughLinesP(gated, 1, math.pi / 180, c.hough_threshold,
                                    minLineLength=c.hough_min_length, maxLineGap=c.hough_max_gap)
            if lines is not None:
                pts_l.append(lines.reshape(-1, 2, 2))
                col_l.append(np.full(len(lines), code, np.int64))
        if not pts_l:
            return Segments.empty()
        points = np.concatenate(pts_l).astype(np.float64)
        color = np.concatenate(col_l)
        if c.refine_direction > 0:
            points = self._refine(points, grey)
        side = self._paint_side(points, color, masks)
        points[..., 1] += self.row0  # band -> full processing image
        return Segments(points, color, side)

    def _refine(self, pts: NDArray[np.float64], grey: NDArray[np.uint8]) -> NDArray[np.float64]:
        """Turn each segment (N, 2, 2) about its middle to the edge direction of the grey-level
        structure tensor summed over 3 x 3 windows at five points along it, keeping its length,
        where that is within ``refine_direction`` of its own direction."""
        h, w = grey.shape
        gx, gy = cv2.spatialGradient(grey)  # Sobel d/du, d/dv
        # five sample points along each segment, kept one pixel inside the image, and their
        # 3 x 3 windows as flat indices (N, 45)
        q = pts[:, :1] + _ALONG * (pts[:, 1:] - pts[:, :1])
        qu = np.clip(np.rint(q[..., 0]), 1, max(w - 2, 1)).astype(np.intp)
        qv = np.clip(np.rint(q[..., 1]), 1, max(h - 2, 1)).astype(np.intp)
        idx = ((qv * w + qu)[..., None] + (_WIN[1] * w + _WIN[0])).reshape(len(pts), -1)
        ex, ey = gx.ravel()[idx].astype(np.float64), gy.ravel()[idx].astype(np.float64)
        # the structure tensor of each segment: sums of gu^2, gu gv, gv^2
        jxx, jxy, jyy = (ex * ex).sum(axis=1), (ex * ey).sum(axis=1), (ey * ey).sum(axis=1)
        # the gradient's direction is 0.5 atan2(2 Jxy, Jxx - Jyy); the edge runs across it
        edge = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy) + 0.5 * np.pi
        t = pts[:, 1] - pts[:, 0]
        own = np.arctan2(t[:, 1], t[:, 0])
        turn = edge - own
        turn -= np.pi * np.rint(turn / np.pi)  # the nearest edge direction (modulo pi)
        ok = (np.abs(turn) <= self.config.refine_direction) & (jxx + jyy > 0)
        ang = own + np.where(ok, turn, 0.0)
        half = 0.5 * np.hypot(t[:, 0], t[:, 1])[:, None] * np.stack([np.cos(ang), np.sin(ang)],
                                                                  axis=1)
        mid = 0.5 * (pts[:, 0] + pts[:, 1])
        return np.stack([mid - half, mid + half], axis=1)

    def _balance(self, small: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Grey-world white balance on the floor region: each channel scaled so that its
        median over the region equals the mean of the three medians (gains limited)."""
        med = np.array([_hist_percentile(cv2.calcHist([small], [ch], self._roi8, [256],
                                                      [0, 256]).ravel(), 50.0)
                        for ch in range(3)])
        if med.min() < 4.0:  # a black frame: nothing to balance
            return small
        gain = np.clip(med.mean() / med, 1.0 / self.config.max_wb_gain, self.config.max_wb_gain)
        if np.abs(gain - 1.0).max() < 0.02:
            return small
        return np.asarray(cv2.transform(small, np.diag(gain)), np.uint8)

    def _floor_brightness(self, hsv: NDArray[np.uint8]) -> tuple[float, float]:
        """Median brightness (V) of the floor region and its ``bright_percentile``."""
        hist = cv2.calcHist([hsv], [2], self._roi8, [256], [0, 256]).ravel()
        return (_hist_percentile(hist, 50.0),
                _hist_percentile(hist, self.config.bright_percentile))

    def _paint_side(self, pts: NDArray[np.float64], color: NDArray[np.int64],
                    masks: NDArray[np.uint8]) -> NDArray[np.float64]:
        """For segments (N, 2, 2) (band coordinates) of the given colours: on which side of
        each the paint lies in that colour's mask (``Segments.side``), probed at
        ``side_offset`` pixels beside the middle."""
        mid = 0.5 * (pts[:, 0] + pts[:, 1])
        t = pts[:, 1] - pts[:, 0]
        off = (self.config.side_offset / np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-9))[:, None] \
            * np.stack([-t[:, 1], t[:, 0]], axis=1)
        h, w = self._roi8.shape
        # the masks at mid + off and mid - off, both in one lookup (2N points)
        q = np.rint(np.concatenate([mid + off, mid - off])).astype(np.int64)
        hit = masks[np.concatenate([color, color]), np.clip(q[:, 1], 0, h - 1),
                    np.clip(q[:, 0], 0, w - 1)] > 0
        n = len(mid)
        return hit[:n].astype(np.float64) - hit[n:]  # +1, -1 or 0 (ambiguous)


#: pixel offsets (du, dv) of a 3 x 3 window, and the sample points' places along a segment
_WIN = (np.tile(np.arange(-1, 2), 3), np.repeat(np.arange(-1, 2), 3))
_ALONG = np.linspace(0.0, 1.0, 5)[None, :, None]


def _hist_percentile(hist: NDArray[Any], q: float) -> float:
    """The q-th percentile of the values counted by a 256-bin histogram (0 if empty)."""
    total = float(hist.sum())
    if total <= 0:
        return 0.0
    return float(min(int(np.searchsorted(np.cumsum(hist), q / 100.0 * total)), 255))
