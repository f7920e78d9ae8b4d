"""PreferenceInbox: holding, timeout, safe modes, one driver, thread safety."""

from __future__ import annotations

import threading

import pytest

from fepilot.link.inbox import PreferenceInbox
from fepilot.rover.preferences import Preference

P = Preference


def test_before_any_driver_the_safe_mode_applies() -> None:
    assert PreferenceInbox().current(now=0.0) is P.STOP
    assert PreferenceInbox(safe_mode="agent").current(now=0.0) is P.NONE


def test_preference_is_held_until_the_timeout() -> None:
    box = PreferenceInbox(timeout_s=1.0)
    assert box.submit("F", "a", t=10.0)
    assert box.current(now=10.5) is P.FORWARD
    assert box.current(now=11.0) is P.FORWARD  # silence of exactly the timeout: still held
    assert box.current(now=11.01) is P.STOP
    st = box.status(now=11.5)
    assert st.safe and st.reason == "silent" and st.driver is None
    assert box.submit("L", "a", t=12.0)  # the driver comes back
    assert box.current(now=12.1) is P.LEFT


def test_agent_safe_mode_gives_none() -> None:
    box = PreferenceInbox(timeout_s=0.5, safe_mode="agent")
    box.submit(P.RIGHT, "a", t=0.0)
    assert box.current(now=0.4) is P.RIGHT
    assert box.current(now=0.6) is P.NONE


def test_disconnect_triggers_the_safe_mode_at_once() -> None:
    box = PreferenceInbox(timeout_s=10.0)
    box.submit("F", "a", t=0.0)
    box.disconnect("b")  # not the driver: no effect
    assert box.current(now=0.1) is P.FORWARD
    box.disconnect("a")
    st = box.status(now=0.1)
    assert st.preference is P.STOP and st.reason == "disconnected"


def test_one_driver_at_a_time() -> None:
    box = PreferenceInbox(timeout_s=1.0)
    assert box.submit("F", "a", t=0.0)
    assert not box.submit("L", "b", t=0.5)  # refused while a drives
    assert box.current(now=0.6) is P.FORWARD
    assert box.submit("L", "b", t=1.6)  # a silent > 1 s: b takes over
    assert box.driver is None or box.status(now=1.7).driver == "b"
    assert not box.submit("S", "a", t=1.8)
    assert box.current(now=1.9) is P.LEFT


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        PreferenceInbox(timeout_s=0)
    with pytest.raises(ValueError):
        PreferenceInbox(safe_mode="coast")
    box = PreferenceInbox()
    with pytest.raises(ValueError):
        box.submit("Q", "a")
    with pytest.raises(ValueError):
        box.submit("F", "a", t=float("nan"))


def test_concurrent_submissions_and_wait() -> None:
    box = PreferenceInbox(timeout_s=5.0)
    v0 = box.version

    def worker() -> None:
        for _ in range(500):
            box.submit("F", "a")

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    assert box.wait(v0, timeout=5.0) != v0
    for t in threads:
        t.join()
    assert box.version == v0 + 2000
    assert box.current() is P.FORWARD


def test_shared_inbox_lists_operators_and_drops_the_silent() -> None:
    inbox = PreferenceInbox(timeout_s=1.0, operators="shared")
    assert inbox.submit("F", "ana", t=0.0) and inbox.submit("L", "ben", t=0.5)
    assert inbox.operators(0.9) == {"ana": Preference.FORWARD, "ben": Preference.LEFT}
    assert inbox.current(0.9) is Preference.LEFT  # the most recent
    assert inbox.operators(1.2) == {"ben": Preference.LEFT}  # ana silent > 1 s
    st = inbox.status(2.0)
    assert st.safe and st.reason == "silent" and st.preference is Preference.STOP
    with pytest.raises(ValueError, match="operators"):
        PreferenceInbox(operators="many")
