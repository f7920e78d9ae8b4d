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
- Rendering (``render_mode``): ``"rgb_array"``: ``render()`` returns an (H, W, 3) uint8 RGB
  frame; ``"human"``: every ``reset()`` and ``step()`` shows it in an OpenCV window (which
  needs a display; ``close()`` destroys the window), paced to ``metadata["render_fps"]``
  (one frame per control period). ``render_view`` chooses the frame:

  - ``"camera"`` (default): the onboard camera view (640 x 480 for the default calibration).
    With a ``camera`` it is the frame the observation was rendered from (the camera's BGR
    image as RGB); without, ``fepilot.sim.camera.Camera(effects=Effects.none())`` renders
    the robot's pose (built at the first frame: 1-2 s for its rays and texture).
  - ``"map"``: the track from above (the camera's ``build_texture`` at ``MAP_RESOLUTION``
    m per pixel, ``MAP_MARGIN`` m of floor around the track's bounds, its size padded to
    multiples of 16 pixels), the robot as a red triangle pointing along its heading and its
    trail since the reset as a blue line. World (x, y) lies in pixel (column, row) =
    floor((x - xmin + MAP_MARGIN) / MAP_RESOLUTION), floor((ymax + MAP_MARGIN - y) /
    MAP_RESOLUTION) for the track's ``bounds()`` (xmin, ymin, xmax, ymax); a map larger
    than ``MAP_MAX_SIZE`` is shown through a window of that size centred on the robot (a
    long straight road), clamped to the map.

  Frames are made only by ``render()`` (and, in ``"human"`` mode, by ``reset()`` and
  ``step()``): without a render mode ``step()`` does no rendering work at all, and
  rendering never draws from the episode's random generator.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import logger, spaces
from gymnasium.error import DependencyNotInstalled
from numpy.typing import NDArray

from fepilot.sim.track import Track
from fepilot.sim.vehicle import SensingNoise, Vehicle, VehicleConfig

