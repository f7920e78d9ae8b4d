"""``fepilot ros --perception vision``: how many camera frames/s the node estimates, and latency.

Starts its own roscore (127.0.0.1, a free port) and the node (``--perception vision``, the
simulator's camera calibration from tests/data/calibrations, ``--safe-mode agent`` so that it
drives without a gesture driver), then publishes JPEG frames (quality 90) of the simulated
camera along a drive of the loop on ``/benchbot/camera_node/image/compressed`` at several rates,
each for a few seconds, and records what the node publishes. Per rate:

- estimated/s: ``~lane_pose`` messages per second (one per estimated frame; the others were
  superseded by a newer frame, latest frame wins);
- stamp -> ~lane_pose: camera stamp of a frame -> its estimate received here;
- stamp -> car_cmd: camera stamp of a frame -> the first command received after its estimate
  (what the brief calls camera -> command: includes the wait for the next 5 Hz tick, so
  uniform on [0, 200] ms plus the pipeline);
- frame age in car_cmd: for each command, its arrival minus the stamp of the newest frame
  estimated before it (how old the camera's information in a command is);
- car_cmd period: the node's control timer, from the commands' header stamps (its publish
  times): mean and worst deviation from 200 ms.

Frame intervals get +-10 % of jitter (seeded), so the frames' phase against the 5 Hz timer
varies as a real camera's does.

All times are wall-clock (rospy's) on this one machine. The node's own figures (decode +
estimate per frame) are printed at its shutdown and repeated at the end.

    .venv/bin/python benchmarks/bench_ros_vision.py [SECONDS_PER_RATE]
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CALIBRATION = ROOT / "tests" / "data" / "calibrations"
ROBOT = "benchbot"
RATES = (10.0, 20.0, 30.0, 60.0, 200.0, 1000.0)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _end(proc: subprocess.Popen[Any]) -> None:
    """End a process this script started, and its children (its own process group)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(5)


