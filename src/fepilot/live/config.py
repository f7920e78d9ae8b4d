"""Configuration of the live system (``fepilot serve``): one frozen dataclass, validated."""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from fepilot.core.config import check_keys

TRACKS: tuple[str, ...] = ("loop", "straight")
SAFE_MODES: tuple[str, ...] = ("stop", "agent")


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and any loopback address (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LiveConfig:
    """Settings of one live run.

    Attributes
    ----------
    preset : str
        Controller preset name or TOML path (``"full_lap"`` by default: the live track is the loop).
    seed : int
        Seed of every random generator of the run.
    duration : float
        Run length in seconds of wall time; ``inf`` runs until stopped.
    out : Path or None
        Folder for ``log.csv``, ``metrics.json``, ``config.toml``; None writes no files.
    track : {"loop", "straight"}
        The paper's loop or a straight road of ``straight_length`` metres.
    straight_length : float
        Length of the straight road, m.
    substep : float
        Simulator integration step, s (the control period must be a whole multiple of it).
    camera_fps : float
        Rate at which onboard camera frames are rendered and encoded, frames/s.
    jpeg_quality : int
        JPEG quality of the shared camera stream (1..100).
    link_host, link_port : str, int
        Where the operator link (TCP) listens; port 0 picks a free one.
    link_token : str or None
        Shared secret of the link's JSON protocol (the byte protocol is then refused).
    timeout_s : float
        Driver silence after which the safe mode applies, s.
    safe_mode : {"stop", "agent"}
        Without a driver: Stop, or the agent's own task with a uniform q(u).
    ideal : bool
        Simulate without sensing or actuation noise (default: the experiments' testbed, with a
        little of both).
    history_s : float
        Length of the state history kept for viewers (plots), s.
    perception : {"truth", "vision"}
        The controller's lane pose: ground truth plus sensing noise, or the onboard camera and
        the lane-pose estimator.
    on_unknown : {"stop", "slow"}
        The command while the vision estimate is unknown.
    mcap : Path or None
        Also record the run as an MCAP file (lane pose, preference, policy, command, camera).
    foxglove_host, foxglove_port : str, int or None
        Also stream the run live to Foxglove from a WebSocket server there (the MCAP channels,
        the robot's world pose and the track); port 0 picks a free one, None: no stream.
    learn : {"off", "online"}
        Learn the environment model from the run's transitions (docs/learning.md).
    env_model : Path or None
        Start from this saved environment-model posterior (``env_model.npz``); with ``learn``
        off it is used as it is.
    robots : int
        Robots on the road (1-8): robot 0 as always, the others spread along the loop, each
        with its own drive loop, inbox and time-of-flight gap (docs/fleet.md); the console picks
        which one to watch and drive, a JSON link message's ``robot`` which one it drives.
    operators : {"single", "shared"}
        One driver at a time (the first to send; default), or every operator (link
        connections, console sessions) pooled in the generative model with their trust
        (docs/pooling.md, docs/trust.md).
    """

    preset: str = "full_lap"
    seed: int = 0
    duration: float = math.inf
    out: Path | None = None
    track: str = "loop"
    straight_length: float = 20.0
    substep: float = 0.01
    camera_fps: float = 20.0
    jpeg_quality: int = 80
    link_host: str = "127.0.0.1"
    link_port: int = 5005
    link_token: str | None = None
    timeout_s: float = 1.0
    safe_mode: str = "stop"
    ideal: bool = False
    history_s: float = 60.0
    perception: str = "truth"
    on_unknown: str = "stop"
    mcap: Path | None = None
    foxglove_host: str = "127.0.0.1"
    foxglove_port: int | None = None
    learn: str = "off"
    env_model: Path | None = None
    operators: str = "single"
    robots: int = 1

    def __post_init__(self) -> None:
        for name in ("out", "mcap", "env_model"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))
        for name in ("duration", "straight_length", "substep", "camera_fps", "timeout_s",
                     "history_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"LiveConfig.{name} must be a positive number, got {value!r}")
            if name != "duration" and not math.isfinite(value):
                raise ValueError(f"LiveConfig.{name} must be finite, got {value!r}")
        if not isinstance(self.ideal, bool):
            raise ValueError(f"LiveConfig.ideal must be true or false, got {self.ideal!r}")
        if self.track not in TRACKS:
            raise ValueError(f"LiveConfig.track must be one of {TRACKS}, got {self.track!r}")
        if self.perception not in ("truth", "vision"):
            raise ValueError(f"LiveConfig.perception must be 'truth' or 'vision', got "
                             f"{self.perception!r}")
        if self.on_unknown not in ("stop", "slow"):
            raise ValueError(f"LiveConfig.on_unknown must be 'stop' or 'slow', got "
                             f"{self.on_unknown!r}")
        if self.learn not in ("off", "online"):
            raise ValueError(f"LiveConfig.learn must be 'off' or 'online', got {self.learn!r}")
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or not (
                1 <= self.robots <= 8):
            raise ValueError(f"LiveConfig.robots must be an integer in 1..8, got {self.robots!r}")
        if self.operators not in ("single", "shared"):
            raise ValueError(f"LiveConfig.operators must be 'single' or 'shared', got "
                             f"{self.operators!r}")
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(
                f"LiveConfig.safe_mode must be one of {SAFE_MODES}, got {self.safe_mode!r}")
        if not isinstance(self.jpeg_quality, int) or not 1 <= self.jpeg_quality <= 100:
            raise ValueError(
                f"LiveConfig.jpeg_quality must be in 1..100, got {self.jpeg_quality!r}")
        if not isinstance(self.link_port, int) or not 0 <= self.link_port <= 65535:
            raise ValueError(f"LiveConfig.link_port must be in 0..65535, got {self.link_port!r}")
        if self.foxglove_port is not None and (
                not isinstance(self.foxglove_port, int) or isinstance(self.foxglove_port, bool)
                or not 0 <= self.foxglove_port <= 65535):
            raise ValueError(f"LiveConfig.foxglove_port must be in 0..65535, got "
                             f"{self.foxglove_port!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"LiveConfig.seed must be an integer, got {self.seed!r}")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> LiveConfig:
        """Build from a mapping; an unknown key is an error that names it."""
        check_keys(cls, values)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (the token is never included)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "link_token":
                out["link_token_required"] = value is not None
                continue
            if isinstance(value, Path):
                value = str(value)
            if isinstance(value, float) and not math.isfinite(value):
                value = None
            out[f.name] = value
        return out
