"""The one drive loop and its safety rules (explicit times, a real controller, a real inbox)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fepilot import Controller
from fepilot.drive.config import DriveConfig
from fepilot.drive.loop import DriveLoop, log_columns
from fepilot.link.inbox import PreferenceInbox
from fepilot.recording.csvlog import RunLog, read_log
from fepilot.recording.mcap import TOPICS, McapLog, read_messages
from fepilot.rover.preferences import Preference


def _loop(ctrl: Controller, gesture_timeout_s: float = 1.0, safe_mode: str = "stop",
          **cfg: object) -> DriveLoop:
    inbox = PreferenceInbox(gesture_timeout_s, safe_mode)
    return DriveLoop(ctrl, DriveConfig(**cfg), inbox, clock=lambda: 0.0)  # type: ignore[arg-type]


def test_no_pose_gives_zero(ctrl: Controller) -> None:
    loop = _loop(ctrl)
    loop.on_gesture("F", now=0.0)
    s = loop.step(now=0.1)
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "no_pose")


@pytest.mark.parametrize("gesture", ["F", "L", "R", "forward", ""])
def test_command_is_the_controllers_action(ctrl: Controller, oracle: Controller,
                                           gesture: str) -> None:
    loop = _loop(ctrl)
    x = (0.03, -0.1)
    loop.on_gesture(gesture, now=0.0)
    loop.on_lane_pose(*x, now=0.05)
    s = loop.step(now=0.2)
    pref = Preference.parse(gesture)
    assert s.preference is pref
    assert (s.v, s.omega) == oracle.act(np.array(x), pref)
    assert s.barrier == oracle.barrier(np.array(x), pref)
    assert s.reason == "control"


def test_stop_and_unknown_gesture_give_exact_zero(ctrl: Controller) -> None:
    loop = _loop(ctrl)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    loop.on_gesture("S", now=0.0)
    assert (loop.step(now=0.1).v, loop.step(now=0.1).omega) == (0.0, 0.0)
    assert loop.on_gesture("jump", now=0.2) is Preference.STOP  # the authors: unknown -> Stop
    s = loop.step(now=0.3)
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "stop")
    assert loop.gestures_unknown == 1


def test_pose_timeout_stops_the_robot(ctrl: Controller) -> None:
    loop = _loop(ctrl, pose_timeout_s=0.5)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    loop.on_gesture("F", now=0.45)
    assert loop.step(now=0.5).moving  # age 0.5 s: still fresh
    loop.on_gesture("F", now=0.55)
    s = loop.step(now=0.6)
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "stale_pose")
    assert s.pose is None and s.pose_age_s == pytest.approx(0.6)
    loop.on_lane_pose(0.0, 0.0, now=0.7)  # a fresh pose resumes control
    assert loop.step(now=0.8).moving


def test_nan_pose_never_reaches_the_controller(ctrl: Controller) -> None:
    loop = _loop(ctrl, pose_timeout_s=0.5)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.01, 0.0, now=0.0)
    assert not loop.on_lane_pose(float("nan"), 0.0, now=0.1)
    assert not loop.on_lane_pose(0.0, float("inf"), now=0.2)
    assert not loop.on_lane_pose(3.0, 0.0, now=0.2)  # 3 m off the lane: implausible
    s = loop.step(now=0.3)  # still driven by the last finite pose
    assert s.pose == (0.01, 0.0) and s.moving
    for k in range(4, 10):  # only NaN poses from now on: the timeout applies
        loop.on_lane_pose(float("nan"), float("nan"), now=0.1 * k)
        loop.on_gesture("F", now=0.1 * k)
    s = loop.step(now=0.9)
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "stale_pose")
    assert loop.poses_rejected == 9 and loop.poses_accepted == 1


def test_unknown_pose_stops_at_once_until_a_pose_is_accepted(ctrl: Controller) -> None:
    loop = _loop(ctrl, pose_timeout_s=0.5)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.01, 0.0, now=0.0)
    assert loop.step(now=0.05).moving
    loop.on_pose_unknown(now=0.1)
    s = loop.step(now=0.15)  # well within the pose timeout
    assert (s.v, s.omega, s.reason, s.pose) == (0.0, 0.0, "unknown_pose", None)
    assert not loop.on_lane_pose(float("nan"), 0.0, now=0.2)  # a rejected pose does not resume
    assert loop.step(now=0.25).reason == "unknown_pose"
    assert loop.on_lane_pose(0.02, 0.0, now=0.3)
    s = loop.step(now=0.35)
    assert s.moving and s.reason == "control" and s.pose == (0.02, 0.0)
    assert loop.poses_unknown == 1


@settings(max_examples=150, deadline=None)
@given(d=st.floats(allow_nan=True, allow_infinity=True),
       phi=st.floats(allow_nan=True, allow_infinity=True),
       gesture=st.sampled_from(["F", "L", "R", "S", "", "?"]))
def test_any_pose_gives_a_finite_command(d: float, phi: float, gesture: str) -> None:
    loop = _loop(_CTRL)
    loop.on_gesture(gesture, now=0.0)
    accepted = loop.on_lane_pose(d, phi, now=0.0)
    assert accepted == (abs(d) <= 0.5 and abs(phi) <= math.pi)
    s = loop.step(now=0.1)
    if not accepted:
        assert (s.v, s.omega, s.reason) == (0.0, 0.0, "no_pose")
    assert math.isfinite(s.v) and math.isfinite(s.omega)
    assert abs(s.v) <= _CTRL.params.v_max + 1e-12
    assert abs(s.omega) <= _CTRL.params.omega_max + 1e-12


_CTRL = Controller.from_preset("full_lap")


def test_silent_driver_falls_back_to_the_safe_mode(ctrl: Controller) -> None:
    loop = _loop(ctrl, gesture_timeout_s=1.0)
    loop.on_gesture("F", now=0.0)
    for k in range(1, 15):
        loop.on_lane_pose(0.0, 0.0, now=0.1 * k)
    s = loop.step(now=1.4)
    assert s.preference is Preference.STOP and not s.moving
    agent = _loop(ctrl, gesture_timeout_s=1.0, safe_mode="agent")
    agent.on_lane_pose(0.0, 0.0, now=1.35)
    s = agent.step(now=1.4)  # no driver at all: the agent follows the lane by itself
    assert s.preference is Preference.NONE and s.moving


def test_shutdown_gives_zero_commands(ctrl: Controller) -> None:
    loop = _loop(ctrl)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    assert loop.step(now=0.1).moving
    stops = loop.shutdown_steps(now=0.4)
    assert len(stops) == 5 and all(not t.moving and t.reason == "shutdown" for t in stops)


def test_logs_record_every_step(ctrl: Controller, tmp_path: Path) -> None:
    mcap = McapLog(tmp_path / "node.mcap")
    csv = RunLog(tmp_path / "log.csv", extra_columns=log_columns(ctrl))
    loop = DriveLoop(ctrl, DriveConfig(), PreferenceInbox(1.0, "stop"), mcap=mcap, csv=csv,
                     clock=lambda: 0.0)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.02, 0.05, now=0.0)
    loop.on_lane_pose(float("nan"), 0.0, now=0.1)
    steps = [loop.step(now=0.2 * k) for k in range(1, 6)]  # poses age 0.2 .. 1.0 s
    steps += loop.shutdown_steps(now=1.2)
    mcap.close()
    csv.close()
    table = read_log(tmp_path / "log.csv")
    assert len(table["step"]) == 6  # five steps and one shutdown row
    assert list(table["chosen_v"][:5]) == [s.v for s in steps[:5]]
    assert math.isnan(table["d"][-1]) and table["d"][0] == pytest.approx(0.02)
    msgs = list(read_messages(tmp_path / "node.mcap"))
    cmds = [m.data for m in msgs if m.topic == TOPICS["command"]]
    assert [c["v"] for c in cmds] == [s.v for s in steps[:5]] + [0.0]
    assert [m.data["d"] for m in msgs if m.topic == TOPICS["lane_pose"]] == [0.02, None]
    assert sum(m.topic == TOPICS["policy"] for m in msgs) == 2  # the steps with a fresh pose
    assert any("stale_pose" in m.data["message"] for m in msgs if m.topic == TOPICS["log"])


def test_the_front_range_enters_the_policy_and_a_stale_one_stops(ctrl: Controller,
                                                                 oracle: Controller) -> None:
    """With tof: the command is the controller's with the gap's cost; no range, a stale one or
    a NaN reading stops the robot as a stale lane pose does."""
    from fepilot.rover.gap import Obstacle

    loop = _loop(ctrl, tof=True)
    loop.on_gesture("F", now=0.0)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    assert loop.step(now=0.1).reason == "stale_range"  # no range yet
    assert not loop.on_range(float("nan"), now=0.1) and loop.ranges_rejected == 1
    loop.on_range(float("inf"), now=0.15)  # nothing ahead: the paper's policy
    loop.on_lane_pose(0.0, 0.0, now=0.15)
    prev = loop.step(now=0.2)
    assert (prev.v, prev.omega) == oracle.act(np.zeros(2), "F") and prev.gap == float("inf")
    loop.on_range(0.2, now=0.3)
    loop.on_range(0.17, now=0.5)  # closing at 0.15 m/s: g_dot = 0.5 * (-0.15)
    loop.on_lane_pose(0.0, 0.0, now=0.5)
    s = loop.step(now=0.55)
    # v_prev: our previous command along the lane (heading 0)
    want = oracle.act(np.zeros(2), "F", obstacle=Obstacle.of(0.17, -0.075, prev.v))
    assert (s.v, s.omega) == want and s.v < oracle.act(np.zeros(2), "F")[0]
    loop.on_lane_pose(0.0, 0.0, now=1.2)
    assert loop.step(now=1.2).reason == "stale_range"  # the range is 0.7 s old
