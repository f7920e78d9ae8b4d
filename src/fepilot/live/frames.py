"""The onboard camera stream: frames rendered at a fixed rate, JPEG-encoded once, shared by all.

A background thread renders the robot's camera view at the pose the simulator reaches at that
instant (the vehicle's sub-step path is followed in real time), encodes it as JPEG exactly once
and publishes it on a :class:`~fepilot.live.board.Board`. Every viewer sends the same bytes, so
the cost of the stream does not grow with the number of viewers.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.live.board import Board

log = logging.getLogger("fepilot.live")

Pose = tuple[float, float, float]
RenderFn = Callable[[Pose], NDArray[np.uint8]]


@dataclass(frozen=True)
class Frame:
    """One encoded camera frame.

    Attributes
    ----------
    jpeg : bytes
        The JPEG image (640 x 480 for the simulated Duckiebot camera).
    seq : int
        Frame number, from 1.
    t : float
        ``time.perf_counter()`` when the frame was rendered.
    pose : (x, y, theta)
        The world pose it shows.
    width, height : int
    render_ms, encode_ms : float
        Time spent rendering and encoding it.
    """

    jpeg: bytes
    seq: int
    t: float
    pose: Pose
    width: int
    height: int
    render_ms: float
    encode_ms: float


def encode_jpeg(image: NDArray[np.uint8], quality: int = 80) -> bytes:
    """JPEG bytes of a BGR image (OpenCV's encoder)."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV refuses only malformed arrays
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


class FrameStream:
    """Renders and encodes camera frames in a background thread at ``fps``.

    Parameters
    ----------
    render : callable
        ``render((x, y, theta)) -> (H, W, 3) uint8 BGR``.
    pose_now : callable
        The pose to show now, ``() -> (x, y, theta)``.
    fps : float
        Target frame rate (deadline-scheduled on ``time.perf_counter``).
    quality : int
        JPEG quality.
    """

    def __init__(self, render: RenderFn, pose_now: Callable[[], Pose], fps: float = 20.0,
                 quality: int = 80) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        self.render = render
        self.pose_now = pose_now
        self.period = 1.0 / float(fps)
        self.quality = int(quality)
        self.board: Board[Frame | None] = Board(None)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._times: list[float] = []
        self.error: str | None = None

    def start(self) -> FrameStream:
        """Render a first frame synchronously, then keep rendering in a thread."""
        self._produce(1)
        self._thread = threading.Thread(target=self._run, name="fepilot-camera", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def latest(self) -> Frame | None:
        """The latest frame (None before the first)."""
        return self.board.latest()[0]

    @property
    def fps(self) -> float:
        """Frames per second achieved over the last 2 s (0 before two frames)."""
        times = list(self._times)
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(times[-1] - times[0], 1e-9)

    def _produce(self, seq: int) -> None:
        pose = self.pose_now()
        t0 = time.perf_counter()
        image = self.render(pose)
        t1 = time.perf_counter()
        jpeg = encode_jpeg(image, self.quality)  # encoded once, shared by every viewer
        t2 = time.perf_counter()
        h, w = image.shape[:2]
        self.board.publish(Frame(jpeg, seq, t0, pose, int(w), int(h), 1e3 * (t1 - t0),
                                 1e3 * (t2 - t1)))
        self._times.append(t0)
        while self._times and t0 - self._times[0] > 2.0:
            self._times.pop(0)

    def _run(self) -> None:
        seq = 1
        next_t = time.perf_counter() + self.period
        while not self._stop.is_set():
            delay = next_t - time.perf_counter()
            if delay > 0 and self._stop.wait(delay):
                break
            seq += 1
            try:
                self._produce(seq)
            except Exception as exc:  # the stream may die; the robot must not
                self.error = f"{type(exc).__name__}: {exc}"
                log.exception("camera stream failed; no more frames")
                return
            next_t += self.period
            now = time.perf_counter()
            if now - next_t > self.period:  # fell behind by a whole frame: do not burst
                next_t = now
