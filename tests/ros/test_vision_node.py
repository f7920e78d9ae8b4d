"""``fepilot ros --perception vision`` against a real roscore and a simulated Duckiebot.

The fake robot (:mod:`tests.ros.duckiebot`) publishes JPEG frames of fepilot's simulated camera
at its true pose and moves with the node's commands, so the node drives it around the loop
from the camera alone; every ``~lane_pose`` is checked against the true pose of its frame.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from fepilot import Controller
from fepilot.recording.mcap import TOPICS, read_messages
from fepilot.ros.calibration import CALIBRATION_ENV
from fepilot.rover.preferences import Preference
from fepilot.sim.track import Track
from tests.ros.duckiebot import (
    CAMERA_TOPIC,
    DEBUG_TOPIC,
    LANE_POSE_TOPIC,
    NODE,
    ROBOT,
    FakeDuckiebot,
    view,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(240),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]

#: The simulator's camera as a Duckietown calibration directory (default.yaml files only).
CALIBRATION = Path(__file__).resolve().parents[1] / "data" / "calibrations"
LANE_FILTER_TOPIC = f"/{ROBOT}/lane_filter_node/lane_pose"

# Agreement of ~lane_pose with the true pose of its frame while driving. The estimator's
# accuracy test on rendered drives (docs/perception.md, with lighting effects and noise) has
# medians of 3.5 mm / 0.018 rad and p95 of 11 mm / 0.08 rad; this drive, run without ROS (same
# start, JPEG quality 90, 20 fps), gives about 3 mm / 0.015 rad and 10 mm / 0.06 rad. The
# bounds are two to three times the medians and p95 (JPEG, real-time dt, frame timing), yet
# tight enough to notice plumbing faults: in that drive without ROS a calibration whose pitch is
# off by 2 deg (median phi error 0.058 rad) or whose camera height is off by 1 cm (median d
# error 8.9 mm), or feeding the estimator no motion (dt = 0: 9.9 mm, 0.064 rad), each push a
# median past them.
MEDIAN_D, MEDIAN_PHI = 0.008, 0.04
P95_D, P95_PHI = 0.025, 0.16


@pytest.fixture
def robot_factory(rospy_client: Any) -> Iterator[Any]:
    bots: list[FakeDuckiebot] = []

    def make(track: Track, **kw: Any) -> FakeDuckiebot:
        bot = FakeDuckiebot(rospy_client, track, **kw)
        bots.append(bot)
        return bot

    yield make
    for b in bots:
        b.close()



def _act(oracle: Controller, d: float, phi: float) -> tuple[float, float]:
    v, omega = oracle.act(np.array([d, phi]), Preference.FORWARD)
    return float(np.float32(v)), float(np.float32(omega))


def _graph() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Topics published / subscribed to, with their nodes, from the master."""
    from fepilot.ros.rosenv import import_ros_module

    pubs, subs, _ = import_ros_module("rosgraph").Master("/fepilot_test_graph").getSystemState()
    return {t: n for t, n in pubs}, {t: n for t, n in subs}


def _garbage(k: int) -> bytes:
    """Undecodable camera data: empty, text, a JPEG header without image, random bytes."""
    rng = np.random.default_rng(k)
    return [b"", b"definitely not a jpeg", b"\xff\xd8\xff\xe0" + bytes(300),
            rng.integers(0, 256, 4000, dtype=np.uint8).tobytes()][k % 4]


def _blank(bot: FakeDuckiebot, k: int) -> bytes:
    """A frame with no lane in it (the camera sees a grey wall)."""
    ok, buf = cv2.imencode(".jpg", np.full((480, 640, 3), 95, np.uint8))
    assert ok
    return buf.tobytes()


