"""Helpers for the loopback link tests: a served inbox and polling with a deadline."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer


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
