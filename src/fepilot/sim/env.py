"""Gymnasium environment ``fepilot/LaneFollowing-v0``: lane following on the simulated testbed.

- Observation: the measured lane pose ``[d, phi]`` (float32, m and rad) with ``SensingNoise``;
  with a ``camera`` (any object with ``render(track, x, y, theta, rng=None)`` returning a
  (480, 640, 3) uint8 image, e.g. ``fepilot.sim.camera.Camera``) a Dict ``{"pose", "image"}``.
  With an ``estimator`` too (any object with ``reset()`` and ``process(frame, dt, v, omega)``
  returning an object with ``d, phi, confidence, known``, e.g.
  ``fepilot.perception.estimator.LanePoseEstimator``; ``fepilot.experiments.vision.vision_env``
  builds this), ``pose`` is the lane pose estimated from the image (the last known one while
  the estimate is unknown), and the image is part of the observation only when
  ``image_observation`` is true.
- Action: ``[v, omega]`` in the Box the wheels can produce, |v| <= wheel_speed_max and
  |omega| <= 2 wheel_speed_max / wheel_base; held for one control period (0.2 s).
- Reward: progress along the road in the step (m), minus 1 when the robot leaves its lane.
- Terminated: the robot's centre is more than ``offroad_d`` from the lane centre line, or the
  end of a straight road is reached. Truncated: after ``max_steps``.
- Info: the ground truth (pose, true lane pose, curvature, segment, station, time); with an
  estimator also ``known`` and ``confidence`` of the estimate.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise, Vehicle, VehicleConfig


class LaneFollowingEnv(gym.Env):
    """Lane following on the paper's loop or a straight road.

    Parameters
    ----------
    track : "loop", "loop-cw", "straight" or Track
    vehicle : VehicleConfig, optional
    sensing : SensingNoise, optional
    max_steps : int
        Episode length before truncation (600 steps = 120 s).
    offroad_d : float
        |d_true| beyond which the episode terminates, m (default: one lane width).
    start_spread : (float, float)
        Half ranges of the uniform initial d (m) and phi (rad) around the lane centre.
    random_start : bool
        Start at a uniformly random station of a loop (else at its start).
    camera : object, optional
        Adds the ``"image"`` observation (see the module docstring).
    estimator : object, optional
        Lane-pose estimator run on the camera image (needs ``camera``): the observed pose is
        its estimate instead of the noisy ground truth.
    image_observation : bool, optional
        Whether the observation includes the image (default: with a camera and no estimator).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        track: str | Track = "loop",
        vehicle: VehicleConfig | None = None,
        sensing: SensingNoise | None = None,
        max_steps: int = 600,
        offroad_d: float | None = None,
        start_spread: tuple[float, float] = (0.02, 0.1),
        random_start: bool = True,
        camera: Any = None,
        render_mode: str | None = None,
        estimator: Any = None,
        image_observation: bool | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"LaneFollowingEnv renders nothing; got render_mode={render_mode!r}")
        self.vehicle_config = vehicle or VehicleConfig()
        self.sensing = sensing or SensingNoise()
        if isinstance(track, Track):
            self.track = track
        elif track in ("loop", "loop-cw"):
            self.track = Track.loop(clockwise=track == "loop-cw")
        elif track == "straight":
            self.track = Track.straight(0.3 * max_steps * self.vehicle_config.period + 1.0)
        else:
            raise ValueError(
                f"track must be 'loop', 'loop-cw', 'straight' or a Track, got {track!r}")
        if max_steps < 1:
            raise ValueError("max_steps must be >= 1")
        self.max_steps = int(max_steps)
        self.offroad_d = float(offroad_d if offroad_d is not None else self.track.lane_width)
        self.start_spread = (float(start_spread[0]), float(start_spread[1]))
        self.random_start = bool(random_start)
        if estimator is not None and camera is None:
            raise ValueError("LaneFollowingEnv: an estimator needs a camera")
        self.camera = camera
        self.estimator = estimator
        self.image_observation = bool(camera is not None and (
            estimator is None if image_observation is None else image_observation))
        self._last_action = (0.0, 0.0)
        self._first = True
        self._est_pose = np.zeros(2)
        self._est_info: dict[str, Any] = {}
        ws, L = self.vehicle_config.wheel_speed_max, self.vehicle_config.wheel_base
        self._action_box = spaces.Box(np.array([-ws, -2 * ws / L], dtype=np.float32),
                                       np.array([ws, 2 * ws / L], dtype=np.float32),
                                       dtype=np.float32)
        self.action_space = self._action_box
        pose_space = spaces.Box(np.array([-1.0, -math.pi], dtype=np.float32),
                                np.array([1.0, math.pi], dtype=np.float32), dtype=np.float32)
        self._pose_space = pose_space
        if not self.image_observation:
            self.observation_space: spaces.Space[Any] = pose_space
        else:
            self.observation_space = spaces.Dict({
                "pose": pose_space,
                "image": spaces.Box(0, 255, (480, 640, 3), dtype=np.uint8),
            })
        self._vehicle: Vehicle | None = None
        self._steps = 0
        self._s = 0.0

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Start an episode; ``options`` may give ``pose`` (x, y, theta), or ``s``, ``d``, ``phi``.
        """
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - {"pose", "s", "d", "phi"}
        if unknown:
            raise ValueError(f"unknown reset option {sorted(unknown)[0]!r}")
        rng = self.np_random
        if "pose" in opts:
            pose = tuple(float(v) for v in opts["pose"])
            if len(pose) != 3:
                raise ValueError("reset option 'pose' must be (x, y, theta)")
        else:
            s = opts.get("s")
            if s is None:
                s = float(rng.uniform(0, self.track.length)) if (
                    self.random_start and self.track.closed) else 0.0
            d = opts.get("d", float(rng.uniform(-1, 1)) * self.start_spread[0])
            phi = opts.get("phi", float(rng.uniform(-1, 1)) * self.start_spread[1])
            pose = self.track.pose_at(float(s), float(d), float(phi))
        self._vehicle = Vehicle(self.vehicle_config, (pose[0], pose[1], pose[2]), rng)
        self._steps = 0
        if self.estimator is not None:
            self.estimator.reset()
        self._first = True
        self._last_action = (0.0, 0.0)
        self._est_pose = np.zeros(2)
        lp = self.track.lane_pose(*self._vehicle.pose)
        self._s = float(lp.s)
        return self._observe(lp), self._info(lp)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Hold ``action`` = [v, omega] (clipped to the action space) for one period."""
        if self._vehicle is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be two finite numbers [v, omega], got {action!r}")
        a = np.clip(a, self._action_box.low, self._action_box.high)
        self._last_action = (float(a[0]), float(a[1]))
        self._vehicle.step(float(a[0]), float(a[1]))
        self._steps += 1
        lp = self.track.lane_pose(*self._vehicle.pose)
        ds = float(lp.s) - self._s
        if self.track.closed:  # across the lap seam
            ds -= self.track.length * round(ds / self.track.length)
        self._s = float(lp.s)
        out_of_lane = abs(lp.d) > 0.5 * self.track.lane_width
        reward = ds - (1.0 if out_of_lane else 0.0)
        end = (not self.track.closed) and lp.s >= self.track.length - 0.3
        terminated = bool(abs(lp.d) > self.offroad_d or end)
        truncated = self._steps >= self.max_steps
        return self._observe(lp), float(reward), terminated, bool(truncated), self._info(lp)

    # ------------------------------------------------------------------ helpers
    def _observe(self, lp: Any) -> Any:
        box = self._pose_space
        image = None
        if self.camera is not None:
            assert self._vehicle is not None
            image = np.asarray(self.camera.render(self.track, *self._vehicle.pose,
                                                  rng=self.np_random), dtype=np.uint8)
        if self.estimator is not None:
            assert image is not None
            if self._first:
                e = self.estimator.process(image)
            else:
                e = self.estimator.process(image, self.vehicle_config.period,
                                           *self._last_action)
            self._first = False
            if e.known:  # unknown: keep observing the last known estimate
                self._est_pose = np.array([e.d, e.phi])
            self._est_info = {"known": bool(e.known), "confidence": float(e.confidence)}
            d, phi = float(self._est_pose[0]), float(self._est_pose[1])
        else:
            d, phi = self.sensing.apply(lp.d, lp.phi, self.np_random)
        pose = np.clip(np.array([d, phi], dtype=np.float32), box.low, box.high)
        if not self.image_observation:
            return pose
        return {"pose": pose, "image": image}

    def _info(self, lp: Any) -> dict[str, Any]:
        assert self._vehicle is not None
        x, y, theta = self._vehicle.pose
        return {"x": x, "y": y, "theta": theta, "d_true": lp.d, "phi_true": lp.phi,
                "curvature": lp.curvature, "segment": lp.segment, "s": lp.s,
                "t": self._vehicle.t, "wheels": self._vehicle.wheels, **self._est_info}


def lane_pose_observation(obs: Any) -> NDArray[np.float32]:
    """The [d, phi] part of an observation, with or without a camera image."""
    return np.asarray(obs["pose"] if isinstance(obs, dict) else obs, dtype=np.float32)
