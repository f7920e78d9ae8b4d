"""The vision sensor of the closed loop: the simulated onboard camera + the lane-pose estimator.

``VisionSensor`` is a ``LaneSensor`` (``fepilot.experiments.sensors``): each control period it
renders the robot's view at its true pose (``fepilot.sim.camera.Camera``, random lighting, blur
and noise drawn from the run's sensing generator), moves the estimator's belief by the command
held over the period and updates it with the frame (``fepilot.perception``). When the evidence
is too weak the estimate is "unknown": ``measure`` returns non-finite (d, phi) and the loop
holds the last estimate while ``SafeReaction`` (stop or slow down) shapes the command.
``vision_env`` builds the Gymnasium environment with the same camera + estimator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.perception.estimator import LaneEstimate, LanePoseEstimator
from fepilot.sim.camera import Camera, Effects
from fepilot.sim.env import LaneFollowingEnv
from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise

__all__ = ["VisionSensor", "make_vision_sensor", "vision_env"]

class VisionSensor:
    """Camera + lane-pose estimator as a ``LaneSensor`` (``--perception vision``).

    Parameters
    ----------
    camera : Camera, optional
        Default: ``Camera()`` (Duckiebot-like, default lighting / blur / noise ranges).
    estimator : LanePoseEstimator, optional
        Default: one using the camera's calibration.
    """

    name = "vision"

    def __init__(self, camera: Camera | None = None,
                 estimator: LanePoseEstimator | None = None) -> None:
        self.camera = camera or Camera()
        self.estimator = estimator or LanePoseEstimator(self.camera.calibration)
        self.frame: NDArray[np.uint8] | None = None
        self.last: LaneEstimate | None = None
        self.kappa = math.nan  # curvature of the estimated road shape, 1/m
        #: World poses (K, 3) of the other robots on the road, drawn into the next frame.
        self.others: NDArray[np.float64] | None = None
        self._t: float | None = None

    def reset(self) -> None:
        """Forget the belief (the next measurement starts from a uniform one)."""
        self.estimator.reset()
        self._t = None

    def measure(
        self,
        track: Track,
        pose: tuple[float, float, float],
        rng: np.random.Generator | None,
        *,
        t: float,
        command: tuple[float, float],
    ) -> tuple[float, float, float | None]:
        """Render at the true ``pose`` and estimate; (nan, nan, confidence) when unknown."""
        self.frame = self.camera.render(track, *pose, rng, others=self.others)
        if self._t is None:
            e = self.estimator.process(self.frame)
        else:
            v, omega = command
            e = self.estimator.process(self.frame, max(t - self._t, 0.0), float(v),
                                       float(omega))
        self._t = float(t)
        self.last = e
        self.kappa = float(e.curvature) if e.known else math.nan  # the road shape's curvature
        if not e.known:
            return math.nan, math.nan, e.confidence
        return e.d, e.phi, e.confidence


def make_vision_sensor(noise: SensingNoise | None = None, **kwargs: Any) -> VisionSensor:
    """Factory registered as ``vision`` in ``fepilot.experiments.sensors``.

    ``noise`` (the truth sensor's Gaussian noise) does not apply: the camera's ``Effects``
    are the vision sensor's noise. ``kwargs`` go to ``VisionSensor``; ``effects`` (an
    ``Effects`` or a mapping) builds the camera.
    """
    effects = kwargs.pop("effects", None)
    if effects is not None and "camera" not in kwargs:
        eff = effects if isinstance(effects, Effects) else Effects.from_dict(dict(effects))
        kwargs["camera"] = Camera(effects=eff)
    return VisionSensor(**kwargs)


def vision_env(camera: Camera | None = None, image: bool = False,
               **kwargs: Any) -> LaneFollowingEnv:
    """``LaneFollowingEnv`` whose observation is the lane pose estimated from the camera.

    Parameters
    ----------
    camera : Camera, optional
    image : bool
        Also return the camera image: a Dict observation ``{"pose", "image"}``.
    **kwargs
        Passed to ``LaneFollowingEnv`` (track, vehicle, max_steps, ...). ``info`` keeps the
        ground truth, plus ``known`` and ``confidence`` of the estimate.
    """
    cam = camera or Camera()
    return LaneFollowingEnv(camera=cam, estimator=LanePoseEstimator(cam.calibration),
                            image_observation=image, **kwargs)