RENDER_VIEWS = ("camera", "map")
#: RGB colours of the map view's robot marker and trail
MAP_ROBOT_RGB = (230, 30, 30)
MAP_TRAIL_RGB = (30, 120, 255)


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
    render_mode : {None, "rgb_array", "human"}
        See the module docstring; ``"human"`` raises ``DependencyNotInstalled`` on Linux
        without a display (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set).
    render_view : {"camera", "map"}
        What a rendered frame shows: the onboard camera view or a top-down map.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"],  # noqa: RUF012
                                "render_fps": 5}
    #: map view: ground size of a pixel (m), floor shown around the track's bounds (m) and
    #: the largest frame (width, height) in pixels
    MAP_RESOLUTION = 0.004
    MAP_MARGIN = 0.1
    MAP_MAX_SIZE = (800, 640)
    #: the OpenCV window of ``render_mode="human"``
    WINDOW_NAME = "fepilot/LaneFollowing-v0"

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
        render_view: str = "camera",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError("render_mode must be None, 'rgb_array' or 'human', "
                             f"got {render_mode!r}")
        if render_view not in RENDER_VIEWS:
            raise ValueError(f"render_view must be 'camera' or 'map', got {render_view!r}")
        if render_mode == "human" and not _has_display():
            raise DependencyNotInstalled(
                "render_mode='human' needs a display, but neither DISPLAY nor WAYLAND_DISPLAY "
                "is set; use render_mode='rgb_array' (e.g. with gymnasium's RecordVideo)")
        self.render_mode = render_mode
        self.render_view = render_view
        self.vehicle_config = vehicle or VehicleConfig()
        fps = 1.0 / self.vehicle_config.period  # one frame per control period
        self.metadata = {**type(self).metadata,
                         "render_fps": round(fps) if abs(fps - round(fps)) < 1e-9 else fps}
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
        self._frame: NDArray[np.uint8] | None = None  # the camera's last observed image (BGR)
        self._render_camera: Any = None
        self._map: _MapView | None = None
        self._trail: list[tuple[float, float]] | None = None  # map view only
        self._window = False
        self._shown_at = -math.inf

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
        if self.render_mode is not None and self.render_view == "map":
            self._trail = [(pose[0], pose[1])]
        obs, info = self._observe(lp), self._info(lp)
        if self.render_mode == "human":
            self._show()
        return obs, info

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
        if self._trail is not None:
            x, y, _ = self._vehicle.pose
            self._trail.append((x, y))
        obs, info = self._observe(lp), self._info(lp)
        if self.render_mode == "human":
            self._show()
        return obs, float(reward), terminated, bool(truncated), info

    # gymnasium types render() with a method-level TypeVar, which no concrete type matches
    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """The frame of ``render_view`` at the current pose (``"rgb_array"``: (H, W, 3) uint8
        RGB); ``"human"``: show it in the window and return None; no render mode: None."""
        if self.render_mode is None:
            logger.warn("LaneFollowingEnv.render() without a render_mode: pass "
                        "render_mode='rgb_array' or 'human' to the constructor")
            return None
        if self.render_mode == "human":
            self._show()
            return None
        return self._rgb_frame()

    def close(self) -> None:
        """Destroy the ``"human"`` window, if one was opened."""
        if self._window:
            import cv2

            try:
                cv2.destroyWindow(self.WINDOW_NAME)
            except cv2.error:  # pragma: no cover - already closed by the user
                pass
            self._window = False
        super().close()

    # ------------------------------------------------------------------ rendering
    def _rgb_frame(self) -> NDArray[np.uint8]:
        """The frame of ``render_view`` now, (H, W, 3) uint8 RGB."""
        if self._vehicle is None:
            raise RuntimeError("call reset() before render()")
        import cv2

        pose = self._vehicle.pose
        if self.render_view == "map":
            if self._map is None:
                self._map = _MapView(self.track, self.MAP_RESOLUTION, self.MAP_MARGIN,
                                     self.MAP_MAX_SIZE)
            return self._map.draw(pose, self._trail or [])
        frame = self._frame
        if frame is None:  # no observation camera: the project's camera, steady lighting
            if self._render_camera is None:
                from fepilot.sim.camera import Camera, Effects

                self._render_camera = Camera(effects=Effects.none())
            frame = self._render_camera.render(self.track, *pose)
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), dtype=np.uint8)

    def _show(self) -> None:
        """Show the current frame in the window, at most ``render_fps`` frames per second."""
        import cv2

        frame = self._rgb_frame()
        cv2.imshow(self.WINDOW_NAME, cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self._window = True
        wait = self._shown_at + 1.0 / float(self.metadata["render_fps"]) - time.perf_counter()
        cv2.waitKey(round(max(1.0, 1e3 * wait)))  # also lets the window draw
        self._shown_at = time.perf_counter()

    # ------------------------------------------------------------------ helpers
    def _observe(self, lp: Any) -> Any:
        box = self._pose_space
        image = None
        if self.camera is not None:
            assert self._vehicle is not None
            image = np.asarray(self.camera.render(self.track, *self._vehicle.pose,
                                                  rng=self.np_random), dtype=np.uint8)
            self._frame = image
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


def _has_display() -> bool:
    """Whether an OpenCV window can be shown: on Linux only with an X11 or Wayland display."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _MapView:
    """The map view: the track's top-down texture with the robot and its trail drawn on it.

    Parameters
    ----------
    track : Track
    res : float
        Ground size of a pixel, m.
    margin : float
        Floor shown around the track's bounds, m.
    max_size : (int, int)
        Largest frame (width, height); a larger map is seen through a window centred on the
        robot.
    """

    SHIFT = 4  # sub-pixel bits of the OpenCV drawing calls
    #: the robot's triangle in its own frame (m): tip ahead, two rear corners
    ROBOT = ((0.07, 0.0), (-0.04, 0.045), (-0.04, -0.045))

    def __init__(self, track: Track, res: float, margin: float,
                 max_size: tuple[int, int]) -> None:
        import cv2

        from fepilot.sim.camera import Appearance, build_texture

        app = Appearance(texture_res=res, margin=margin)
        tex = build_texture(track, app)
        img = cv2.cvtColor(tex.image, cv2.COLOR_BGR2RGB)
        h, w = img.shape[:2]
        floor = tuple(int(c) for c in app.floor[::-1])
        # sizes in multiples of 16 pixels, as video encoders like them
        self.base = cv2.copyMakeBorder(img, 0, -h % 16, 0, -w % 16, cv2.BORDER_CONSTANT,
                                       value=floor)
        self.x0, self.y1, self.res = tex.x0, tex.y1, res
        H, W = self.base.shape[:2]
        self.size = (min(W, max_size[0] // 16 * 16), min(H, max_size[1] // 16 * 16))

    def pixel(self, x: Any, y: Any) -> tuple[Any, Any]:
        """Column and row of world points on the whole map, pixel centres at integers."""
        return ((np.asarray(x) - self.x0) / self.res - 0.5,
                (self.y1 - np.asarray(y)) / self.res - 0.5)

    def origin(self, x: float, y: float) -> tuple[int, int]:
        """Top-left pixel of the window that shows the robot at (x, y)."""
        H, W = self.base.shape[:2]
        w, h = self.size
        u, v = self.pixel(x, y)
        return (int(np.clip(round(float(u)) - w // 2, 0, W - w)),
                int(np.clip(round(float(v)) - h // 2, 0, H - h)))

    def draw(self, pose: tuple[float, float, float],
             trail: list[tuple[float, float]]) -> NDArray[np.uint8]:
        """The frame (h, w, 3) uint8 RGB with the robot at ``pose`` and the ``trail``."""
        import cv2

        x, y, theta = pose
        ox, oy = self.origin(x, y)
        w, h = self.size
        frame = self.base[oy : oy + h, ox : ox + w].copy()
        scale = float(1 << self.SHIFT)

        def fixed(u: Any, v: Any) -> NDArray[np.int32]:
            pts = np.column_stack([np.ravel(u) - ox, np.ravel(v) - oy])
            return np.round(pts * scale).astype(np.int32)

        if len(trail) > 1:
            xy = np.asarray(trail, dtype=np.float64)
            cv2.polylines(frame, [fixed(*self.pixel(xy[:, 0], xy[:, 1]))], False,
                          MAP_TRAIL_RGB, 3, cv2.LINE_AA, self.SHIFT)
        c, s = math.cos(theta), math.sin(theta)
        body = np.asarray(self.ROBOT)
        wx = x + c * body[:, 0] - s * body[:, 1]
        wy = y + s * body[:, 0] + c * body[:, 1]
        cv2.fillConvexPoly(frame, fixed(*self.pixel(wx, wy)), MAP_ROBOT_RGB, cv2.LINE_AA,
                           self.SHIFT)
        return np.asarray(frame, dtype=np.uint8)


def lane_pose_observation(obs: Any) -> NDArray[np.float32]:
    """The [d, phi] part of an observation, with or without a camera image."""
    return np.asarray(obs["pose"] if isinstance(obs, dict) else obs, dtype=np.float32)
