"""A simulated Duckiebot on the ROS graph: the camera node's JPEG frames and wheels that obey.

It is the hardware fake of the vision tests: each frame is fepilot's simulated camera view at
the robot's true pose (``fepilot.sim.camera.Camera().render``), JPEG-encoded and published on
``/ROBOT/camera_node/image/compressed`` as Duckietown's camera node does; the pose moves with
the last ``car_cmd`` received (unicycle), and the true lane pose of every frame is kept by
its stamp.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2

from fepilot.sim.camera import Camera
from fepilot.sim.track import Track

ROBOT = "testbot"
NODE = "/fepilot_controller"
CAMERA_TOPIC = f"/{ROBOT}/camera_node/image/compressed"
LANE_POSE_TOPIC = f"{NODE}/lane_pose"
DEBUG_TOPIC = f"{NODE}/debug/image/compressed"

#: What a frame is made of: the view at the true pose (``None``: do not publish one) or bytes.
FrameMaker = Callable[["FakeDuckiebot", int], bytes | None]


def view(bot: FakeDuckiebot, k: int) -> bytes:
    """The camera's view at the robot's pose (JPEG quality 90)."""
    ok, buf = cv2.imencode(".jpg", bot.camera.render(bot.track, bot.x, bot.y, bot.theta),
                           [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


@dataclass
class Received:
    t: float  # receive time, monotonic
    msg: Any


class FakeDuckiebot:
    """The robot's camera and wheels, plus recorders of what the node publishes.

    Parameters
    ----------
    rospy : module
        The test's initialised rospy.
    track : Track
    s, d, phi : float
        Start: station on the track (m) and lane pose (m, rad).
    fps : float
        Camera frame rate.
    """

    def __init__(self, rospy: Any, track: Track, s: float = 0.5, d: float = 0.0,
                 phi: float = 0.0, fps: float = 20.0) -> None:
        from fepilot.ros.messages import duckietown_msgs, sensor_msgs
        from fepilot.ros.rosenv import import_ros_module

        std = import_ros_module("std_msgs.msg")
        self.rospy = rospy
        self.track = track
        self.camera = Camera()
        self.x, self.y, self.theta = track.pose_at(s, d, phi)
        self.camera.render(track, self.x, self.y, self.theta)  # builds the track's texture once
        self.fps = fps
        self.msgs = duckietown_msgs()
        self.Image = sensor_msgs().CompressedImage
        self.String = std.String
        self.lock = threading.Lock()
        self.v = self.omega = 0.0
        self.cmds: list[Received] = []
        self.poses: list[Received] = []
        self.debug: list[Received] = []
        #: true (d, phi, s) of each published frame, by its stamp (ns)
        self.truth: dict[int, tuple[float, float, float]] = {}
        self.frames_published = 0
        self.image_pub = rospy.Publisher(CAMERA_TOPIC, self.Image, queue_size=2)
        self.gesture_pub = rospy.Publisher("/gesture_command", self.String, queue_size=10)
        self.subs = [
            rospy.Subscriber(f"/{ROBOT}/joy_mapper_node/car_cmd", self.msgs.Twist2DStamped,
                             self._on_cmd, queue_size=100),
            rospy.Subscriber(LANE_POSE_TOPIC, self.msgs.LanePose, self._record(self.poses),
                             queue_size=100),
            rospy.Subscriber(DEBUG_TOPIC, self.Image, self._record(self.debug), queue_size=100),
        ]

    def _on_cmd(self, msg: Any) -> None:
        with self.lock:
            self.v, self.omega = msg.v, msg.omega
            self.cmds.append(Received(time.monotonic(), msg))

    def _record(self, into: list[Received]) -> Callable[[Any], None]:
        def cb(msg: Any) -> None:
            with self.lock:
                into.append(Received(time.monotonic(), msg))
        return cb

    def close(self) -> None:
        for s in self.subs:
            s.unregister()
        self.image_pub.unregister()
        self.gesture_pub.unregister()

    def connected(self, timeout: float = 30.0) -> None:
        """Wait until the node listens to the camera and gestures and its commands reach us."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                ok = len(self.cmds) > 0
            if (ok and self.image_pub.get_num_connections() > 0
                    and self.gesture_pub.get_num_connections() > 0):
                return
            time.sleep(0.05)
        raise AssertionError("the node did not connect to the fake robot's topics")

    def _move(self, dt: float) -> None:
        with self.lock:
            v, w = self.v, self.omega
        if abs(w) > 1e-9:  # exact unicycle over the interval, the command held
            self.x += v / w * (math.sin(self.theta + w * dt) - math.sin(self.theta))
            self.y += v / w * (math.cos(self.theta) - math.cos(self.theta + w * dt))
        else:
            self.x += v * dt * math.cos(self.theta)
            self.y += v * dt * math.sin(self.theta)
        self.theta += w * dt

    def lane_pose(self) -> tuple[float, float, float]:
        """True (d, phi, s) now."""
        lp = self.track.lane_pose(self.x, self.y, self.theta)
        return float(lp.d), float(lp.phi), float(lp.s)

    def run(self, seconds: float, gesture: str | None = "F", frames: FrameMaker | None = view,
            move: bool = True) -> tuple[float, float]:
        """Drive for ``seconds``: a frame (``frames``; None: the camera is silent) and a gesture
        each camera period, the pose following the commands. Returns (t_start, t_end)."""
        period = 1.0 / self.fps
        t0 = t_prev = next_t = time.monotonic()
        k = 0
        while (now := time.monotonic()) - t0 < seconds:
            if move:
                self._move(now - t_prev)
            t_prev = now
            data = None if frames is None else frames(self, k)
            if data is not None:
                msg = self.Image(format="jpeg", data=data)
                msg.header.stamp = self.rospy.Time.now()
                msg.header.frame_id = f"{ROBOT}/camera_optical_frame"
                self.truth[msg.header.stamp.to_nsec()] = self.lane_pose()
                self.image_pub.publish(msg)
                self.frames_published += 1
            if gesture is not None:
                self.gesture_pub.publish(self.String(data=gesture))
            k += 1
            next_t += period
            if next_t < time.monotonic():  # late (a slow machine): keep the rate, no burst
                next_t = time.monotonic()
            time.sleep(max(0.0, next_t - time.monotonic()))
        return t0, time.monotonic()

    def cmds_between(self, t0: float, t1: float) -> list[tuple[float, float]]:
        with self.lock:
            return [(c.msg.v, c.msg.omega) for c in self.cmds if t0 <= c.t <= t1]

    def poses_between(self, t0: float, t1: float) -> list[Any]:
        with self.lock:
            return [p.msg for p in self.poses if t0 <= p.t <= t1]
