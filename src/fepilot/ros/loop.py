"""The ROS node's control loop without ROS: inputs, safety rules, one step per control period.

The rospy glue (:mod:`fepilot.ros.node`) only moves messages in and out; everything that decides
what the robot does lives here and is tested without ROS:

- a lane pose is accepted only if d and phi are finite and plausible (|d| <= ``d_limit_m``,
  |phi| <= ``phi_limit_rad``); a NaN or absurd pose never reaches the controller, it counts as
  no pose;
- no accepted pose for longer than ``pose_timeout_s`` (default 0.5 s) -> (0, 0);
- a pose source that reports "unknown" (the camera estimator's weak evidence,
  :meth:`DriveLoop.on_pose_unknown`) -> (0, 0) at once, until the next accepted pose;
- the preference in force comes from a :class:`~fepilot.link.inbox.PreferenceInbox` fed by the
  gesture topic and, optionally, the TCP link (silence longer than its timeout -> safe mode);
  an unknown gesture string is treated as Stop, as in the authors' node;
- a command that is not finite (never expected from the controller) becomes (0, 0);
- shutdown yields ``shutdown_stops`` zero commands.
"""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fepilot.link.inbox import PreferenceInbox
from fepilot.recording.csvlog import RunLog
from fepilot.recording.mcap import McapLog
from fepilot.rover.controller import Controller, RoverPolicy
from fepilot.rover.preferences import Preference

__all__ = ["CSV_EXTRA_COLUMNS", "LED_BARRIER", "LED_NORMAL", "PERCEPTIONS", "DriveLoop",
           "NodeConfig", "Step"]

#: Where the node's lane pose comes from: Duckietown's lane filter, or fepilot's own estimator
#: on the camera's images.
PERCEPTIONS: tuple[str, ...] = ("lane-filter", "vision")

#: Columns the node's CSV log has beyond :data:`fepilot.recording.csvlog.COLUMNS`.
CSV_EXTRA_COLUMNS: tuple[str, ...] = ("pose_age_s",)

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
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")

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


@dataclass(frozen=True)
class Step:
    """What one control step decided.

    ``reason`` is ``"control"`` (the policy chose), ``"stop"`` (Stop preference), ``"no_pose"``
    (no finite pose yet), ``"stale_pose"`` (older than the timeout), ``"unknown_pose"`` (the
    pose source said it does not know), ``"invalid"`` (the controller failed or gave a
    non-finite command) or ``"shutdown"``.
    """

    t: float
    step: int
    v: float
    omega: float
    preference: Preference
    barrier: bool
    reason: str
    pose: tuple[float, float] | None = None
    pose_age_s: float | None = None
    policy: RoverPolicy | None = field(default=None, repr=False)

    @property
    def moving(self) -> bool:
        """Whether the command is not (0, 0)."""
        return self.v != 0.0 or self.omega != 0.0


