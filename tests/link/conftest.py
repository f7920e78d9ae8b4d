"""Helpers for the loopback link tests: a served inbox and polling with a deadline."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import pytest

from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer


def until(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Poll ``cond`` until true or ``timeout`` s (a deadline for slow CI, not a speed claim)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=3.0)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def read_line(s: socket.socket, timeout: float = 10.0) -> bytes:
    s.settimeout(timeout)
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = s.recv(1)
        if not chunk:
            break
        buf += chunk
    return buf


@pytest.fixture
def served() -> Iterator[tuple[PreferenceInbox, LinkServer]]:
    inbox = PreferenceInbox(timeout_s=0.3)
    server = LinkServer(inbox, port=0, takeover_after_s=0.4).start()
    try:
        yield inbox, server
    finally:
        server.stop()
