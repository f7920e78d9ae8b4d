"""The operator link drives the live system: the authors' bytes, the safe mode, arbitration."""

from __future__ import annotations

import math

from fepilot.recording.csvlog import read_log
from tests.support import connect, wait_until


def test_raw_byte_is_used_by_the_next_control_step(make_system):
    system = make_system()
    system.step_once()
    assert system.state.latest()[0]["preference"] == "S"  # no driver yet: Stop
    v0 = system.inbox.version
    with connect(system.link.port) as sock:
        sock.sendall(b"L")  # the authors' wire format: one ASCII byte, no framing
        assert wait_until(lambda: system.inbox.version > v0)
        snap = system.step_once()  # the first control step after the byte arrived
        assert snap["preference"] == "L"
        assert snap["u_ref"] == {"v": 0.0, "omega": system.params.omega_ref}
        v1 = system.inbox.version
        sock.sendall(b"F")
        assert wait_until(lambda: system.inbox.version > v1)
        snap = system.step_once()
        assert snap["preference"] == "F"
        assert snap["chosen"]["v"] > 0
    log = read_log(system.log_path)
    assert list(log["preference"]) == ["S", "L", "F"]


def test_byte_reaches_the_running_loop_within_one_period(make_system):
    """With the real 5 Hz loop: the step running when the byte lands, or the next one, uses it."""
    system = make_system(control=True)
    assert wait_until(lambda: system.step_index >= 2)
    with connect(system.link.port) as sock:
        v0 = system.inbox.version
        _, sv = system.state.latest()
        sock.sendall(b"R")
        assert wait_until(lambda: system.inbox.version > v0)
        seen = []
        for _ in range(2):  # the step in progress (read before arrival) and the next one
            snap, sv = system.state.wait(sv, timeout=2.0)
            seen.append(snap["preference"])
        assert "R" in seen
        # and it stays in force while the client keeps sending, as the authors' client does
        sock.sendall(b"R")
        snap, sv = system.state.wait(sv, timeout=2.0)
        assert snap["preference"] == "R"


def test_disconnect_triggers_the_safe_mode(make_system):
    system = make_system(timeout_s=0.3)
    sock = connect(system.link.port)
    v0 = system.inbox.version
    sock.sendall(b"F")
    assert wait_until(lambda: system.inbox.version > v0)
    assert system.step_once()["preference"] == "F"
    v1 = system.inbox.version
    sock.close()
    assert wait_until(lambda: system.inbox.version > v1)  # the server saw the disconnect
    snap = system.step_once()
    assert snap["preference"] == "S" and snap["safe"]
    assert snap["chosen"] == {"v": 0.0, "omega": 0.0}


def test_silent_driver_triggers_the_safe_mode(make_system):
    system = make_system(timeout_s=0.2)
    with connect(system.link.port) as sock:
        v0 = system.inbox.version
        sock.sendall(b"F")
        assert wait_until(lambda: system.inbox.version > v0)
        assert system.step_once()["preference"] == "F"
        assert wait_until(lambda: system.inbox.status().safe, timeout=3.0)  # silence > timeout
        snap = system.step_once()
        assert snap["preference"] == "S" and snap["reason"] == "silent"
        assert snap["chosen"] == {"v": 0.0, "omega": 0.0}


def test_agent_safe_mode_keeps_following_the_lane(make_system):
    system = make_system(safe_mode="agent")
    snap = system.step_once()
    assert snap["preference"] == "none" and snap["safe"]
    assert snap["chosen"]["v"] > 0  # q(u) uniform: the agent drives on its own
    assert math.isfinite(snap["chosen"]["omega"])


def test_a_second_client_is_refused_while_one_drives(make_system):
    system = make_system()
    with connect(system.link.port) as a:
        v0 = system.inbox.version
        a.sendall(b"F")
        assert wait_until(lambda: system.inbox.version > v0)
        with connect(system.link.port) as b:
            reply = b.recv(4096)
            assert b"refused" in reply
        assert system.step_once()["preference"] == "F"
        # the console counts as another operator too
        assert system.submit("L", "ws#9:127.0.0.1") is False
