"""``fepilot ros`` against a real roscore: car_cmd values, LEDs, timeout, NaN and shutdown stops."""

from __future__ import annotations

import contextlib
import math
import socket
import subprocess
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fepilot import Controller
from fepilot.recording.csvlog import read_log
from fepilot.recording.mcap import TOPICS, read_messages
from fepilot.rover.preferences import Preference
from tests.support import gaussian_log_q

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(180),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]

ROBOT = "testbot"
PRESET = "full_lap"  # the node's default


@dataclass
class Cmd:
    t: float  # receive time, monotonic
    v: float
    omega: float


class Bus:
    """The test's publishers and recorders of the node's outputs."""

    def __init__(self, rospy: Any) -> None:
        from fepilot.ros.messages import duckietown_msgs
        from fepilot.ros.rosenv import import_ros_module

        std = import_ros_module("std_msgs.msg")
        self.rospy = rospy
        self.msgs = duckietown_msgs()
        self.lock = threading.Lock()
        self.cmds: list[Cmd] = []
        self.leds: list[Any] = []
        self.pose_pub = rospy.Publisher(f"/{ROBOT}/lane_filter_node/lane_pose",
                                        self.msgs.LanePose, queue_size=10)
        self.gesture_pub = rospy.Publisher("/gesture_command", std.String, queue_size=10)
        self.String = std.String
        self.subs = [
            rospy.Subscriber(f"/{ROBOT}/joy_mapper_node/car_cmd", self.msgs.Twist2DStamped,
                             self._on_cmd, queue_size=100),
            rospy.Subscriber(f"/{ROBOT}/led_emitter_node/led_pattern", self.msgs.LEDPattern,
                             self._on_led, queue_size=100),
        ]

    def _on_cmd(self, msg: Any) -> None:
        with self.lock:
            self.cmds.append(Cmd(time.monotonic(), msg.v, msg.omega))

    def _on_led(self, msg: Any) -> None:
        with self.lock:
            self.leds.append(msg)

    def close(self) -> None:
        for s in self.subs:
            s.unregister()
        self.pose_pub.unregister()
        self.gesture_pub.unregister()

    def connected(self, timeout: float = 30.0, gestures: bool = True) -> None:
        """Wait until the node is subscribed to us and its commands reach us."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ok = self.pose_pub.get_num_connections() > 0 and (
                not gestures or self.gesture_pub.get_num_connections() > 0)
            with self.lock:
                ok = ok and len(self.cmds) > 0
            if ok:
                return
            time.sleep(0.05)
        raise AssertionError("the node did not connect to the test's topics")

    def drive(self, seconds: float, pose: tuple[float, float] | None,
              gesture: str | None) -> tuple[float, float]:
        """Publish a pose and a gesture every 50 ms for ``seconds``; returns (t_start, t_end)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            if pose is not None:
                msg = self.msgs.LanePose(d=pose[0], phi=pose[1], in_lane=True)
                msg.header.stamp = self.rospy.Time.now()
                self.pose_pub.publish(msg)
            if gesture is not None:
                self.gesture_pub.publish(self.String(data=gesture))
            time.sleep(0.05)
        return t0, time.monotonic()

    def between(self, t0: float, t1: float) -> list[Cmd]:
        with self.lock:
            return [c for c in self.cmds if t0 <= c.t <= t1]


@pytest.fixture
def bus(rospy_client: Any) -> Any:
    b = Bus(rospy_client)
    yield b
    b.close()


def _f32(x: float) -> float:
    return float(np.float32(x))


def _expected(oracle: Controller, pose: tuple[float, float], gesture: str) -> tuple[float, float]:
    """The command for the pose as it arrives over the wire (float32), from our own controller."""
    v, omega = oracle.act(np.array([_f32(pose[0]), _f32(pose[1])]), Preference.parse(gesture))
    return _f32(v), _f32(omega)


@pytest.fixture(scope="module")
def oracle() -> Controller:
    return Controller.from_preset(PRESET)


def _settled(bus: Bus, t0: float, t1: float, settle: float = 0.8) -> list[tuple[float, float]]:
    cmds = bus.between(t0 + settle, t1)
    assert len(cmds) >= 2, "too few commands: the node did not publish at its rate"
    return [(c.v, c.omega) for c in cmds]


@contextlib.contextmanager
def _operator_keeps_driving(bus: Bus, pose: tuple[float, float]) -> Iterator[None]:
    """Poses and Forward keep coming while the node shuts down."""
    done = threading.Event()

    def keep_driving() -> None:
        while not done.is_set():
            bus.drive(0.1, pose, "F")

    driver = threading.Thread(target=keep_driving, daemon=True)
    driver.start()
    try:
        yield
    finally:
        done.set()
        driver.join(5)
    time.sleep(0.3)


def _assert_ends_with_zeros(bus: Bus, t_from: float) -> None:
    after = bus.between(t_from, time.monotonic())
    zeros_at_end = 0
    for c in reversed(after):
        if (c.v, c.omega) != (0.0, 0.0):
            break
        zeros_at_end += 1
    assert zeros_at_end >= 3, [(c.v, c.omega) for c in after]  # several zero commands, last