@contextlib.contextmanager
def roscore(home: Path) -> Iterator[None]:
    from fepilot.ros.rosenv import import_ros_module

    port = _free_port()
    os.environ.update({"ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_IP": "127.0.0.1",
                       "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log")})
    os.environ.pop("ROS_HOSTNAME", None)
    log = open(home / "roscore.log", "wb")
    proc = subprocess.Popen(["roscore", "-p", str(port)], stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        rosgraph = import_ros_module("rosgraph")
        deadline = time.monotonic() + 30
        while not rosgraph.is_master_online():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("roscore did not start")
            time.sleep(0.2)
        yield
    finally:
        _end(proc)
        log.close()


def frames(n: int = 200) -> list[bytes]:
    """JPEG frames of the simulated camera along one lap of the loop, weaving in the lane."""
    from fepilot.sim.camera import Camera
    from fepilot.sim.track import Track

    track, cam = Track.loop(), Camera()
    out = []
    for k in range(n):
        s = track.length * k / n
        x, y, theta = track.pose_at(s, 0.03 * math.sin(k / 9), 0.15 * math.sin(k / 13))
        ok, buf = cv2.imencode(".jpg", cam.render(track, x, y, theta),
                               [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(buf.tobytes())
    return out


def _ms(values: list[float]) -> str:
    if not values:
        return "      -      -"
    a = 1e3 * np.asarray(values)
    return f"{np.median(a):7.1f}{np.percentile(a, 95):7.1f}"


def main(seconds: float = 5.0) -> None:
    if shutil.which("roscore") is None:
        print("bench_ros_vision: roscore is not installed (see .ci/apt-packages.txt); skipped")
        return
    from fepilot.ros.messages import duckietown_msgs, sensor_msgs
    from fepilot.ros.rosenv import import_rospy

    jpegs = frames()
    size_kb = np.mean([len(j) for j in jpegs]) / 1e3
    print(f"{len(jpegs)} frames, 640 x 480, JPEG q90, mean {size_kb:.1f} kB; "
          f"{os.cpu_count()} CPUs, OpenCV threads {cv2.getNumThreads()}")
    with tempfile.TemporaryDirectory() as tmp, roscore(Path(tmp)):
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        node = subprocess.Popen(
            [sys.executable, "-m", "fepilot", "ros", "--robot", ROBOT, "--perception", "vision",
             "--calibration", str(CALIBRATION), "--safe-mode", "agent"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
            text=True, start_new_session=True)
        output: list[str] = []
        reader = threading.Thread(target=lambda: output.extend(node.stdout or []), daemon=True)
        reader.start()
        try:
            rospy = import_rospy()
            rospy.init_node("bench_ros_vision", anonymous=True, disable_signals=True)
            msgs, Image = duckietown_msgs(), sensor_msgs().CompressedImage
            lock = threading.Lock()
            poses: list[tuple[float, float]] = []  # (received, stamp)
            cmds: list[float] = []  # received
            cmd_stamps: list[float] = []  # the node's publish time (header stamp)

            def on_pose(m: Any) -> None:
                with lock:
                    poses.append((time.time(), m.header.stamp.to_sec()))

            def on_cmd(m: Any) -> None:
                with lock:
                    cmds.append(time.time())
                    cmd_stamps.append(m.header.stamp.to_sec())

            pub = rospy.Publisher(f"/{ROBOT}/camera_node/image/compressed", Image, queue_size=1)
            rospy.Subscriber("/fepilot_controller/lane_pose", msgs.LanePose, on_pose,
                             queue_size=1000)
            rospy.Subscriber(f"/{ROBOT}/joy_mapper_node/car_cmd", msgs.Twist2DStamped, on_cmd,
                             queue_size=1000)
            deadline = time.monotonic() + 60
            while pub.get_num_connections() == 0 or not cmds:
                if time.monotonic() > deadline or node.poll() is not None:
                    raise RuntimeError("the node did not come up:\n" + "".join(output))
                time.sleep(0.05)
            time.sleep(0.5)
            print(f"\n{'rate':>6}{'sent/s':>8}{'estim./s':>9}{'superseded':>11}"
                  f"  stamp->~lane_pose  stamp->car_cmd  frame age in cmd   car_cmd period")
            print(f"{'fps':>6}{'':>8}{'':>9}{'':>11}   median  p95 ms    median  p95 ms"
                  f"   median  p95 ms   mean  max|dev| ms")
            k = 0
            rng = np.random.default_rng(0)
            for rate in RATES:
                with lock:
                    poses.clear()
                    cmds.clear()
                    cmd_stamps.clear()
                t0 = time.time()
                sent = 0
                next_t = time.monotonic()
                while time.time() - t0 < seconds:
                    msg = Image(format="jpeg", data=jpegs[k % len(jpegs)])
                    msg.header.stamp = rospy.Time.now()
                    pub.publish(msg)
                    sent += 1
                    k += 1
                    next_t += float(rng.uniform(0.9, 1.1)) / rate  # a camera's jitter
                    time.sleep(max(0.0, next_t - time.monotonic()))
                t1 = time.time()
                time.sleep(0.3)
                with lock:
                    pp, cc, cs = list(poses), list(cmds), list(cmd_stamps)
                pp = [p for p in pp if p[1] >= t0]
                to_pose = [r - s for r, s in pp]
                to_cmd, age = [], []
                ci = 0
                for r, s in pp:  # first command after the estimate arrived
                    while ci < len(cc) and cc[ci] < r:
                        ci += 1
                    if ci < len(cc):
                        to_cmd.append(cc[ci] - s)
                pi = -1
                for c in (c for c in cc if t0 + 0.5 <= c <= t1):
                    while pi + 1 < len(pp) and pp[pi + 1][0] <= c:
                        pi += 1
                    if pi >= 0:
                        age.append(c - pp[pi][1])
                periods = np.diff([c for c in cs if t0 <= c <= t1])
                est_rate = len(pp) / (t1 - t0)
                print(f"{rate:6.0f}{sent / (t1 - t0):8.1f}{est_rate:9.1f}"
                      f"{1 - len(pp) / max(sent, 1):10.0%} {_ms(to_pose)}   {_ms(to_cmd)}"
                      f"   {_ms(age)}  {1e3 * periods.mean():6.1f}"
                      f"{1e3 * np.abs(periods - 0.2).max():8.1f}")
            rospy.signal_shutdown("benchmark done")
        finally:
            _end(node)
            reader.join(5)
    summary = [line for line in output if "vision:" in line]
    if summary:
        print("\nnode: " + re.sub(r"^fepilot ros: ", "", summary[-1]).strip())


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 5.0)
