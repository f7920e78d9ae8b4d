"""Several robots in the live system: each with its own drive loop, the selection the console
and the camera follow, the link's robot field, collisions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.live import LiveConfig, LiveSystem
from fepilot.rover.preferences import Preference
from fepilot.sim.fleet import ROBOT_LENGTH
from tests.support import connect
from tests.support import wait_until as until


def test_every_robot_drives_its_own_loop_and_the_selection_follows(make_system):
    system = make_system(robots=3)
    assert [r.inbox for r in system.robots].count(system.inbox) == 1
    for _ in range(3):
        system.submit("F", "console")  # to the selected robot: 0
        snap = system.step_once()
    assert snap["n_robots"] == 3 and snap["selected"] == 0
    poses = np.array([[r["pose"]["x"], r["pose"]["y"]] for r in snap["robots"]])
    assert len({tuple(np.round(p, 3)) for p in poses}) == 3  # spread along the loop
    assert snap["robots"][0]["preference"] == "F" and snap["robots"][1]["preference"] == "S"
    assert system.robots[0].vehicle.pose != system.robots[0].start  # robot 0 drives
    assert system.robots[1].vehicle.pose == system.robots[1].start  # nobody drives robot 1
    system.select(2)
    assert system.submit("L", "console")
    assert system.robots[2].inbox.current() is Preference.LEFT
    snap = system.step_once()
    assert snap["selected"] == 2
    x, y, th = system.robots[2].vehicle.pose  # the state is robot 2's: its next pose
    assert snap["next_pose"] == pytest.approx({"x": x, "y": y, "theta": th})
    path = system.robots[2].motion[1]  # the camera looks from robot 2's sub-step path
    assert np.min(np.linalg.norm(path - np.array(system.pose_now()), axis=1)) < 1e-9
    with pytest.raises(ValueError, match="robot"):
        system.select(3)


def test_robots_that_touch_are_stopped_and_the_gap_keeps_them_apart(make_system):
    system = make_system(robots=2)
    s0 = 0.5
    system.robots[0].sim.reset(system.track.pose_at(s0))
    system.robots[1].sim.reset(system.track.pose_at(s0 - ROBOT_LENGTH - 0.15))  # 15 cm behind
    for _ in range(15):  # robot 0 stands (Stop), robot 1 is asked for Forward
        system.robots[0].inbox.submit("S", "op0")
        system.robots[1].inbox.submit("F", "op1")
        system.step_once()
    gap = np.hypot(*np.subtract(system.robots[0].vehicle.pose[:2],
                                system.robots[1].vehicle.pose[:2])) - ROBOT_LENGTH
    assert not system.robots[1].collided
    assert 0.0 < gap < 0.15  # it closed in, and its time-of-flight gap held it back
    # footprints that overlap: both robots stop for good
    system.robots[1].sim.reset(system.track.pose_at(s0 - 0.1))
    for _ in range(3):
        system.robots[0].inbox.submit("F", "op0")
        system.robots[1].inbox.submit("F", "op1")
        system.step_once()
    assert system.robots[0].collided and system.robots[1].collided
    still = system.robots[0].vehicle.pose
    system.step_once()
    assert system.robots[0].vehicle.pose == pytest.approx(still)


def test_the_link_routes_by_the_robot_field():
    inboxes = [PreferenceInbox(timeout_s=5.0) for _ in range(3)]
    server = LinkServer(inboxes[0], port=0, inboxes=inboxes).start()
    try:
        a, b, c = connect(server.port), connect(server.port), connect(server.port)
        a.sendall(b'{"preference": "L", "robot": 2}\n')
        b.sendall(b"F")  # the byte protocol drives robot 0
        c.sendall(b'{"preference": "R", "robot": 7}\n')  # no such robot: an error line
        assert until(lambda: inboxes[2].current() is Preference.LEFT)
        assert until(lambda: inboxes[0].current() is Preference.FORWARD)
        c.settimeout(5)
        lines = b""
        while b"no robot 7" not in lines:
            lines += c.recv(4096)
        assert json.loads(lines.splitlines()[-1])["type"] == "error"
        assert inboxes[1].current() is Preference.STOP  # untouched
        a.close()
        assert until(lambda: inboxes[2].status().reason == "disconnected")
    finally:
        server.stop()
    with pytest.raises(ValueError, match="robot 0"):
        LinkServer(inboxes[1], port=0, inboxes=inboxes)


def test_with_vision_each_camera_sees_the_other_robots(make_system):
    system = make_system(robots=2, perception="vision")
    for _ in range(2):
        system.step_once()
    seen = system.robots[1].sim.sensor.others
    assert seen is not None and seen.shape == (1, 3)
    np.testing.assert_allclose(seen[0], system.robots[0].vehicle.path[0], atol=1e-9)


def test_several_robots_config():
    with pytest.raises(ValueError, match="robots"):
        LiveConfig(robots=9)
    with pytest.raises(ValueError, match="learn off"):
        LiveSystem(LiveConfig(robots=2, learn="online", link_port=0))


def test_each_robot_arbitrates_its_own_driver():
    """Single-driver inboxes per robot: two connections may drive two robots; a second one on
    the same robot is told that another operator drives it."""
    inboxes = [PreferenceInbox(timeout_s=5.0) for _ in range(2)]
    server = LinkServer(inboxes[0], port=0, inboxes=inboxes).start()
    try:
        a, b = connect(server.port), connect(server.port)
        a.sendall(b'{"preference": "F", "robot": 1}\n')
        assert until(lambda: inboxes[1].current() is Preference.FORWARD)
        b.sendall(b'{"preference": "L", "robot": 1}\n')
        b.settimeout(5)
        got = b""
        while b"another operator" not in got:
            got += b.recv(4096)
        assert inboxes[1].current() is Preference.FORWARD
        b.sendall(b'{"preference": "R", "robot": 0}\n')  # robot 0 is free
        assert until(lambda: inboxes[0].current() is Preference.RIGHT)
        a.close()
        b.close()
    finally:
        server.stop()
