"""The sensor registry of ``--perception``: ``truth`` (ground truth plus noise, in
:mod:`fepilot.sim.sensors`) and ``vision`` (the onboard camera and the lane-pose estimator,
:mod:`fepilot.experiments.vision`). Other sensors plug in through ``register_sensor`` without any
change to the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fepilot.rover.lookahead import preview_distances
from fepilot.sim.sensors import LaneSensor, TruthSensor
from fepilot.sim.vehicle import SensingNoise

__all__ = ["LaneSensor", "TruthSensor", "make_sensor", "perception_names", "register_sensor"]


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


def make_sensor(name: str, noise: SensingNoise | None = None, params: Any = None,
                **kwargs: Any) -> LaneSensor:
    """Build the sensor registered as ``name``; with the controller's ``params`` and their
    ``preview``, the truth sensor reports the road's curvature ahead where the look-ahead's
    stages start (a map's preview, docs/horizon.md)."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown perception {name!r}; available: {', '.join(sorted(_FACTORIES))}")
    if name == "truth" and params is not None and getattr(params, "preview", False):
        kwargs.setdefault("preview", preview_distances(params.horizon, params.v_ref, params.dt))
    return _FACTORIES[name](noise=noise, **kwargs)
