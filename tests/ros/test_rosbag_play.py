"""``rosbag play`` of an exported simulated run, received by subscribers with Duckietown's types.

The subscribers use the classes genpy builds from the definitions fepilot ships, so ROS's md5
handshake with Debian's player (which publishes with the bag's types and md5 sums) must agree
for any message to arrive.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fepilot import Controller
from fepilot.experiments.output import write_run
from fepilot.experiments.runner import run_experiment
from fepilot.human.scripted import Schedule
from fepilot.recording.csvlog import read_log
from fepilot.recording.rosbag import export_rosbag
from fepilot.rover.preferences import Preference

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(180),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]

ROBOT = "playbot"


def test_rosbag_play_publishes_the_run_to_duckietown_subscribers(
        ros_env: dict[str, str], rospy_client: Any, tmp_path: Path) -> None:
    from fepilot.ros.messages import duckietown_msgs, sensor_msgs
    from fepilot.ros.rosenv import import_ros_module

    player = shutil.which("rosbag")
    if player is None:
        pytest.skip("the rosbag tool is not installed (apt-get install python3-rosbag)")
    sched = Schedule(times=(0.0, 1.0), preferences=(Preference.FORWARD, Preference.RIGHT))
    r = run_experiment(Controller.from_preset("full_lap"), sched, kind="lap", duration=2.0,
                       seed=2)
    write_run(r, tmp_path / "run", figures=False, mcap=True)
    log = read_log(tmp_path / "run" / "log.csv")
    n = len(log["time"])
    bag = tmp_path / "run.bag"
    export_rosbag(tmp_path / "run", bag, robot=ROBOT)

    rospy = rospy_client
    dt, std = duckietown_msgs(), import_ros_module("std_msgs.msg")
    got: dict[str, list[Any]] = {"pose": [], "cmd": [], "image": [], "gesture": []}
    lock = threading.Lock()

    def record(key: str) -> Any:
        def _cb(msg: Any) -> None:
            with lock:
                got[key].append(msg)
        return _cb

    subs = [
        rospy.Subscriber(f"/{ROBOT}/lane_filter_node/lane_pose", dt.LanePose, record("pose"),
                         queue_size=100),
        rospy.Subscriber(f"/{ROBOT}/joy_mapper_node/car_cmd", dt.Twist2DStamped, record("cmd"),
                         queue_size=100),
        rospy.Subscriber(f"/{ROBOT}/camera_node/image/compressed",
                         sensor_msgs().CompressedImage, record("image"), queue_size=100),
        rospy.Subscriber("/gesture_command", std.String, record("gesture"), queue_size=100),
    ]
    env = {k: v for k, v in ros_env.items() if k != "PYTHONPATH"}
    # -d: wait after advertising so that the subscribers connect before the first message
    proc = subprocess.Popen([player, "play", "-q", "-d", "2", str(bag)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True, text=True)
    try:
        out, _ = proc.communicate(timeout=90)
        assert proc.returncode == 0, out
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with lock:
                if len(got["pose"]) >= n and len(got["image"]) >= n:
                    break
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        for s in subs:
            s.unregister()
    with lock:
        assert [len(got[k]) for k in ("pose", "cmd", "image")] == [n, n, n]
        assert [g.data for g in got["gesture"]] == ["F", "R"]
        np.testing.assert_array_equal([p.d for p in got["pose"]], log["d"].astype(np.float32))
        np.testing.assert_array_equal([p.phi for p in got["pose"]],
                                      log["phi"].astype(np.float32))
        np.testing.assert_array_equal([c.v for c in got["cmd"]],
                                      log["chosen_v"].astype(np.float32))
        np.testing.assert_array_equal([c.omega for c in got["cmd"]],
                                      log["chosen_omega"].astype(np.float32))
        assert all(bytes(m.data[:2]) == b"\xff\xd8" and m.format == "jpeg" for m in got["image"])