class DriveLoop:
    """The node's state machine: feed it poses and gestures, call :meth:`step` every period.

    Parameters
    ----------
    controller : Controller
        The integrated controller.
    config : NodeConfig
        Node configuration (timeouts, safe mode).
    inbox : PreferenceInbox, optional
        Where preferences wait; default: one built from ``config``. Pass the same inbox to the
        TCP link server so both sources feed the same controller.
    rng : numpy.random.Generator, optional
        For ``sampler = "random"``.
    mcap : McapLog, optional
        Receives every pose, preference, command, policy and safety event.
    csv : RunLog, optional
        Receives one row per step (the authors' columns).
    clock : callable, optional
        Monotonic clock (s) used when methods get no ``now``; default :func:`time.monotonic`.

    Notes
    -----
    Methods are thread-safe: ROS callbacks and the TCP server run on their own threads.
    """

    def __init__(
        self,
        controller: Controller,
        config: NodeConfig,
        inbox: PreferenceInbox | None = None,
        rng: np.random.Generator | None = None,
        mcap: McapLog | None = None,
        csv: RunLog | None = None,
        clock: Any = None,
    ) -> None:
        self.controller = controller
        self.config = config
        self.inbox = inbox if inbox is not None else PreferenceInbox(
            config.gesture_timeout_s, config.safe_mode)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.mcap = mcap
        self.csv = csv
        self._clock = clock if callable(clock) else time.monotonic
        self._lock = threading.Lock()
        self._pose: tuple[float, float] | None = None
        self._t_pose: float | None = None
        self._unknown = False
        self._t0 = self._clock()
        self._wall0 = time.time()
        self._steps = 0
        self._led: str | None = None
        self._last_reason: str | None = None
        self._last_pref: Preference | None = None
        self.poses_accepted = 0
        self.poses_rejected = 0
        self.poses_unknown = 0
        self.gestures_unknown = 0

    # -- inputs --------------------------------------------------------------------------
    def _now(self, now: float | None) -> float:
        return float(self._clock()) if now is None else float(now)

    def _log_t(self, now: float) -> float:
        """MCAP time: wall-clock seconds of a monotonic instant."""
        return max(0.0, self._wall0 + (now - self._t0))

    def on_lane_pose(self, d: float, phi: float, now: float | None = None) -> bool:
        """A lane pose arrived; returns False (and ignores it) unless it is finite and plausible."""
        t = self._now(now)
        ok = (abs(float(d)) <= self.config.d_limit_m  # False for NaN too
              and abs(float(phi)) <= self.config.phi_limit_rad)
        with self._lock:
            if ok:
                self._pose = (float(d), float(phi))
                self._t_pose = t
                self._unknown = False
                self.poses_accepted += 1
            else:
                self.poses_rejected += 1
        if self.mcap is not None:
            self.mcap.lane_pose(self._log_t(t), d, phi)
            if not ok:
                self.mcap.log(self._log_t(t), f"invalid lane pose ignored: d={d}, phi={phi}",
                              level="warning")
        return ok

    def on_pose_unknown(self, now: float | None = None) -> None:
        """The pose source reports that it does not know the pose (e.g. the camera estimator's
        evidence is too weak): zero commands from the next step until a pose is accepted."""
        t = self._now(now)
        with self._lock:
            self._unknown = True
            self.poses_unknown += 1
        if self.mcap is not None:
            self.mcap.lane_pose(self._log_t(t), math.nan, math.nan)

    def on_gesture(self, text: str, now: float | None = None, source: str = "ros") -> Preference:
        """A gesture string arrived (``"F"``, ``"L"``, ``"R"``, ``"S"``, ``""`` = none, ...).

        An unknown string is treated as Stop, as in the authors' node. Returns the parsed
        preference (whether or not the inbox accepted it from this source).
        """
        t = self._now(now)
        try:
            pref = Preference.parse(text)
        except ValueError:
            pref = Preference.STOP
            with self._lock:
                self.gestures_unknown += 1
            if self.mcap is not None:
                self.mcap.log(self._log_t(t), f"unknown gesture {text!r} treated as Stop",
                              level="warning")
        self.inbox.submit(pref, source, t=t)
        return pref

    # -- the control step ----------------------------------------------------------------
    def step(self, now: float | None = None) -> Step:
        """Decide the command of this control period."""
        t = self._now(now)
        pref = self.inbox.current(t)
        with self._lock:
            pose, t_pose, unknown = self._pose, self._t_pose, self._unknown
            k = self._steps
            self._steps += 1
        age = None if t_pose is None else t - t_pose
        policy: RoverPolicy | None = None
        v = omega = 0.0
        barrier = False
        if pose is None:
            reason = "no_pose"
        elif unknown:
            reason = "unknown_pose"
        elif age is not None and age > self.config.pose_timeout_s:
            reason = "stale_pose"
        else:
            try:
                policy = self.controller.policy(np.array(pose), pref)
                v, omega = self.controller.act(np.array(pose), pref, rng=self.rng)
                barrier = policy.barrier
                reason = "stop" if pref is Preference.STOP else "control"
            except ValueError:
                v = omega = 0.0
                reason = "invalid"
            if not (math.isfinite(v) and math.isfinite(omega)):
                v = omega = 0.0
                reason = "invalid"
        used = None if reason in ("no_pose", "stale_pose", "unknown_pose") else pose
        result = Step(t - self._t0, k, float(v), float(omega), pref, bool(barrier), reason,
                      used, age, policy)
        self._record(t, result)
        return result

    def shutdown_steps(self, now: float | None = None) -> list[Step]:
        """The zero commands to publish on shutdown (``config.shutdown_stops`` of them)."""
        t = self._now(now)
        out = []
        for _ in range(self.config.shutdown_stops):
            with self._lock:
                k = self._steps
                self._steps += 1
            step = Step(t - self._t0, k, 0.0, 0.0, Preference.STOP, False, "shutdown")
            out.append(step)
        self._record(t, out[0])
        return out

    def led_change(self, step: Step) -> str | None:
        """The LED pattern to publish after ``step`` (``LED_BARRIER`` red while the barrier is
        active, ``LED_NORMAL`` otherwise), or None if it is unchanged."""
        want = LED_BARRIER if step.barrier else LED_NORMAL
        with self._lock:
            if want == self._led:
                return None
            self._led = want
        return want

    # -- logging -------------------------------------------------------------------------
    def _record(self, t: float, s: Step) -> None:
        if self.mcap is not None:
            lt = self._log_t(t)
            if s.reason != self._last_reason and s.reason not in ("control", "stop"):
                self.mcap.log(lt, f"zero command: {s.reason}", level="warning")
            if s.preference is not self._last_pref:
                self.mcap.preference(lt, s.preference)
            self.mcap.command(lt, s.v, s.omega, barrier=s.barrier)
            if s.policy is not None:
                self.mcap.policy(lt, s.policy.actions, s.policy.probs, chosen=(s.v, s.omega),
                                 barrier=s.barrier)
        self._last_reason = s.reason
        self._last_pref = s.preference
        if self.csv is not None:
            u_ref = self.controller.u_ref(s.preference)
            self.csv.write(
                time=s.t, step=s.step,
                d=None if s.pose is None else s.pose[0],
                phi=None if s.pose is None else s.pose[1],
                gesture_v=u_ref[0], gesture_omega=u_ref[1],
                chosen_v=s.v, chosen_omega=s.omega, barrier=s.barrier,
                preference=s.preference, pose_age_s=s.pose_age_s,
            )
