"""Fixtures of the live-system tests: a LiveSystem on free loopback ports."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fepilot.live import LiveConfig, LiveSystem


def wait_until(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Poll ``cond`` until true or ``timeout`` s pass (a deadline for the test, not a claim)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def connect(port: int) -> socket.socket:
    """A raw TCP client of the operator link (what the authors' laptop program does)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


@pytest.fixture
def make_system(tmp_path: Path) -> Iterator[Callable[..., LiveSystem]]:
    """Build and start LiveSystems (stopped at the end of the test)."""
    made: list[LiveSystem] = []

    def make(control: bool = False, **kw: object) -> LiveSystem:
        kw.setdefault("out", tmp_path / f"run{len(made)}")
        kw.setdefault("link_port", 0)
        kw.setdefault("camera_fps", 15.0)
        system = LiveSystem(LiveConfig.from_mapping(dict(kw)))
        made.append(system)
        return system.start(control=control)

    yield make
    for s in made:
        s.stop()
