"""Lane sensors: how the experiment loop turns the simulated world into the controller's (d, phi).

A sensor is any object with ``measure(track, pose, rng, *, t, command)`` returning
``(d, phi, confidence)``; ``confidence`` is in [0, 1] or ``None`` when the sensor has no notion
of it. A non-finite ``d`` or ``phi`` means "no estimate this step": the loop then holds the last
valid estimate. ``TruthSensor`` (``--perception truth``) reads the ground truth and adds
``SensingNoise``; ``VisionSensor`` (``--perception vision``, ``fepilot.experiments.vision``)
renders the onboard camera and runs the lane-pose estimator. Other sensors plug in through
``register_sensor`` without any change to the loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise

SAFE_MODES = ("stop", "slow")


@dataclass(frozen=True)
class SafeReaction:
    """What the controller's command becomes while the lane pose is unknown.

    Attributes
    ----------
    mode : "stop" or "slow"
        Stop: (0, 0). Slow: v and omega scaled by ``slow_factor``.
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



@runtime_checkable
class LaneSensor(Protocol):
    """What the experiment loop needs from a lane-pose sensor."""

    name: str

    def reset(self) -> None:
        """Forget any state (a filter's belief) before a run."""

    def measure(
        self,
        track: Track,
        pose: tuple[float, float, float],
        rng: np.random.Generator | None,
        *,
        t: float,
        command: tuple[float, float],
    ) -> tuple[float, float, float | None]:
        """The estimated (d, phi) at world ``pose`` and time ``t``, and a confidence.

        ``command`` is the (v, omega) sent during the previous period (for a filter's predict
        step).
        """
        ...


class TruthSensor:
    """Ground-truth lane pose plus Gaussian sensing noise.

    Parameters
    ----------
    noise : SensingNoise
    """

    name = "truth"

    def __init__(self, noise: SensingNoise | None = None) -> None:
        self.noise = noise or SensingNoise()

    def reset(self) -> None:
        """Nothing to forget."""

    def measure(
        self,
        track: Track,
        pose: tuple[float, float, float],
        rng: np.random.Generator | None,
        *,
        t: float,
        command: tuple[float, float],
    ) -> tuple[float, float, float | None]:
        """True (d, phi) with noise; confidence ``None``."""
        lp = track.lane_pose(*pose)
        d, phi = self.noise.apply(lp.d, lp.phi, rng)
        return d, phi, None


def _vision(noise: SensingNoise | None = None, **kwargs: Any) -> LaneSensor:
    # imported on demand: the camera pipeline (OpenCV, the estimator) only when asked for
    from fepilot.experiments.vision import make_vision_sensor

    return make_vision_sensor(noise=noise, **kwargs)


SensorFactory = Callable[..., LaneSensor]
_FACTORIES: dict[str, SensorFactory] = {"truth": TruthSensor, "vision": _vision}


def register_sensor(name: str, factory: SensorFactory) -> None:
    """Make ``--perception NAME`` build a sensor with ``factory(noise=SensingNoise, **kw)``."""
    _FACTORIES[name] = factory


def perception_names() -> list[str]:
    """Names accepted by ``make_sensor`` (``truth``, ``vision`` and any registered)."""
    return sorted(_FACTORIES)


def make_sensor(name: str, noise: SensingNoise | None = None, **kwargs: Any) -> LaneSensor:
    """Build the sensor registered as ``name``."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown perception {name!r}; available: {', '.join(sorted(_FACTORIES))}")
    return _FACTORIES[name](noise=noise, **kwargs)
