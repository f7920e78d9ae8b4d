"""Forward speed from the floor's motion between frames (visual odometry for plain videos).

A patch of the floor ahead is resampled top-down (a bird's-eye view, ``resolution`` metres a
pixel, through the camera calibration) in every frame; between two frames the floor moves
towards the robot by the distance travelled, ``ds = v dt``. Lines along the lane carry no such
information along them (they look the same after any move along them) and would outweigh
what does: dash ends, tape ends and the asphalt's grain. The robot may also have turned by an
unknown psi = omega dt. So the new frame is resampled on the patch turned by -psi about the robot
for psi in ``turn_step x (-turns..turns)``, and compared with the last one in two stages, each
by normalized cross-correlation over forward shifts up to ``v_max dt`` and a few lateral ones
(``cv2.matchTemplate``): first the high-passed views, lines included (they fix the turn), pick
the turn; then, at that turn, the views' forward derivatives (lines along the lane have none)
give the forward shift, refined to a fraction of a pixel by a parabola. On a curve whose dashes
are out of view the lane's arcs match themselves after any turn-and-move along the curve: the
peaks of neighbouring turns are then as strong as the best one, the turn is ambiguous and the
measurement refused (``min_contrast``), as is a weak peak, a featureless patch or a move beyond
``v_max``. Accepted measurements are smoothed by an exponential average (a video's speed
changes slowly; it is held through refused frames). The estimator uses the speed only when it
is given no motion (``LanePoseEstimator.process`` without ``v``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.rover.camera import CameraCalibration

FloatArray = NDArray[np.float64]
Maps = tuple[NDArray[np.float32], NDArray[np.float32]]


@dataclass(frozen=True)
class OdometryConfig:
    """Bird's-eye patch and acceptance of the floor-motion measurement.

    Parameters
    ----------
    resolution : float
        Floor size of a patch pixel, m.
    length, half_width : float
        Patch extent ahead of its nearest row and to each side, m.
    near_min : float
        The patch starts no nearer than this, m.
    turn_step : float
        Spacing of the candidate turns between two frames, rad.
    turns : int
        Candidate turns on each side of none (``turns x turn_step`` the largest).
    lateral : int
        Lateral shifts tried on each side, patch pixels.
    min_peak : float
        Smallest correlation peak accepted (0..1).
    min_contrast : float
        How much the best turn's peak must exceed its neighbours' (else ambiguous).
    min_texture : float
        Smallest RMS forward derivative of the patch (grey levels a pixel) measured with.
    v_max : float
        Largest speed measured, m/s.
    time_constant : float
        Time constant of the running speed, s: an accepted measurement v after dt moves it
        by (1 - exp(-dt / time_constant)) (v - speed), a first-order low-pass of the
        measurements (a robot's speed changes over tenths of a second; one measurement is
        noisy to a few cm/s); 0 keeps the last measurement.
    """

    resolution: float = 0.005
    length: float = 0.20
    half_width: float = 0.20
    near_min: float = 0.10
    turn_step: float = 0.04
    turns: int = 2
    lateral: int = 4
    min_peak: float = 0.5
    min_contrast: float = 0.01
    min_texture: float = 0.5
    v_max: float = 1.0
    time_constant: float = 0.5

    def __post_init__(self) -> None:
        for name in ("resolution", "length", "half_width", "v_max"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"OdometryConfig.{name} must be finite and > 0")
        for name in ("near_min", "turn_step", "min_contrast", "min_texture"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"OdometryConfig.{name} must be finite and >= 0")
        if self.turns < 0 or self.lateral < 0:
            raise ValueError("OdometryConfig: turns and lateral must be >= 0")
        if not 0 <= self.min_peak <= 1:
            raise ValueError("OdometryConfig.min_peak must be in [0, 1]")
        if not (math.isfinite(self.time_constant) and self.time_constant >= 0):
            raise ValueError("OdometryConfig.time_constant must be finite and >= 0")


class FloorOdometry:
    """Running forward speed of the camera over the floor, from consecutive frames.

    Parameters
    ----------
    calibration : CameraCalibration
        The camera's calibration at the size of the frames given to ``update``.
    config : OdometryConfig, optional
    top : int
        First image row of the frames given to ``update`` (a band from this row down).
    """

    def __init__(self, calibration: CameraCalibration, config: OdometryConfig | None = None,
                 top: int = 0) -> None:
        self.config = c = config or OdometryConfig()
        self.speed: float | None = None  #: running speed, m/s (None before a measurement)
        self.peak = 0.0  #: the last comparison's best correlation
        self._prev: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None
        self._cal, self._top = calibration, int(top)
        w = max(round(2 * c.half_width / c.resolution), 2 * c.lateral + 8)
        n = max(round(c.length / c.resolution), 16)
        ys = (np.arange(w) - (w - 1) / 2) * c.resolution  # lateral, left positive
        psis = c.turn_step * np.arange(-c.turns, c.turns + 1)  # the candidate turns
        self._maps: list[Maps] = []
        for near in np.arange(c.near_min, 1.0, 0.01):  # the nearest patch seen whole
            xs = near + (n - 1 - np.arange(n)) * c.resolution  # row 0 farthest
            gy, gx = np.meshgrid(-ys, xs)  # column 0 = robot left
            maps = [self._remap(gx, gy, float(p)) for p in psis]
            if all(m is not None for m in maps):
                self._maps = [m for m in maps if m is not None]
                break

    def _remap(self, x: FloatArray, y: FloatArray, psi: float) -> Maps | None:
        """Pixel maps of the floor points (x, y) turned by ``-psi`` about the robot (None if
        any falls outside the band or the far rows are not above the near ones)."""
        c, s = math.cos(psi), math.sin(psi)
        pts = np.column_stack([(c * x + s * y).ravel(), (-s * x + c * y).ravel()])  # R(-psi)
        with np.errstate(all="ignore"):
            uv = self._cal.ground_to_image(pts)
        u, v = uv[:, 0].reshape(x.shape), uv[:, 1].reshape(x.shape)
        W, H = self._cal.width, self._cal.height
        if not (np.isfinite(uv).all() and u.min() >= 0 and u.max() <= W - 1
                and v.min() >= self._top and v.max() <= H - 1 and (v[-1] > v[0]).all()):
            return None
        return u.astype(np.float32), (v - self._top).astype(np.float32)

    @property
    def available(self) -> bool:
        """Whether the camera sees a floor patch to measure with."""
        return bool(self._maps)

    def reset(self) -> None:
        """Forget the previous frame and the speed."""
        self._prev, self.speed, self.peak = None, None, 0.0

    @staticmethod
    def _forward(smooth: NDArray[np.float32]) -> NDArray[np.float32]:
        """Forward derivative of a (lightly smoothed) view: lines along the lane vanish, and
        so does the camera's own slowly varying shading."""
        return np.asarray(cv2.Sobel(smooth, cv2.CV_32F, 0, 1), np.float32)

    def _match(self, prev: NDArray[np.float32], cur: NDArray[np.float32], forward: int,
               back: int) -> tuple[float, float]:
        """Forward shift (patch rows, sub-pixel) of ``cur`` against ``prev`` and its
        normalized correlation."""
        n, w = prev.shape
        L = self.config.lateral
        r = cv2.matchTemplate(cur, prev[back : n - forward, L : w - L], cv2.TM_CCOEFF_NORMED)
        k, j = np.unravel_index(int(np.argmax(r)), r.shape)
        peak, dk = float(r[k, j]), 0.0
        if 0 < k < r.shape[0] - 1:  # parabola through the peak and its neighbours
            a, b = float(r[k - 1, j]), float(r[k + 1, j])
            den = a - 2 * peak + b
            dk = 0.5 * (a - b) / den if den < 0 else 0.0
        return float(k + dk - back), peak

    def update(self, gray: NDArray[np.uint8], dt: float) -> float | None:
        """Measure the floor's motion since the previous frame and return the running speed,
        m/s (None until a measurement is accepted).

        Parameters
        ----------
        gray : array (H, W) uint8
            The frame in grey levels, at the calibration's size (the band from ``top``).
        dt : float
            Time since the previous frame, s.
        """
        if not self._maps:
            return self.speed
        c = self.config
        views = [cv2.remap(gray, *m, cv2.INTER_LINEAR).astype(np.float32) for m in self._maps]
        smooth = [np.asarray(cv2.GaussianBlur(v, (0, 0), 1.0), np.float32) for v in views]
        high = [s - cv2.GaussianBlur(v, (0, 0), 4.0) for s, v in zip(smooth, views, strict=True)]
        prev = self._prev
        self._prev = (high[c.turns], self._forward(smooth[c.turns]))  # not turned
        if prev is None or not (math.isfinite(dt) and dt > 0):
            return self.speed
        if float(np.sqrt(np.mean(np.square(prev[1])))) < c.min_texture:
            self.peak = 0.0  # a featureless patch: nothing to correlate
            return self.speed
        n = views[0].shape[0]
        forward = min(math.ceil(c.v_max * dt / c.resolution) + 1, n // 2)
        back = min(2, n - forward - 1)  # rows of backward motion tried (noise about zero)
        peaks = np.array([self._match(prev[0], h, forward, back)[1] for h in high])
        i = int(np.argmax(peaks))  # the turn, fixed by everything the patch shows
        others = np.delete(peaks[max(i - 1, 0) : i + 2], min(i, 1))  # neighbouring turns
        distinct = others.size == 0 or float(peaks[i] - others.max()) >= c.min_contrast
        cur = self._prev[1] if i == c.turns else self._forward(smooth[i])
        shift, self.peak = self._match(prev[1], cur, forward, back)
        v = shift * c.resolution / dt  # the floor comes to nearer (lower) rows
        if self.peak >= c.min_peak and distinct and -0.05 <= v <= c.v_max:
            v = max(v, 0.0)  # a few cm/s backwards: standing still, measured with noise
            if self.speed is None or c.time_constant == 0:
                self.speed = v
            else:  # first-order low-pass with time constant tau
                self.speed += -math.expm1(-dt / c.time_constant) * (v - self.speed)
        return self.speed
