"""The vision sensor of the closed loop: simulated camera + lane-pose estimator.

``VisionSensor.measure`` renders the onboard view at the true pose, moves the estimator's
belief by the last command and updates it with the frame. The result carries a confidence that
is ``None`` ("unknown") when the evidence is too weak; ``SafeReaction`` says what the
controller's command becomes then (stop, or slow down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fepilot.perception.estimator import LaneEstimate, LanePoseEstimator
from fepilot.sim.camera import Camera


class Measurement(NamedTuple):
    """(d, phi, confidence); ``confidence is None`` means "unknown" (d, phi stay finite)."""

    d: float
    phi: float
    confidence: float | None


@dataclass(frozen=True)
class SafeReaction:
    """What to send when the lane pose is unknown.

    Attributes
    ----------
    mode : "stop" or "slow"
        Stop: (0, 0). Slow: the command scaled by ``slow_factor`` with no turning beyond it.
    slow_factor : float
        Scale of v and omega in "slow" mode, in [0, 1].
    """

    mode: str = "stop"
    slow_factor: float = 0.3

    def __post_init__(self) -> None:
        if self.mode not in ("stop", "slow"):
            raise ValueError(f"SafeReaction.mode must be 'stop' or 'slow', got {self.mode!r}")
        if not (math.isfinite(self.slow_factor) and 0.0 <= self.slow_factor <= 1.0):
            raise ValueError("SafeReaction.slow_factor must be in [0, 1]")

    def apply(self, v: float, omega: float, known: bool) -> tuple[float, float]:
        """The command to send: unchanged when the pose is known, else stopped or slowed."""
        if not (math.isfinite(v) and math.isfinite(omega)):
            return 0.0, 0.0
        if known:
            return float(v), float(omega)
        if self.mode == "stop":
            return 0.0, 0.0
        return self.slow_factor * float(v), self.slow_factor * float(omega)


class VisionSensor:
    """Camera + track + estimator, measuring the lane pose from rendered frames.

    Parameters
    ----------
    track : Track
        What the camera sees (``fepilot.sim.track.Track``).
    camera : Camera, optional
    estimator : LanePoseEstimator, optional
        Default: one using the camera's calibration.
    dt : float
        Time between two measurements (s), over which ``last_command`` was held.
    """

    def __init__(self, track: Any, camera: Camera | None = None,
                 estimator: LanePoseEstimator | None = None, dt: float = 0.2) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.track = track
        self.camera = camera or Camera()
        self.estimator = estimator or LanePoseEstimator(self.camera.calibration)
        self.dt = float(dt)
        self.frame: NDArray[np.uint8] | None = None
        self.last: LaneEstimate | None = None
        self._first = True

    def reset(self) -> None:
        """Forget the belief (the next measurement starts from a uniform one)."""
        self.estimator.reset()
        self._first = True

    def measure(self, x: float, y: float, theta: float,
                last_command: tuple[float, float] | None = None,
                rng: np.random.Generator | None = None) -> Measurement:
        """Render at the true pose (x, y, theta) and estimate (d, phi, confidence | None)."""
        self.frame = self.camera.render(self.track, x, y, theta, rng)
        if self._first or last_command is None:
            e = self.estimator.process(self.frame)
        else:
            v, omega = last_command
            e = self.estimator.process(self.frame, self.dt, float(v), float(omega))
        self._first = False
        self.last = e
        return Measurement(e.d, e.phi, e.confidence if e.known else None)