def test_vision_drives_the_robot_from_the_camera(start_node: Any, robot_factory: Any,
                                                 oracle: Controller) -> None:
    node = start_node("--perception", "vision", "--calibration", str(CALIBRATION),
                      "--debug-image")
    assert "default.yaml" in node.wait_for("camera calibration")
    bot = robot_factory(Track.loop(), s=0.3, d=0.02, phi=0.05)
    bot.connected()
    _, _, s_start = bot.lane_pose()

    pubs, subs = _graph()
    assert NODE in subs[CAMERA_TOPIC] and NODE not in subs.get(LANE_FILTER_TOPIC, [])
    assert NODE in pubs[LANE_POSE_TOPIC] and NODE in pubs[DEBUG_TOPIC]

    track_d: list[float] = []

    def view_and_check(b: FakeDuckiebot, k: int) -> bytes:
        track_d.append(b.lane_pose()[0])
        return view(b, k)

    t0, t1 = bot.run(7.0, "F", frames=view_and_check)

    # Commands come out, and they move the robot along its lane.
    cmds = bot.cmds_between(t0 + 1.0, t1)
    assert len(cmds) >= 10
    assert sum(v > 0 for v, _ in cmds) >= 0.9 * len(cmds)
    _, _, s_end = bot.lane_pose()
    assert s_end - s_start > 0.4  # metres driven (about 0.2 m/s for 6 s)
    assert max(abs(d) for d in track_d) < 0.07  # never left the lane (half width 0.105 m)

    # Each command is the controller's action for a lane pose the node published just before.
    with bot.lock:
        cmd_log = [(c.t, c.msg.v, c.msg.omega) for c in bot.cmds if t0 + 1.0 <= c.t <= t1]
        pose_log = [(p.t, p.msg.d, p.msg.phi) for p in bot.poses]
    for t, v, omega in cmd_log:
        recent = [(d, phi) for tp, d, phi in pose_log if t - 0.6 <= tp <= t + 0.1]
        assert (v, omega) in {_act(oracle, d, phi) for d, phi in recent}, (t, v, omega)

    # ~lane_pose agrees with the true pose of the frame it was estimated from.
    poses = bot.poses_between(t0 + 1.0, t1)
    assert len(poses) >= 40
    err = []
    for p in poses:
        d_true, phi_true, _ = bot.truth[p.header.stamp.to_nsec()]  # the frame's stamp, echoed
        assert p.in_lane and p.status == p.NORMAL
        err.append((abs(p.d - d_true), abs(p.phi - phi_true)))
    e = np.array(err)
    med, p95 = np.median(e, axis=0), np.percentile(e, 95, axis=0)
    print(f"~lane_pose vs truth over {len(e)} frames: median |d| {1e3 * med[0]:.1f} mm, "
          f"|phi| {med[1]:.3f} rad; p95 {1e3 * p95[0]:.1f} mm, {p95[1]:.3f} rad; "
          f"max {1e3 * e[:, 0].max():.1f} mm, {e[:, 1].max():.3f} rad")
    assert med[0] <= MEDIAN_D and med[1] <= MEDIAN_PHI, med
    assert p95[0] <= P95_D and p95[1] <= P95_PHI, p95

    # --debug-image: the overlay of each frame, as decodable JPEG with the frame's stamp.
    with bot.lock:
        debug = [r.msg for r in bot.debug]
    assert len(debug) >= 10
    for msg in debug[-5:]:
        assert msg.format == "jpeg" and msg.header.stamp.to_nsec() in bot.truth
        img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (480, 640, 3)

    # The camera stops (the gestures go on): the robot stops once the pose timeout has passed.
    t_last = time.monotonic()
    bot.run(2.0, "F", frames=None)
    late = bot.cmds_between(t_last + 1.0, time.monotonic())
    assert len(late) >= 3 and set(late) == {(0.0, 0.0)}
    assert (bot.v, bot.omega) == (0.0, 0.0)
    assert node.proc.poll() is None