def test_car_cmd_follows_the_controller_and_stops_safely(start_node: Any, bus: Bus,
                                                          oracle: Controller) -> None:
    node = start_node()
    bus.connected()
    pose_a, pose_b = (0.02, -0.1), (0.095, 0.3)

    # Forward on a pose: the commands are the controller's action for that pose.
    t0, t1 = bus.drive(1.6, pose_a, "F")
    want_a = _expected(oracle, pose_a, "F")
    assert want_a != (0.0, 0.0)
    assert set(_settled(bus, t0, t1)) == {want_a}

    # Left near the left line: another action, and the barrier turns the LEDs red.
    t0, t1 = bus.drive(1.6, pose_b, "L")
    assert set(_settled(bus, t0, t1)) == {_expected(oracle, pose_b, "L")}
    assert oracle.barrier(np.array([_f32(pose_b[0]), _f32(pose_b[1])]), Preference.LEFT)
    with bus.lock:
        last_led = bus.leds[-1]
    assert [c.r for c in last_led.rgb_vals] == [1.0] * 5
    assert [c.g for c in last_led.rgb_vals] == [0.0] * 5

    # NaN lane poses are never turned into commands: after the timeout the robot stops.
    t0, t1 = bus.drive(1.6, (float("nan"), float("nan")), "F")
    assert set(_settled(bus, t0, t1)) == {(0.0, 0.0)}
    with bus.lock:
        last_led = bus.leds[-1]
    assert list(last_led.color_list) == ["white", "red", "white", "red", "white"]

    # Valid poses again: control resumes.
    t0, t1 = bus.drive(1.2, pose_a, "F")
    assert set(_settled(bus, t0, t1)) == {want_a}

    # Poses stop (gestures go on): zero velocity once the 0.5 s timeout has passed.
    t_last_pose = t1
    t0, t1 = bus.drive(1.8, None, "F")
    late = bus.between(t_last_pose + 1.0, t1)
    assert len(late) >= 2 and all((c.v, c.omega) == (0.0, 0.0) for c in late)

    with bus.lock:
        assert all(math.isfinite(c.v) and math.isfinite(c.omega) for c in bus.cmds)
    assert node.proc.poll() is None  # still running


def test_sigint_publishes_zero_velocity_and_closes_the_logs(start_node: Any, bus: Bus,
                                                             oracle: Controller,
                                                             tmp_path: Path) -> None:
    mcap_path, out = tmp_path / "node.mcap", tmp_path / "run"
    node = start_node("--mcap", str(mcap_path), "--out", str(out))
    bus.connected()
    pose = (0.0, 0.05)
    want = _expected(oracle, pose, "F")
    t0, t1 = bus.drive(1.4, pose, "F")
    assert set(_settled(bus, t0, t1)) == {want}

    t_sig = time.monotonic()
    with _operator_keeps_driving(bus, pose):
        node.interrupt()
        rc = node.proc.wait(20)
    assert rc == 0, "".join(node.output)
    _assert_ends_with_zeros(bus, t_sig)

    # The MCAP file was finished (summary present) and holds the run.
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        assert make_reader(f).get_summary() is not None
    msgs = list(read_messages(mcap_path))
    cmds = [m.data for m in msgs if m.topic == TOPICS["command"]]
    assert (cmds[-1]["v"], cmds[-1]["omega"]) == (0.0, 0.0)
    assert {(_f32(c["v"]), _f32(c["omega"])) for c in cmds} >= {want}
    poses = [m.data for m in msgs if m.topic == TOPICS["lane_pose"]]
    assert poses and all(p["d"] == pytest.approx(0.0) for p in poses)
    assert any(m.topic == TOPICS["policy"] for m in msgs)
    assert [m.data["preference"] for m in msgs if m.topic == TOPICS["preference"]][-1] == "S"

    table = read_log(out / "log.csv")
    assert table["chosen_v"][-1] == 0.0 and len(table["step"]) >= 5
    assert "sigma_v" in (out / "config.toml").read_text()


def test_external_shutdown_publishes_zero_velocity(start_node: Any, bus: Bus,
                                                    oracle: Controller) -> None:
    from fepilot.ros.rosenv import import_ros_module

    node = start_node()
    bus.connected()
    pose = (0.01, 0.0)
    t0, t1 = bus.drive(1.2, pose, "F")
    assert set(_settled(bus, t0, t1)) == {_expected(oracle, pose, "F")}
    master = import_ros_module("rosgraph").Master("/fepilot_test_killer")
    uri = master.lookupNode("/fepilot_controller")
    t_kill = time.monotonic()
    with _operator_keeps_driving(bus, pose):  # what ``rosnode kill`` does:
        try:
            xmlrpc.client.ServerProxy(uri).shutdown("/fepilot_test_killer", "test: rosnode kill")
        except OSError:  # the node may exit before its XML-RPC reply is out
            pass
        rc = node.proc.wait(20)
    assert rc == 0, "".join(node.output)
    _assert_ends_with_zeros(bus, t_kill)


