"""The drive loop's safety rules as configuration: what a step does without a usable pose."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from fepilot.core.config import check_keys

__all__ = ["LEARN_MODES", "SAFE_MODES", "DriveConfig", "SafeReaction"]

SAFE_MODES: tuple[str, ...] = ("stop", "slow")
#: ``--learn``: keep the environment model fixed, or update it from every transition.
LEARN_MODES: tuple[str, ...] = ("off", "online")


@dataclass(frozen=True)
class SafeReaction:
    """What the controller's command becomes while the lane pose is unknown.

    Attributes
    ----------
    mode : "stop" or "slow"
        Stop: (0, 0). Slow: v and omega (computed at the last accepted pose) scaled by
        ``slow_factor``.
    slow_factor : float
        Scale of v and omega in "slow" mode, in [0, 1].
    """

    mode: str = "stop"
    slow_factor: float = 0.3

    def __post_init__(self) -> None:
        if self.mode not in SAFE_MODES:
            raise ValueError(f"SafeReaction.mode must be 'stop' or 'slow', got {self.mode!r}")
        if not (math.isfinite(self.slow_factor) and 0.0 <= self.slow_factor <= 1.0):
            raise ValueError("SafeReaction.slow_factor must be in [0, 1]")

    def apply(self, v: float, omega: float, known: bool) -> tuple[float, float]:
        """The command to send: unchanged when the pose is known, else stopped or slowed;
        never NaN."""
        if not (math.isfinite(v) and math.isfinite(omega)):
            return 0.0, 0.0
        if known:
            return float(v), float(omega)
        if self.mode == "stop":
            return 0.0, 0.0
        return self.slow_factor * float(v), self.slow_factor * float(omega)


@dataclass(frozen=True)
class DriveConfig:
    """The safety rules and the learning mode of :class:`~fepilot.drive.loop.DriveLoop`.

    Attributes
    ----------
    pose_timeout_s : float
        Longest age (s) of the last accepted lane pose before the robot is stopped.
    d_limit_m, phi_limit_rad : float
        Lane poses beyond these magnitudes (m, rad) are rejected as implausible.
    on_unknown : SafeReaction
        The command while the pose source says it does not know the pose.
    shutdown_stops : int
        Zero commands issued on shutdown.
    learn : "off" or "online"
        Update the controller's learnable environment model from each transition.
    policy : bool
        Compute the whole policy pi*(u|x) every step (for viewers and MCAP); without it only
        the chosen action is computed (the fast path of batch experiments).
    tof : bool
        The front range sensor is part of the state (docs/fleet.md): its gap to the robot
        ahead enters the policy, and a step without a range younger than ``pose_timeout_s``
        stops the robot, as a stale lane pose does.
    """

    pose_timeout_s: float = 0.5
    d_limit_m: float = 0.5
    phi_limit_rad: float = math.pi
    on_unknown: SafeReaction = SafeReaction()
    shutdown_stops: int = 5
    learn: str = "off"
    policy: bool = True
    tof: bool = False

    def __post_init__(self) -> None:
        for key in ("pose_timeout_s", "d_limit_m", "phi_limit_rad"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and not math.isnan(value) and value > 0):
                raise ValueError(f"{key} must be a number > 0, got {value!r}")
        if not (isinstance(self.shutdown_stops, int) and self.shutdown_stops >= 1):
            raise ValueError(f"shutdown_stops must be an int >= 1, got {self.shutdown_stops!r}")
        if self.learn not in LEARN_MODES:
            raise ValueError(f"learn must be one of {LEARN_MODES}, got {self.learn!r}")
        if not isinstance(self.on_unknown, SafeReaction):
            raise ValueError(f"on_unknown must be a SafeReaction, got {self.on_unknown!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DriveConfig:
        """Build from a mapping (``on_unknown`` as a mode string or a mapping); an unknown key
        is an error that names it."""
        check_keys(cls, data)
        data = dict(data)
        react = data.get("on_unknown")
        if isinstance(react, str):
            data["on_unknown"] = SafeReaction(react)
        elif isinstance(react, dict):
            check_keys(SafeReaction, react)
            data["on_unknown"] = SafeReaction(**react)
        return cls(**data)
