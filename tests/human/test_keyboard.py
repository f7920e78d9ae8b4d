"""Keyboard operator: key decoding, and ``fepilot keyboard`` in a real pseudo-terminal."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
import time

from fepilot.human.keyboard import KeyDecoder
from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.rover.preferences import Preference

P = Preference


def decode(*chunks: bytes) -> list[str]:
    d = KeyDecoder()
    names: list[str] = []
    for c in chunks:
        names += [k.name for k in d.feed(c)]
    return names + [k.name for k in d.flush()]


def test_arrows_wasd_space() -> None:
    d = KeyDecoder()
    keys = d.feed(b"\x1b[A\x1b[D\x1b[C\x1b[B\x1bOA wasdWn")
    assert [k.preference for k in keys] == [
        P.FORWARD, P.LEFT, P.RIGHT, P.STOP, P.FORWARD, P.STOP, P.FORWARD, P.LEFT, P.STOP,
        P.RIGHT, P.FORWARD, P.NONE]


def test_sequences_split_anywhere_and_modifiers() -> None:
    assert decode(b"\x1b", b"[", b"D") == ["left"]
    assert decode(b"\x1b[1;5", b"C") == ["right"]  # ctrl-right
    assert decode(b"\x1b") == ["esc"]
    assert decode(b"\x1b[H") == ["unknown"]


def test_quit_keys() -> None:
    d = KeyDecoder()
    assert [k.quit for k in d.feed(b"q\x03x")] == [True, True, False]


def _wait(cond, timeout: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        time.sleep(0.01)
    return bool(cond())


def test_keyboard_program_in_a_pty_drives_the_server() -> None:
    inbox = PreferenceInbox(timeout_s=1.0)
    with LinkServer(inbox, port=0) as server:
        master, slave = pty.openpty()
        proc = subprocess.Popen(
            [sys.executable, "-m", "fepilot", "keyboard", "--robot", f"127.0.0.1:{server.port}"],
            stdin=slave, stdout=slave, stderr=subprocess.PIPE,
        )
        os.close(slave)
        try:
            banner = b""
            while b"driving" not in banner:  # the terminal is in cbreak mode from here on
                banner += os.read(master, 1024)
            for keys, want in ((b"w", P.FORWARD), (b"\x1b[D", P.LEFT), (b"d", P.RIGHT),
                               (b" ", P.STOP), (b"\x1b[A", P.FORWARD)):
                os.write(master, keys)
                assert _wait(lambda want=want: inbox.current() is want), (keys, inbox.status())
            time.sleep(1.5)  # longer than the 1 s timeout: the keep-alive holds Forward
            assert inbox.current() is P.FORWARD
            os.write(master, b"q")
            assert proc.wait(timeout=10) == 0
            assert inbox.current() is P.STOP  # sent Stop and disconnected
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            os.close(master)