def test_tcp_link_drives_the_node(start_node: Any, bus: Bus, oracle: Controller) -> None:
    node = start_node("--link-port", "0")
    line = node.wait_for("link server listening")
    port = int(line.rsplit(":", 1)[1])
    bus.connected(gestures=False)
    pose = (-0.03, 0.1)
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        t_start = time.monotonic()
        while time.monotonic() - t_start < 1.6:  # the authors' wire format: one byte per frame
            sock.sendall(b"L")
            bus.drive(0.1, pose, None)
        t_end = time.monotonic()
    assert set(_settled(bus, t_start, t_end)) == {_expected(oracle, pose, "L")}
    t0, t1 = bus.drive(1.0, pose, None)  # the driver is gone: the safe mode stops the robot
    assert set(_settled(bus, t0, t1, settle=0.5)) == {(0.0, 0.0)}


def test_no_master_is_a_clear_error(ros_env: dict[str, str]) -> None:
    env = dict(ros_env)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        env["ROS_MASTER_URI"] = f"http://127.0.0.1:{s.getsockname()[1]}"
        proc = subprocess.run([sys.executable, "-m", "fepilot", "ros", "--robot", ROBOT],
                              capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 3
    assert "no ROS master" in proc.stderr


def test_shared_operators_are_pooled_and_anyone_can_veto(start_node: Any, bus: Bus,
                                                         oracle: Controller) -> None:
    """--operators shared: the gesture topic and a named link operator drive together; the
    command is the argmax of the two Gaussians' geometric mean minus the loss (computed here
    from the oracle's loss, which does not depend on q); a Stop on the topic stops the robot."""
    node = start_node("--link-port", "0", "--operators", "shared")
    line = node.wait_for("link server listening")
    port = int(line.rsplit(":", 1)[1])
    bus.connected()
    pose = (0.02, -0.05)
    x = np.array([_f32(pose[0]), _f32(pose[1])])
    u = oracle.actions
    p = oracle.params
    logs = [gaussian_log_q(u, oracle.u_ref(pref), p.sigma_v, p.sigma_omega)
            for pref in (Preference.FORWARD, Preference.LEFT)]
    best = u[int(np.argmax(0.5 * logs[0] + 0.5 * logs[1] - oracle.policy(x, "none").loss))]
    want = (_f32(best[0]), _f32(best[1]))
    with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
        t_start = time.monotonic()
        while time.monotonic() - t_start < 1.6:
            sock.sendall(b'{"preference": "L", "operator": "ana"}\n')
            bus.drive(0.1, pose, "F")
        t_end = time.monotonic()
        assert set(_settled(bus, t_start, t_end)) == {want}
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.2:  # a Stop on the topic: a veto over ana's Left
            sock.sendall(b'{"preference": "L", "operator": "ana"}\n')
            bus.drive(0.1, pose, "S")
        assert set(_settled(bus, t0, time.monotonic(), settle=0.5)) == {(0.0, 0.0)}


def test_tof_gap_enters_the_policy_and_a_silent_sensor_stops(start_node: Any, bus: Bus,
                                                             rospy_client: Any,
                                                             oracle: Controller) -> None:
    """--tof: without range readings the robot stands; a reading beyond max_range (nothing
    ahead) gives the plain policy; a robot close ahead slows it down."""
    from fepilot.ros.messages import sensor_msgs
    from fepilot.ros.node import tof_reading

    Range = sensor_msgs().Range
    pub = rospy_client.Publisher(f"/{ROBOT}/front_center_tof_driver_node/range", Range,
                                 queue_size=10)
    try:
        start_node("--tof")
        bus.connected()
        pose = (0.0, 0.0)
        t0, t1 = bus.drive(1.2, pose, "F")  # poses and Forward, but no range
        assert set(_settled(bus, t0, t1, settle=0.5)) == {(0.0, 0.0)}

        def drive_with_range(seconds: float, r: float) -> tuple[float, float]:
            t_start = time.monotonic()
            while time.monotonic() - t_start < seconds:
                pub.publish(Range(radiation_type=1, field_of_view=0.436, min_range=0.05,
                                  max_range=1.2, range=r))
                bus.drive(0.1, pose, "F")
            return t_start, time.monotonic()

        t0, t1 = drive_with_range(1.6, 8.19)  # the VL53L0X's out-of-range reading
        free = _expected(oracle, pose, "F")
        assert set(_settled(bus, t0, t1)) == {free}
        t0, t1 = drive_with_range(1.6, 0.14)  # a robot just ahead, standing
        assert all(v < free[0] for v, _ in _settled(bus, t0, t1))
    finally:
        pub.unregister()
    assert tof_reading(8.19, 0.05, 1.2) == math.inf and tof_reading(-math.inf, 0.05, 1.2) == 0.05
