"""The camera as the node's pose source: JPEG frames -> lane-pose estimator -> drive loop.

:class:`CameraPoseSource` sits between the camera topic and :class:`~fepilot.drive.loop.DriveLoop`
and has no ROS in it (the node hands it the bytes and stamp of each
``sensor_msgs/CompressedImage``):

- :meth:`~CameraPoseSource.submit` only stores the frame, so the ROS callback returns at once;
  a frame that arrives while another is still waiting replaces it (latest frame wins, counted as
  superseded), so the estimate never lags behind a queue;
- a worker thread decodes (``cv2.imdecode``) and runs the estimator, off the callback threads
  and off the control timer. A frame that does not decode is counted and skipped; an error of
  the estimator counts as "unknown";
- the estimator is fed the time since the previous estimated frame (from the camera stamps;
  the arrival times when the stamps are missing) and the command the node last sent
  (:meth:`~CameraPoseSource.command_sent`); after a gap longer than ``max_gap_s`` the belief
  starts afresh;
- a known, finite estimate goes to the loop as a lane pose (rounded to float32, the precision
  of the published ``LanePose``, so the command is the controller's action for exactly the pose
  on the wire) with the frame's arrival time; an unknown one makes the loop stop at once
  (:meth:`~fepilot.drive.loop.DriveLoop.on_pose_unknown`). No frame for the pose timeout: the
  loop's stale-pose rule stops the robot.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.drive.loop import DriveLoop
from fepilot.perception.estimator import LaneEstimate, LanePoseEstimator
from fepilot.perception.overlay import draw_overlay

__all__ = ["CameraPoseSource", "FrameResult", "VisionStats", "decode_jpeg"]

Clock = Callable[[], float]


def decode_jpeg(data: bytes | bytearray | memoryview) -> NDArray[np.uint8] | None:
    """A compressed image (JPEG, or anything OpenCV reads) -> BGR uint8 (H, W, 3), or None if
    it does not decode."""
    buf = np.frombuffer(data, dtype=np.uint8)
    if buf.size == 0:
        return None
    try:
        frame = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    except cv2.error:
        return None
    if frame is None or frame.ndim != 3 or frame.shape[0] < 8 or frame.shape[1] < 8:
        return None
    return np.ascontiguousarray(frame, dtype=np.uint8)


@dataclass(frozen=True)
class FrameResult:
    """What one estimated frame gave.

    Attributes
    ----------
    seq : int
        Number of the frame among those received (1 = the first).
    stamp : float
        The camera's stamp of the frame (s, header time; 0 when unset).
    received, processed : float
        Arrival time and time the estimate was ready (s, the source's monotonic clock).
    estimate : LaneEstimate
        The estimator's output.
    d, phi : float
        The estimate as float32 values (m, rad): what the loop got and ``~lane_pose`` carries.
    accepted : bool
        Whether the loop accepted it as a lane pose (known, finite and plausible).
    latency_s : float or None
        Camera stamp -> estimate ready (s, wall clock), None without a stamp.
    overlay_jpeg : bytes or None
        The debug overlay (segments and estimate over the frame) as JPEG, when enabled.
    ref : object
        What :meth:`CameraPoseSource.submit` got as ``ref`` (the node: the frame's ROS stamp,
        echoed in the header of what it publishes).
    """

    seq: int
    stamp: float
    received: float
    processed: float
    estimate: LaneEstimate
    d: float
    phi: float
    accepted: bool
    latency_s: float | None = None
    overlay_jpeg: bytes | None = None
    ref: Any = field(default=None, repr=False)


@dataclass(frozen=True)
class VisionStats:
    """Counters and timing of a :class:`CameraPoseSource`.

    Attributes
    ----------
    received, estimated, superseded, undecodable, unknown, errors : int
        Frames received; estimated; replaced by a newer one before the worker got to them;
        that did not decode; whose estimate was unknown (or not finite, or implausible); and
        on which the estimator raised.
    process_ms : tuple of float
        Decode + estimate (+ overlay) time of the recent frames, ms.
    latency_ms : tuple of float
        Camera stamp -> estimate ready of the recent frames, ms.
    """

    received: int
    estimated: int
    superseded: int
    undecodable: int
    unknown: int
    errors: int
    process_ms: tuple[float, ...]
    latency_ms: tuple[float, ...]

    def summary(self) -> str:
        """One line for the node's output."""
        text = (f"{self.received} frames received, {self.estimated} estimated "
                f"({self.superseded} superseded by a newer frame, {self.undecodable} "
                f"undecodable, {self.unknown} unknown, {self.errors} estimator errors)")
        if self.process_ms:
            p = np.percentile(self.process_ms, [50, 95])
            text += f"; decode + estimate median {p[0]:.1f} ms (p95 {p[1]:.1f} ms)"
        if self.latency_ms:
            q = np.percentile(self.latency_ms, [50, 95])
            text += f"; camera stamp -> estimate median {q[0]:.1f} ms (p95 {q[1]:.1f} ms)"
        return text


def _f32(x: float) -> float:
    return float(np.float32(x))


class CameraPoseSource:
    """Compressed camera frames in, lane poses into a :class:`DriveLoop` (see the module doc).

    Parameters
    ----------
    estimator : LanePoseEstimator
        Built with the robot's calibration.
    loop : DriveLoop
        Receives the poses (``on_lane_pose`` / ``on_pose_unknown``).
    on_result : callable, optional
        Called with each :class:`FrameResult` on the worker thread (the node publishes
        ``~lane_pose`` and the debug image from it); its exceptions are counted, not raised.
    on_warning : callable, optional
        Called with a message when a frame does not decode or the estimator fails (the first
        time, then every 100th time).
    overlay : bool
        Draw the debug overlay and encode it as JPEG (``FrameResult.overlay_jpeg``).
    jpeg_quality : int
        Quality of the overlay JPEG (1..100).
    max_gap_s : float
        Longer than this (s) between two estimated frames: the belief starts afresh.
    clock, wall_clock : callable, optional
        Monotonic clock of arrival times (the loop's clock; default :func:`time.monotonic`) and
        the wall clock the camera stamps refer to (default :func:`time.time`).
    history : int
        How many recent frames' timings :attr:`stats` keeps.
    """

    def __init__(
        self,
        estimator: LanePoseEstimator,
        loop: DriveLoop,
        *,
        on_result: Callable[[FrameResult], None] | None = None,
        on_warning: Callable[[str], None] | None = None,
        overlay: bool = False,
        jpeg_quality: int = 80,
        max_gap_s: float = 1.0,
        clock: Clock | None = None,
        wall_clock: Clock | None = None,
        history: int = 2000,
    ) -> None:
        if not (isinstance(jpeg_quality, int) and 1 <= jpeg_quality <= 100):
            raise ValueError(f"jpeg_quality must be an int in 1..100, got {jpeg_quality!r}")
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ValueError(f"max_gap_s must be a finite number > 0, got {max_gap_s!r}")
        self.estimator = estimator
        self.loop = loop
        self.on_result = on_result
        self.on_warning = on_warning
        self.overlay = overlay
        self.jpeg_quality = jpeg_quality
        self.max_gap_s = float(max_gap_s)
        self._clock: Clock = clock if clock is not None else time.monotonic
        self._wall: Clock = wall_clock if wall_clock is not None else time.time
        self._cond = threading.Condition()
        self._pending: tuple[bytes, float, float, int, Any] | None = None
        self._stop = False
        self._thread: threading.Thread | None = None
        self._command = (0.0, 0.0)
        self._prev: tuple[float, float] | None = None  # (stamp, received) of the last estimate
        self._received = self._estimated = self._superseded = 0
        self._undecodable = self._unknown = self._errors = 0
        self._process_ms: deque[float] = deque(maxlen=history)
        self._latency_ms: deque[float] = deque(maxlen=history)

    # -- inputs (any thread) -------------------------------------------------------------
    def submit(self, data: bytes, stamp: float, now: float | None = None,
               ref: Any = None) -> None:
        """A compressed frame arrived (``stamp``: its header time, s; ``now``: its arrival time,
        default the clock's; ``ref``: handed back in its :class:`FrameResult`). Returns at once."""
        t = float(self._clock()) if now is None else float(now)
        with self._cond:
            self._received += 1
            if self._pending is not None:
                self._superseded += 1
            self._pending = (bytes(data), float(stamp), t, self._received, ref)
            self._cond.notify()

    def command_sent(self, v: float, omega: float) -> None:
        """The node published (v, omega): the motion the next prediction assumes."""
        with self._cond:
            self._command = (float(v), float(omega))

    # -- the worker ----------------------------------------------------------------------
    def start(self) -> CameraPoseSource:
        """Run the worker thread (returns self)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fepilot-vision", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the worker thread (the frame being estimated is finished first)."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
            self.process_pending()

    def process_pending(self) -> FrameResult | None:
        """Estimate the waiting frame now, on the calling thread (the worker's step; tests call
        it directly). None if no frame waits or it was skipped."""
        with self._cond:
            item, self._pending = self._pending, None
            command = self._command
        if item is None:
            return None
        data, stamp, received, seq, ref = item
        t0 = time.perf_counter()
        frame = decode_jpeg(data)
        if frame is None:
            with self._cond:
                self._undecodable += 1
                n = self._undecodable
            self._warn(f"frame {seq} is not a decodable image ({len(data)} bytes), skipped", n)
            return None
        try:
            estimate = self._estimate(frame, stamp, received, command)
        except Exception as exc:  # the estimator must never take the node down
            with self._cond:
                self._errors += 1
                self._unknown += 1
                n = self._errors
            self.loop.on_pose_unknown(now=received)
            self._warn(f"the estimator failed on frame {seq} ({type(exc).__name__}: {exc}); "
                       "treated as unknown", n)
            return None
        d, phi = _f32(estimate.d), _f32(estimate.phi)
        accepted = (estimate.known and math.isfinite(d) and math.isfinite(phi)
                    and self.loop.on_lane_pose(d, phi, now=received,
                                               kappa=float(estimate.curvature)))
        if not accepted:
            self.loop.on_pose_unknown(now=received)
        jpeg = None
        if self.overlay:
            ok, buf = cv2.imencode(".jpg", draw_overlay(frame, self.estimator, estimate),
                                   [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            jpeg = buf.tobytes() if ok else None
        processed = float(self._clock())
        latency = self._wall() - stamp if stamp > 0 else None
        with self._cond:
            self._estimated += 1
            self._unknown += 0 if accepted else 1
            self._process_ms.append(1e3 * (time.perf_counter() - t0))
            if latency is not None:
                self._latency_ms.append(1e3 * latency)
        result = FrameResult(seq, stamp, received, processed, estimate, d, phi, bool(accepted),
                             latency, jpeg, ref)
        if self.on_result is not None:
            try:
                self.on_result(result)
            except Exception as exc:
                with self._cond:
                    self._errors += 1
                    n = self._errors
                self._warn(f"publishing the estimate of frame {seq} failed "
                           f"({type(exc).__name__}: {exc})", n)
        return result

    def _estimate(self, frame: NDArray[np.uint8], stamp: float, received: float,
                  command: tuple[float, float]) -> LaneEstimate:
        prev, self._prev = self._prev, (stamp, received)
        if prev is None:
            return self.estimator.process(frame)
        dt = stamp - prev[0] if stamp > 0 and prev[0] > 0 and stamp >= prev[0] else (
            received - prev[1])
        if not (0.0 <= dt <= self.max_gap_s):
            self.estimator.reset()  # the camera was away: the old belief means nothing
            return self.estimator.process(frame)
        return self.estimator.process(frame, dt, command[0], command[1])

    def _warn(self, message: str, count: int) -> None:
        if self.on_warning is not None and (count == 1 or count % 100 == 0):
            self.on_warning(f"{message} [{count} so far]")

    # -- reporting -----------------------------------------------------------------------
    @property
    def stats(self) -> VisionStats:
        """Counters and recent timings."""
        with self._cond:
            return VisionStats(self._received, self._estimated, self._superseded,
                               self._undecodable, self._unknown, self._errors,
                               tuple(self._process_ms), tuple(self._latency_ms))
