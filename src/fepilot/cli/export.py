"""``fepilot export``: a recorded run as a ROS 1 bag or a ROS 2 bag (Duckietown's topics)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

#: Exit code when the optional rosbags package is missing (as ``fepilot ros`` without ROS).
EXIT_UNAVAILABLE = 3


def register(subparsers: Any) -> None:
    """Add the ``export`` sub-command."""
    p = subparsers.add_parser(
        "export",
        help="write a recorded run (run.mcap or log.csv) as a ROS 1 or ROS 2 bag",
        description="Write a run folder (its run.mcap if present, else its log.csv) as a bag "
        "with Duckietown's message types on a Duckiebot's topics: duckietown_msgs/LanePose on "
        "/NAME/lane_filter_node/lane_pose, duckietown_msgs/Twist2DStamped on "
        "/NAME/joy_mapper_node/car_cmd, the camera's JPEGs as sensor_msgs/CompressedImage on "
        "/NAME/camera_node/image/compressed (MCAP only) and the preference as std_msgs/String "
        "on /gesture_command (when it changes). Non-finite lane poses and commands and "
        "unreadable log.csv rows are skipped and counted. Needs the rosbags package "
        "(pip install 'fepilot[rosbag]').",
    )
    p.add_argument("run", type=Path, metavar="RUN_DIR",
                   help="a run folder (or a run.mcap / log.csv file)")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--rosbag", type=Path, metavar="FILE",
                     help="write a ROS 1 bag file (rosbag play, rqt_bag)")
    out.add_argument("--ros2bag", type=Path, metavar="DIR",
                     help="write a ROS 2 bag folder (ros2 bag play)")
    p.add_argument("--robot", default="duckiebot", metavar="NAME",
                   help="the Duckiebot's name, the namespace of its topics (default duckiebot)")
    p.add_argument("--no-images", action="store_true",
                   help="leave the camera frames out")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3",
                   help="--ros2bag: storage plugin (default sqlite3, which every ROS 2 "
                   "distribution ships; mcap is the default of Iron and later)")
    p.add_argument("--epoch", type=float, default=None, metavar="S",
                   help="seconds added to the run's times (default: 1700000000, i.e. "
                   "2023-11-14 22:13:20 UTC, for a simulated run whose clock starts at 0; "
                   "0 for a run on wall time)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing bag at the output path")
    p.set_defaults(func=run)


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns * 1e-9, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-4]


def run(args: argparse.Namespace) -> int:
    from fepilot.recording.rosbag import RosbagsUnavailableError, export_rosbag

    ros_version = 1 if args.rosbag is not None else 2
    out = args.rosbag if ros_version == 1 else args.ros2bag
    try:
        e = export_rosbag(args.run, out, ros_version=ros_version, robot=args.robot,
                          images=not args.no_images, epoch_s=args.epoch, storage=args.storage,
                          force=args.force)
    except RosbagsUnavailableError as exc:
        print(f"fepilot export: error: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except FileExistsError as exc:
        print(f"fepilot export: error: {exc}", file=sys.stderr)
        return 2
    s = e.samples
    kind = "a ROS 1 bag" if ros_version == 1 else f"a ROS 2 bag, {e.storage} storage"
    print(f"wrote {e.path}: {kind}, from {s.source}")
    if e.topics:
        print(f"  {(e.end_ns - e.start_ns) * 1e-9:.1f} s from {_utc(e.start_ns)} UTC "
              f"(run time + {e.offset_s:.0f} s)")
    width = max((len(t) for t in e.topics), default=0)
    for topic, (msgtype, n) in e.topics.items():
        print(f"  {topic:<{width}}  {n:6d}  {msgtype}")
    if not e.topics:
        print("  (no messages: the run has no finite lane pose, command or frame)")
    print(f"  skipped: {s.malformed_rows} unreadable log.csv rows, {s.skipped_poses} "
          f"non-finite or unknown lane poses, {s.skipped_commands} non-finite commands")
    play = "rosbag play" if ros_version == 1 else "ros2 bag play"
    print(f"  replay: {play} {e.path}")
    return 0
