"""Configuration of the ROS node: its robot, topics and the safety rules it hands to the
drive loop (:class:`fepilot.drive.loop.DriveLoop`, where those rules live and are tested
without ROS), and the LED indicator of the barrier.
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass

from fepilot.drive.config import DriveConfig
from fepilot.drive.loop import Step

__all__ = ["LED_BARRIER", "LED_NORMAL", "PERCEPTIONS", "LedIndicator", "NodeConfig"]

#: Where the node's lane pose comes from: Duckietown's lane filter, or fepilot's own estimator
#: on the camera's images.
PERCEPTIONS: tuple[str, ...] = ("lane-filter", "vision")

LED_NORMAL = "normal"
LED_BARRIER = "barrier"
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_TOPIC = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class NodeConfig:
    """Configuration of the ROS node.

    Attributes
    ----------
    robot : str
        The Duckiebot's name (the ROS namespace of its nodes).
    pose_timeout_s : float
        Longest age (s) of the last finite lane pose before the robot is stopped.
    gesture_timeout_s : float
        Silence (s) of the gesture driver after which the safe mode applies.
    safe_mode : str
        ``"stop"`` or ``"agent"`` (uniform q(u): the agent follows the lane on its own).
    shutdown_stops : int
        Zero commands published on shutdown.
    shutdown_interval_s : float
        Spacing (s) of those zero commands.
    gesture_topic : str
        Topic of the gesture strings (std_msgs/String).
    node_name : str
        The ROS node name.
    d_limit_m, phi_limit_rad : float
        Lane poses beyond these magnitudes (m, rad) are rejected as implausible (Duckietown's
        lane filter reports d within about [-0.15, 0.3] m and phi within [-1.5, 1.5] rad).
    perception : str
        ``"lane-filter"`` (subscribe to Duckietown's lane pose) or ``"vision"`` (estimate it from
        the camera's images, :mod:`fepilot.ros.vision`).
    operators : str
        ``"single"`` (one driver at a time) or ``"shared"`` (the gesture topic and every link
        connection pooled, docs/pooling.md).
    tof : bool
        Read the front time-of-flight sensor (``tof_topic``): its gap to the robot ahead enters
        the policy, and a range older than ``pose_timeout_s`` stops the robot (docs/fleet.md).
    """

    robot: str
    pose_timeout_s: float = 0.5
    gesture_timeout_s: float = 1.0
    safe_mode: str = "stop"
    shutdown_stops: int = 5
    shutdown_interval_s: float = 0.05
    gesture_topic: str = "/gesture_command"
    node_name: str = "fepilot_controller"
    d_limit_m: float = 0.5
    phi_limit_rad: float = math.pi
    perception: str = "lane-filter"
    operators: str = "single"
    tof: bool = False

    def __post_init__(self) -> None:
        if not _NAME.match(self.robot):
            raise ValueError(f"robot name {self.robot!r} is not a valid ROS name "
                             "(a letter, then letters, digits or '_')")
        for key in ("pose_timeout_s", "gesture_timeout_s", "d_limit_m", "phi_limit_rad"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a finite number > 0, got {value!r}")
        if self.safe_mode not in ("stop", "agent"):
            raise ValueError(f"safe_mode must be 'stop' or 'agent', got {self.safe_mode!r}")
        if not (isinstance(self.shutdown_stops, int) and self.shutdown_stops >= 1):
            raise ValueError(f"shutdown_stops must be an int >= 1, got {self.shutdown_stops!r}")
        if not (math.isfinite(self.shutdown_interval_s) and self.shutdown_interval_s >= 0):
            raise ValueError(f"shutdown_interval_s must be >= 0, got {self.shutdown_interval_s!r}")
        if not _TOPIC.match(self.gesture_topic):
            raise ValueError(f"gesture_topic {self.gesture_topic!r} is not a valid ROS topic")
        if not _NAME.match(self.node_name):
            raise ValueError(f"node_name {self.node_name!r} is not a valid ROS name")
        if self.operators not in ("single", "shared"):
            raise ValueError(f"operators must be 'single' or 'shared', got {self.operators!r}")
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")

    def drive_config(self, learn: str = "off") -> DriveConfig:
        """The safety rules of this node for the drive loop."""
        return DriveConfig(pose_timeout_s=self.pose_timeout_s, d_limit_m=self.d_limit_m,
                           phi_limit_rad=self.phi_limit_rad, shutdown_stops=self.shutdown_stops,
                           learn=learn, tof=self.tof)

    @property
    def tof_topic(self) -> str:
        """``/NAME/front_center_tof_driver_node/range`` (sensor_msgs/Range, Duckietown's
        ``tof_driver``)."""
        return f"/{self.robot}/front_center_tof_driver_node/range"

    @property
    def lane_pose_topic(self) -> str:
        """``/NAME/lane_filter_node/lane_pose`` (duckietown_msgs/LanePose)."""
        return f"/{self.robot}/lane_filter_node/lane_pose"

    @property
    def camera_topic(self) -> str:
        """``/NAME/camera_node/image/compressed`` (sensor_msgs/CompressedImage, JPEG)."""
        return f"/{self.robot}/camera_node/image/compressed"

    @property
    def car_cmd_topic(self) -> str:
        """``/NAME/joy_mapper_node/car_cmd`` (duckietown_msgs/Twist2DStamped)."""
        return f"/{self.robot}/joy_mapper_node/car_cmd"

    @property
    def led_topic(self) -> str:
        """``/NAME/led_emitter_node/led_pattern`` (duckietown_msgs/LEDPattern)."""
        return f"/{self.robot}/led_emitter_node/led_pattern"


class LedIndicator:
    """The LED pattern follows the barrier flag: red while it is active, normal otherwise."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._led: str | None = None

    def change(self, step: Step) -> str | None:
        """The LED pattern to publish after ``step`` (``LED_BARRIER`` while the barrier is
        active, ``LED_NORMAL`` otherwise), or None if it is unchanged."""
        want = LED_BARRIER if step.barrier else LED_NORMAL
        with self._lock:
            if want == self._led:
                return None
            self._led = want
        return want