def test_garbage_unknown_and_silent_camera_never_crash_and_stop(
        start_node: Any, robot_factory: Any, tmp_path: Path) -> None:
    mcap_path = tmp_path / "vision.mcap"
    # The calibration directory from Duckietown's environment variable this time.
    node = start_node("--perception", "vision", "--mcap", str(mcap_path),
                      env={CALIBRATION_ENV: str(CALIBRATION)})
    bot = robot_factory(Track.straight(6.0), s=1.0)
    bot.connected()

    def moving(t0: float, t1: float, settle: float = 0.8) -> bool:
        cmds = bot.cmds_between(t0 + settle, t1)
        assert len(cmds) >= 2, "too few commands"
        return all(v > 0 for v, _ in cmds)

    def stopped(t0: float, t1: float, settle: float = 0.8) -> bool:
        cmds = bot.cmds_between(t0 + settle, t1)
        assert len(cmds) >= 2, "too few commands"
        return set(cmds) == {(0.0, 0.0)}

    # The robot stays where it is (the view does not change) while the node commands Forward.
    assert moving(*bot.run(1.5, move=False))
    # Every other frame is garbage: skipped, the good ones keep the robot going.
    mixed = bot.run(1.5, move=False, frames=lambda b, k: view(b, k) if k % 2 else _garbage(k))
    assert moving(*mixed)
    # Only garbage: no pose for longer than the timeout, the robot stops.
    assert stopped(*bot.run(1.8, move=False, frames=lambda b, k: _garbage(k)), settle=1.0)
    assert node.proc.poll() is None
    assert moving(*bot.run(1.5, move=False))
    # Frames without a lane: the estimate is unknown, the robot stops at once.
    t0, t1 = bot.run(1.5, move=False, frames=_blank)
    assert stopped(t0, t1, settle=0.6)
    unknown = bot.poses_between(t0 + 0.6, t1)
    assert unknown and not any(p.in_lane for p in unknown)
    assert all(p.status == p.ERROR for p in unknown)
    assert moving(*bot.run(1.5, move=False), settle=1.0)

    node.interrupt()
    assert node.proc.wait(20) == 0, "".join(node.output)
    summary = node.wait_for("vision:")
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (frames received|undecodable)", summary)}
    assert counts["undecodable"] >= 10
    assert 0 < counts["frames received"] <= bot.frames_published
    events = [m.data["message"] for m in read_messages(mcap_path) if m.topic == TOPICS["log"]]
    assert "zero command: stale_pose" in events and "zero command: unknown_pose" in events


def test_lane_filter_mode_ignores_the_camera(start_node: Any, robot_factory: Any,
                                             oracle: Controller) -> None:
    from fepilot.ros.messages import duckietown_msgs

    start_node()  # the default: --perception lane-filter
    bot = robot_factory(Track.straight(6.0), s=1.0)
    deadline = time.monotonic() + 30
    while not bot.cmds_between(0.0, time.monotonic()) and time.monotonic() < deadline:
        time.sleep(0.05)
    pubs, subs = _graph()
    assert NODE not in subs.get(CAMERA_TOPIC, []) and NODE in subs[LANE_FILTER_TOPIC]
    assert NODE not in pubs.get(LANE_POSE_TOPIC, []) and NODE not in pubs.get(DEBUG_TOPIC, [])

    t0, t1 = bot.run(1.5, move=False)  # camera frames and Forward, but no lane pose
    assert set(bot.cmds_between(t0 + 0.5, t1)) == {(0.0, 0.0)}

    LanePose = duckietown_msgs().LanePose
    pub = bot.rospy.Publisher(LANE_FILTER_TOPIC, LanePose, queue_size=10)
    try:
        deadline = time.monotonic() + 30
        while pub.get_num_connections() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:  # the lane filter's pose drives, as before
            pub.publish(LanePose(d=0.02, phi=-0.1, in_lane=True))
            bot.gesture_pub.publish(bot.String(data="F"))
            time.sleep(0.05)
        cmds = bot.cmds_between(t0 + 0.8, time.monotonic())
        assert len(cmds) >= 2 and set(cmds) == {_act(oracle, float(np.float32(0.02)),
                                                     float(np.float32(-0.1)))}
    finally:
        pub.unregister()
