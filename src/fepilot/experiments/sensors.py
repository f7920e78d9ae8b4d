"""Lane sensors: how the experiment loop turns the simulated world into the controller's (d, phi).

A sensor is any object with ``measure(track, pose, rng, *, t, command)`` returning
``(d, phi, confidence)``; ``confidence`` is in [0, 1] or ``None`` when the sensor has no notion
of it. A non-finite ``d`` or ``phi`` means "no estimate this step": the loop then holds the last
valid estimate. ``TruthSensor`` (``--perception truth``) reads the ground truth and adds
``SensingNoise``; a camera-based sensor (``--perception vision``) plugs in through
``register_sensor`` without any change to the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise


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


SensorFactory = Callable[..., LaneSensor]
_FACTORIES: dict[str, SensorFactory] = {"truth": TruthSensor}


def register_sensor(name: str, factory: SensorFactory) -> None:
    """Make ``--perception NAME`` build a sensor with ``factory(noise=SensingNoise, **kw)``."""
    _FACTORIES[name] = factory


def perception_names() -> list[str]:
    """Names accepted by ``make_sensor`` (``truth``, and what the camera block registers)."""
    _load_plugins()
    return sorted(_FACTORIES)


def make_sensor(name: str, noise: SensingNoise | None = None, **kwargs: Any) -> LaneSensor:
    """Build the sensor registered as ``name``."""
    _load_plugins()
    if name not in _FACTORIES:
        raise ValueError(f"unknown perception {name!r}; available: {', '.join(sorted(_FACTORIES))}")
    return _FACTORIES[name](noise=noise, **kwargs)


def _load_plugins() -> None:
    # The camera pipeline registers "vision" from fepilot.experiments.vision_sensor when it
    # exists (another block); its absence is normal.
    import importlib

    try:
        importlib.import_module("fepilot.experiments.vision_sensor")
    except ModuleNotFoundError as exc:
        if exc.name != "fepilot.experiments.vision_sensor":
            raise
