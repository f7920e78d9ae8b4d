"""``fepilot ros``: the ROS 1 node that drives a real Duckiebot (replaces its lane controller)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fepilot.cli.foxglove import add_foxglove_argument, foxglove_address
from fepilot.cli.learning import (
    add_learning_arguments,
    add_operator_arguments,
    learning_overrides,
    operator_overrides,
)
from fepilot.ros.calibration import CALIBRATION_ENV, DEFAULT_CALIBRATION_DIR
from fepilot.rover.params import preset_names


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    p = sub.add_parser(
        "ros",
        help="run the ROS node on a Duckiebot (lane pose + gestures -> car_cmd)",
        description="Subscribe to /NAME/lane_filter_node/lane_pose and /gesture_command, publish "
        "the integrated policy's command on /NAME/joy_mapper_node/car_cmd at the control rate "
        "and the barrier on /NAME/led_emitter_node/led_pattern. Needs rospy (Debian's "
        "python3-rospy or a ROS Noetic setup) and a running ROS master (ROS_MASTER_URI). "
        "SIGINT/SIGTERM publish zero velocity several times, then exit. With --perception vision "
        "the node estimates the lane pose itself from /NAME/camera_node/image/compressed "
        "(no Duckietown lane filter needed) and publishes it on ~lane_pose.",
    )
    p.add_argument("--robot", required=True, metavar="NAME",
                   help="the Duckiebot's name (ROS namespace of its nodes)")
    p.add_argument("--preset", default="full_lap",
                   help=f"parameter preset ({', '.join(preset_names())}) or a TOML file "
                   "(default full_lap)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. --set sampler=random (repeatable)")
    p.add_argument("--link-port", type=int, default=None, metavar="PORT",
                   help="also run the TCP link server for gesture programs (5005: the authors' "
                   "port; 0: any free port); default: no link server")
    p.add_argument("--link-host", default="127.0.0.1", metavar="HOST",
                   help="address of the link server (default 127.0.0.1; 0.0.0.0 to accept the "
                   "operator's laptop)")
    p.add_argument("--link-token", default=None, metavar="SECRET",
                   help="shared secret of the link's JSON protocol (refuses the byte protocol)")
    p.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                   help="write an MCAP recording (lane pose, preference, command, policy)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write config.toml and log.csv (the authors' columns) into DIR")
    add_foxglove_argument(p, "the node's lane pose, preference, policy, command and events "
                          "(no world pose or track on a real robot)")
    p.add_argument("--pose-timeout", type=float, default=0.5, metavar="S",
                   help="stop when no finite lane pose arrived for S seconds (default 0.5)")
    p.add_argument("--gesture-timeout", type=float, default=1.0, metavar="S",
                   help="apply the safe mode when the gesture driver is silent for S seconds "
                   "(default 1)")
    p.add_argument("--safe-mode", choices=["stop", "agent"], default="stop",
                   help="without a gesture driver: stop (default) or let the agent follow the "
                   "lane on its own")
    add_operator_arguments(p)
    p.add_argument("--tof", action="store_true",
                   help="read the front time-of-flight sensor (/NAME/front_center_tof_driver_node"
                   "/range): the gap to the robot ahead enters the policy, and a range older "
                   "than --pose-timeout stops the robot (docs/fleet.md)")
    p.add_argument("--gesture-topic", default="/gesture_command", metavar="TOPIC",
                   help="std_msgs/String topic of the gestures (default /gesture_command)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop by itself after S seconds (default: run until SIGINT)")
    p.add_argument("--seed", type=int, default=None, help="seed of the random sampler")
    p.add_argument("--perception", choices=("lane-filter", "vision"), default="lane-filter",
                   help="where the lane pose comes from: lane-filter (default: Duckietown's "
                   "/NAME/lane_filter_node/lane_pose) or vision (fepilot's estimator on "
                   "/NAME/camera_node/image/compressed)")
    p.add_argument("--calibration", type=Path, default=None, metavar="DIR",
                   help="--perception vision: Duckietown calibration directory "
                   "(camera_intrinsic/NAME.yaml, camera_extrinsic/NAME.yaml, else default.yaml "
                   f"in each); default ${CALIBRATION_ENV}, else {DEFAULT_CALIBRATION_DIR}")
    p.add_argument("--debug-image", action="store_true",
                   help="--perception vision: publish the detected segments and the estimate "
                   "over the frame on ~debug/image/compressed (JPEG)")
    add_learning_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fepilot.cli.policy import parse_overrides
    from fepilot.drive.loop import environment_model
    from fepilot.ros.config import NodeConfig
    from fepilot.ros.node import NodeOptions, run_node
    from fepilot.ros.rosenv import RosUnavailableError
    from fepilot.rover.controller import Controller
    from fepilot.rover.params import load_preset

    config = NodeConfig(robot=args.robot, pose_timeout_s=args.pose_timeout,
                        gesture_timeout_s=args.gesture_timeout, safe_mode=args.safe_mode,
                        gesture_topic=args.gesture_topic, perception=args.perception,
                        operators=args.operators, tof=args.tof)
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0, got {args.duration}")
    if args.perception != "vision" and (args.calibration is not None or args.debug_image):
        raise ValueError("--calibration and --debug-image apply only to --perception vision")
    foxglove = None if args.foxglove is None else foxglove_address(args.foxglove, "ros")
    if args.learn == "online" and args.out is None:
        raise ValueError("--learn online needs --out DIR (where env_model.npz is saved)")
    params = load_preset(args.preset, **{**learning_overrides(args), **operator_overrides(args),
                                         **parse_overrides(args.set)})
    controller = Controller(params, seed=args.seed, environment_model=environment_model(
        params.dt, args.learn, args.env_model, args.estimator))
    options = NodeOptions(link_host=args.link_host, link_port=args.link_port,
                          link_token=args.link_token, mcap_path=args.mcap, out_dir=args.out,
                          seed=args.seed, duration_s=args.duration,
                          calibration_dir=args.calibration, debug_image=args.debug_image,
                          learn=args.learn, foxglove=foxglove)
    try:
        return run_node(config, controller, options)
    except RosUnavailableError as exc:
        print(f"fepilot ros: error: {exc}", file=sys.stderr)
        return 3
