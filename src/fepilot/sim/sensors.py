"""Lane sensors of the simulated world: how the loop turns the world into the controller's (d, phi).

A sensor is any object with ``measure(track, pose, rng, *, t, command)`` returning
``(d, phi, confidence)``; ``confidence`` is in [0, 1] or ``None`` when the sensor has no notion
of it. A non-finite ``d`` or ``phi`` means "no estimate this step". A sensor may also report the
road curvature at the robot in its attribute ``kappa`` (1/m; NaN when it does not know), which a
learned environment model uses (docs/learning.md). ``TruthSensor`` reads the ground truth and
adds ``SensingNoise``.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise

__all__ = ["LaneSensor", "TruthSensor"]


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
    curvature : bool
        Report the true road curvature in ``kappa`` (as a map would).
    preview : sequence of float
        Distances ahead along the road (m) at which the road's curvature is reported in
        ``kappa_ahead`` (a map's preview; with ``curvature``).
    """

    name = "truth"

    def __init__(self, noise: SensingNoise | None = None, curvature: bool = True,
                 preview: tuple[float, ...] = ()) -> None:
        self.noise = noise or SensingNoise()
        self.curvature = curvature
        self.preview = np.asarray(preview, dtype=np.float64)
        self.kappa = math.nan
        self.kappa_ahead: tuple[float, ...] = ()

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
        """True (d, phi) with noise; confidence ``None``. With ``curvature`` the road's
        curvature at the robot (a map's knowledge) is left in ``kappa``."""
        lp = track.lane_pose(*pose)
        self.kappa = float(lp.curvature) if self.curvature else math.nan
        self.kappa_ahead = (tuple(track.curvature_at(lp.s + self.preview).tolist())
                            if self.curvature and self.preview.size else ())
        d, phi = self.noise.apply(lp.d, lp.phi, rng)
        return d, phi, None
