"""The rospy glue of fepilot's Duckiebot node: topics in, topics out, a 5 Hz loop.

It subscribes to ``/NAME/lane_filter_node/lane_pose`` (duckietown_msgs/LanePose) and
``/gesture_command`` (std_msgs/String), publishes ``/NAME/joy_mapper_node/car_cmd``
(duckietown_msgs/Twist2DStamped) once per control period and the LED pattern on
``/NAME/led_emitter_node/led_pattern`` (red while the barrier is active, as in the authors' node),
and optionally runs the TCP link server of :mod:`fepilot.link.server`. All decisions are made by
:class:`fepilot.drive.loop.DriveLoop`; this module only converts messages. With
``learn = "online"`` the loop learns the environment model from the robot's transitions and the
posterior is saved as ``env_model.npz`` in the output folder when the node stops.

With ``perception = "vision"`` the lane pose comes from the camera instead:
``/NAME/camera_node/image/compressed`` (sensor_msgs/CompressedImage) feeds
:class:`fepilot.ros.vision.CameraPoseSource` (fepilot's own estimator, on its own thread), whose
estimates are published on ``~lane_pose`` (duckietown_msgs/LanePose) and, optionally, drawn over
the frame on ``~debug/image/compressed``.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from fepilot.drive.loop import DriveLoop, Step, log_columns
from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.recording.csvlog import RunLog
from fepilot.recording.mcap import McapLog
from fepilot.recording.sinks import fan_out
from fepilot.ros.calibration import calibration_dir, load_calibration
from fepilot.ros.config import LED_BARRIER, LED_NORMAL, LedIndicator, NodeConfig
from fepilot.ros.messages import duckietown_msgs, sensor_msgs
from fepilot.ros.rosenv import RosUnavailableError, import_ros_module, import_rospy
from fepilot.rover.controller import Controller

if TYPE_CHECKING:  # imported when needed: OpenCV and the estimator only for "vision"
    from fepilot.ros.vision import CameraPoseSource, FrameResult

__all__ = ["DEBUG_IMAGE_TOPIC", "LANE_POSE_OUT_TOPIC", "LED_PATTERNS", "NodeOptions", "run_node"]

#: Where ``perception = "vision"`` publishes its estimate (node-private).
LANE_POSE_OUT_TOPIC = "~lane_pose"
#: Where it publishes the debug overlay (node-private, JPEG), with ``debug_image``.
DEBUG_IMAGE_TOPIC = "~debug/image/compressed"
#: rospy's receive buffer of the camera subscription: larger than a frame, or rospy lets
#: frames queue up in the socket despite ``queue_size=1``.
_IMAGE_BUFF_SIZE = 2**24

#: Colours of the five Duckiebot LEDs (front-left, rear-left, top, rear-right, front-right).
LED_PATTERNS: dict[str, tuple[str, ...]] = {
    LED_NORMAL: ("white", "red", "white", "red", "white"),  # Duckietown's CAR_DRIVING
    LED_BARRIER: ("red",) * 5,  # the authors: red while the barrier is active
}
_RGBA: dict[str, tuple[float, float, float, float]] = {
    "white": (1.0, 1.0, 1.0, 1.0),
    "red": (1.0, 0.0, 0.0, 1.0),
}


def tof_reading(r: float, min_range: float, max_range: float) -> float:
    """The gap (m) a ``sensor_msgs/Range`` reading means: beyond ``max_range`` (or +inf)
    nothing ahead, inf; below ``min_range`` (or -inf, REP 117's "too close to quantify") the
    minimum; NaN stays NaN (the drive loop rejects it)."""
    r = float(r)
    if math.isnan(r):
        return r
    if r > max_range:
        return math.inf
    return max(r, float(min_range))


@dataclass(frozen=True)
class NodeOptions:
    """Run options of the node beyond :class:`NodeConfig`.

    Attributes
    ----------
    link_host, link_port : str, int or None
        Run the TCP link server on this address (``link_port=None``: no server).
    link_token : str or None
        Shared secret of the link's JSON protocol.
    mcap_path : Path or None
        Write an MCAP recording here.
    out_dir : Path or None
        Write ``config.toml`` and ``log.csv`` here.
    seed : int or None
        Seed of the sampler's generator (``sampler = "random"``).
    duration_s : float or None
        Stop by itself after this long (s); None runs until SIGINT/SIGTERM.
    calibration_dir : Path or None
        ``perception = "vision"``: the Duckietown calibration directory (None:
        :func:`fepilot.ros.calibration.calibration_dir`, i.e. ``$DUCKIETOWN_CALIBRATION`` or
        ``/data/config/calibrations``).
    debug_image : bool
        ``perception = "vision"``: publish the overlay of segments and estimate on
        ``~debug/image/compressed``.
    learn : {"off", "online"}
        Learn the environment model online (the controller needs a learnable one).
    foxglove : (str, int) or None
        Stream the node's records live to Foxglove from a WebSocket server on (host, port)
        (the MCAP channels; no world pose or track: a real robot knows neither).
    """

    link_host: str = "127.0.0.1"
    link_port: int | None = None
    link_token: str | None = None
    mcap_path: Path | None = None
    out_dir: Path | None = None
    seed: int | None = None
    duration_s: float | None = None
    calibration_dir: Path | None = None
    debug_image: bool = False
    learn: str = "off"
    foxglove: tuple[str, int] | None = None


def _say(text: str) -> None:
    print(f"fepilot ros: {text}", flush=True)


def _led_message(msgs: Any, color_rgba: Any, pattern: str, stamp: Any) -> Any:
    colors = LED_PATTERNS[pattern]
    msg = msgs.LEDPattern()
    msg.header.stamp = stamp
    msg.color_list = list(colors)
    msg.rgb_vals = [color_rgba(*_RGBA[c]) for c in colors]
    msg.color_mask = [1] * len(colors)
    msg.frequency = 0.0
    msg.frequency_mask = [0] * len(colors)
    return msg


def _camera_source(rospy: Any, config: NodeConfig, options: NodeOptions, loop: DriveLoop,
                   msgs: Any, calibration: Any) -> CameraPoseSource:
    """The camera subscription, the estimator's thread and the ``~lane_pose`` (and debug image)
    publishers of ``perception = "vision"``."""
    from fepilot.perception.estimator import LanePoseEstimator
    from fepilot.ros.vision import CameraPoseSource

    image_cls = sensor_msgs().CompressedImage
    pub_pose = rospy.Publisher(LANE_POSE_OUT_TOPIC, msgs.LanePose, queue_size=1)
    pub_debug = (rospy.Publisher(DEBUG_IMAGE_TOPIC, image_cls, queue_size=1)
                 if options.debug_image else None)

    def publish_estimate(r: FrameResult) -> None:
        stamp = r.ref if r.stamp > 0 else rospy.Time.now()  # the frame's own stamp
        pose = msgs.LanePose(d=r.d, phi=r.phi, curvature=r.estimate.curvature,
                             in_lane=r.accepted,
                             status=msgs.LanePose.NORMAL if r.accepted else msgs.LanePose.ERROR)
        pose.header.stamp = stamp
        pub_pose.publish(pose)
        if pub_debug is not None and r.overlay_jpeg is not None:
            image = image_cls(format="jpeg", data=r.overlay_jpeg)
            image.header.stamp = stamp
            pub_debug.publish(image)

    camera = CameraPoseSource(LanePoseEstimator(calibration), loop, on_result=publish_estimate,
                              on_warning=lambda text: _say(f"warning: {text}"),
                              overlay=options.debug_image).start()

    def _on_image(msg: Any) -> None:
        camera.submit(msg.data, msg.header.stamp.to_sec(), ref=msg.header.stamp)

    rospy.Subscriber(config.camera_topic, image_cls, _on_image, queue_size=1,
                     buff_size=_IMAGE_BUFF_SIZE)
    return camera


def run_node(config: NodeConfig, controller: Controller, options: NodeOptions) -> int:
    """Run the node until SIGINT/SIGTERM (or ``options.duration_s``); returns an exit code.

    On the way out it publishes ``config.shutdown_stops`` zero commands, spaced by
    ``config.shutdown_interval_s``, then closes the logs.

    Raises
    ------
    RosUnavailableError
        If rospy cannot be imported or no ROS master answers.
    FileNotFoundError, ValueError
        ``perception = "vision"``: the camera calibration is missing or malformed (checked
        before anything else).
    """
    vision = config.perception == "vision"
    if vision:
        calibration, files = load_calibration(
            options.calibration_dir if options.calibration_dir is not None
            else calibration_dir(), config.robot)
    elif options.debug_image:
        raise ValueError("debug_image needs perception 'vision'")
    rospy = import_rospy()
    rosgraph = import_ros_module("rosgraph")
    std_msgs = import_ros_module("std_msgs.msg")
    msgs = duckietown_msgs()
    if not rosgraph.is_master_online():
        raise RosUnavailableError(
            f"no ROS master answers at {rosgraph.get_master_uri()} (start roscore, or set "
            "ROS_MASTER_URI to the robot's master, e.g. http://ROBOT.local:11311)")

    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    mcap = csv = server = camera = live = None
    try:
        if options.mcap_path is not None:
            mcap = McapLog(options.mcap_path, metadata={"robot": config.robot, "node": "ros"})
            mcap.attach(time.time(), "config.toml", controller.params.to_toml())
        if options.foxglove is not None:
            from fepilot.recording.foxglove import FoxgloveLive

            live = FoxgloveLive(*options.foxglove, world=False, name=f"fepilot {config.robot}")
            _say(f"Foxglove server on {live.url}")
        if options.out_dir is not None:
            out = Path(options.out_dir)
            out.mkdir(parents=True, exist_ok=True)
            (out / "config.toml").write_text(controller.params.to_toml(), encoding="utf-8")
            csv = RunLog(out / "log.csv", extra_columns=log_columns(controller))
        inbox = PreferenceInbox(config.gesture_timeout_s, config.safe_mode,
                                operators=config.operators)
        loop = DriveLoop(controller, config.drive_config(options.learn), inbox,
                         np.random.default_rng(options.seed), mcap=fan_out(mcap, live), csv=csv)
        led = LedIndicator()

        rospy.init_node(config.node_name, anonymous=False, disable_signals=True)
        pub_cmd = rospy.Publisher(config.car_cmd_topic, msgs.Twist2DStamped, queue_size=1)
        pub_led = rospy.Publisher(config.led_topic, msgs.LEDPattern, queue_size=1, latch=True)

        def _on_pose(msg: Any) -> None:
            loop.on_lane_pose(msg.d, msg.phi)

        def _on_gesture(msg: Any) -> None:
            loop.on_gesture(msg.data, source="ros:" + config.gesture_topic)

        if vision:
            _say(f"camera calibration: {files.intrinsic}, {files.extrinsic}")
            if files.uses_default:
                _say("warning: no calibration of this robot's own: using Duckietown's "
                     "default.yaml (calibrate the camera for an accurate lane pose)")
            camera = _camera_source(rospy, config, options, loop, msgs, calibration)
        else:
            rospy.Subscriber(config.lane_pose_topic, msgs.LanePose, _on_pose, queue_size=1)
        rospy.Subscriber(config.gesture_topic, std_msgs.String, _on_gesture, queue_size=10)
        if config.tof:
            sensor = sensor_msgs()

            def _on_range(msg: Any) -> None:
                loop.on_range(tof_reading(msg.range, msg.min_range, msg.max_range))

            rospy.Subscriber(config.tof_topic, sensor.Range, _on_range, queue_size=1)
            _say(f"time-of-flight: {config.tof_topic}")
        if options.link_port is not None:
            server = LinkServer(inbox, host=options.link_host, port=options.link_port,
                                token=options.link_token).start()
            _say(f"link server listening on {options.link_host}:{server.port}")

        def publish(step: Step) -> None:
            cmd = msgs.Twist2DStamped()
            cmd.header.stamp = rospy.Time.now()
            cmd.v, cmd.omega = step.v, step.omega
            pub_cmd.publish(cmd)
            if camera is not None:
                camera.command_sent(step.v, step.omega)
            pattern = led.change(step)
            if pattern is not None:
                pub_led.publish(_led_message(msgs, std_msgs.ColorRGBA, pattern, cmd.header.stamp))

        halt_lock = threading.Lock()
        halted = threading.Event()

        def drive(step: Step) -> None:
            with halt_lock:
                if not halted.is_set():
                    publish(step)

        def halt() -> None:
            """Zero velocity, several times; once, from whichever path stops the node first."""
            stop.set()
            with halt_lock:
                if halted.is_set():
                    return
                halted.set()
                _say("stopping: publishing zero velocity")
                for step in loop.shutdown_steps():
                    publish(step)
                    time.sleep(config.shutdown_interval_s)
                time.sleep(0.2)  # let the last messages leave before the connections close

        # rospy runs this before closing the publishers when the node is shut down from outside
        # (rosnode kill, a second node of the same name, the master going down).
        rospy.on_shutdown(halt)
        source = (f"{config.camera_topic} (vision)" if vision else config.lane_pose_topic)
        _say(f"ready: {source} -> {config.car_cmd_topic} "
             f"(preset M={controller.M}, dt={controller.params.dt} s)")
        period = float(controller.params.dt)
        t_start = next_t = time.monotonic()
        try:
            while not stop.is_set() and not rospy.is_shutdown():
                drive(loop.step())
                if (options.duration_s is not None
                        and time.monotonic() - t_start >= options.duration_s):
                    break
                next_t += period
                delay = next_t - time.monotonic()
                if delay < 0:  # overran: keep the period, drop the missed ticks
                    next_t = time.monotonic()
                    delay = 0.0
                stop.wait(delay)
        finally:  # also on an error: the robot must not keep its last command
            halt()
        return 0
    finally:
        if camera is not None:
            camera.stop()
            _say(f"vision: {camera.stats.summary()}")
        if server is not None:
            server.stop()
        if mcap is not None:
            mcap.close()
        if live is not None:
            live.close()
        if csv is not None:
            csv.close()
        if (options.learn == "online" and options.out_dir is not None
                and hasattr(controller.environment_model, "save")):
            path = Path(options.out_dir) / "env_model.npz"
            controller.environment_model.save(path)
            _say(f"environment model saved: {path}")
        if "rospy" in sys.modules:
            sys.modules["rospy"].signal_shutdown("fepilot node stopped")
        for s, h in old_handlers.items():
            signal.signal(s, h)
