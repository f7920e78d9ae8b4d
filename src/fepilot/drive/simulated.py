"""The simulated world as the drive loop's pose source and actuator.

Per control period the sensor measures the lane pose at the vehicle's true pose (truth plus
noise, or the rendered camera and the estimator) and pushes it into the loop — or tells the loop
that it does not know the pose; the loop's command is then held by the vehicle for one period.
The controller sees only what the sensor reports; the ground truth stays here, for logs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from fepilot.sim.sensors import LaneSensor
from fepilot.sim.track import Track
from fepilot.sim.vehicle import Vehicle

if TYPE_CHECKING:
    from fepilot.drive.loop import DriveLoop, Step

__all__ = ["SimulatedRobot"]


class SimulatedRobot:
    """Track, vehicle and lane sensor, coupled to a :class:`~fepilot.drive.loop.DriveLoop`.

    Parameters
    ----------
    track : Track
    vehicle : Vehicle
    sensor : LaneSensor
    rng : numpy.random.Generator, optional
        The sensor's noise.
    """

    def __init__(self, track: Track, vehicle: Vehicle, sensor: LaneSensor,
                 rng: np.random.Generator | None = None) -> None:
        self.track = track
        self.vehicle = vehicle
        self.sensor = sensor
        self.rng = rng
        self.command = (0.0, 0.0)
        self.confidence: float | None = None

    def sense(self, loop: DriveLoop, t: float, real_time: bool = False) -> bool:
        """Measure at the true pose at simulated time ``t`` (s) and push the result into
        ``loop``: stamped ``t`` (simulated time), or with ``real_time`` by the loop's own clock
        once the measurement is done (a slow camera frame then ages like a real one).

        Returns whether the loop accepted an estimate.
        """
        d, phi, self.confidence = self.sensor.measure(
            self.track, self.vehicle.pose, self.rng, t=t, command=self.command)
        now = None if real_time else t
        if math.isfinite(d) and math.isfinite(phi):
            kappa = getattr(self.sensor, "kappa", math.nan)
            ahead = getattr(self.sensor, "kappa_ahead", ())
            return loop.on_lane_pose(d, phi, now=now, kappa=kappa, kappa_ahead=ahead)
        loop.on_pose_unknown(now=now)
        return False

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Put the robot back at ``pose``, at rest, and reset the sensor."""
        self.vehicle.reset(pose)
        self.sensor.reset()
        self.command = (0.0, 0.0)

    def actuate(self, step: Step) -> tuple[float, float, float]:
        """Hold the step's command for one period; returns the new world pose."""
        self.command = (step.v, step.omega)
        return self.vehicle.step(step.v, step.omega)
