"""LinkServer on loopback with real sockets: protocols, safety, arbitration, abuse."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

from fepilot.link.client import LinkClient, parse_host_port
from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.rover.preferences import Preference
from tests.support import connect
from tests.support import wait_until as until

from .conftest import read_line

Served = tuple[PreferenceInbox, LinkServer]

P = Preference


def test_binds_loopback_by_default_and_reports_the_port() -> None:
    server = LinkServer(PreferenceInbox(), port=0).start()
    try:
        assert server.port > 0
        assert server._lsock is not None
        assert server._lsock.getsockname()[0] == "127.0.0.1"
    finally:
        server.stop()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", server.port), timeout=1.0)


def test_raw_authors_bytes_change_the_preference(served: Served) -> None:
    inbox, server = served
    s = connect(server.port)
    for byte, pref in [(b"F", P.FORWARD), (b"L", P.LEFT), (b"R", P.RIGHT), (b"S", P.STOP)]:
        s.sendall(byte)
        assert until(lambda pref=pref: inbox.current() is pref)
    s.sendall(b"Z")  # unknown byte: Stop, as the authors' robot does
    s.sendall(b"F")
    assert until(lambda: inbox.current() is P.FORWARD)
    s.sendall(b"Z")
    assert until(lambda: inbox.current() is P.STOP)
    s.close()


def test_disconnect_and_silence_trigger_the_safe_mode(served: Served) -> None:
    inbox, server = served
    s = connect(server.port)
    s.sendall(b"F")
    assert until(lambda: inbox.current() is P.FORWARD)
    s.close()
    assert until(lambda: inbox.status().reason == "disconnected")
    assert inbox.current() is P.STOP
    s = connect(server.port)
    s.sendall(b"L")
    assert until(lambda: inbox.current() is P.LEFT)
    # not before the timeout (0.3 s), at the inbox's own clock: the byte's arrival time from
    # its age, then the state just before and just after the timeout (no wall-clock bound)
    now = time.monotonic()
    age = inbox.status(now).age_s
    assert age is not None
    t_byte = now - age
    assert inbox.current(t_byte + 0.29) is P.LEFT
    assert inbox.current(t_byte + 0.31) is P.STOP
    assert until(lambda: inbox.current() is P.STOP)  # and over the wire: silent > timeout
    assert inbox.status().reason == "silent"
    s.close()


def test_agent_safe_mode_over_the_wire() -> None:
    inbox = PreferenceInbox(timeout_s=0.3, safe_mode="agent")
    with LinkServer(inbox, port=0) as server:
        s = connect(server.port)
        s.sendall(b"R")
        assert until(lambda: inbox.current() is P.RIGHT)
        s.close()
        assert until(lambda: inbox.current() is P.NONE)


def test_json_protocol_and_welcome(served: Served) -> None:
    inbox, server = served
    s = connect(server.port)
    s.sendall(b'{"preference": "L", "seq": 1, "t": 1.5}\n')
    assert json.loads(read_line(s)) == {"type": "welcome", "role": "driver"}
    assert until(lambda: inbox.current() is P.LEFT)
    s.sendall(b'{"preference": "R", "seq": 1}\n')  # stale: dropped
    s.sendall(b'{"preference": "none", "seq": 2}\n')
    assert until(lambda: inbox.current() is P.NONE)
    s.sendall(b"{oops}\n")  # malformed: an error line back, and Stop
    assert json.loads(read_line(s))["type"] == "error"
    assert until(lambda: inbox.current() is P.STOP)
    s.close()


def test_a_second_client_is_refused_with_a_message(served: Served) -> None:
    inbox, server = served
    a = connect(server.port)
    a.sendall(b"F")
    assert until(lambda: inbox.current() is P.FORWARD)
    b = connect(server.port)
    msg = json.loads(read_line(b))
    assert msg["type"] == "refused" and "driving" in msg["reason"]
    assert b.recv(10) == b""  # closed by the server
    a.sendall(b"L")
    assert until(lambda: inbox.current() is P.LEFT)
    a.close()
    b2 = connect(server.port)  # the slot is free again
    b2.sendall(b"R")
    assert until(lambda: inbox.current() is P.RIGHT)
    b2.close()


def test_extra_clients_can_watch() -> None:
    inbox = PreferenceInbox(timeout_s=1.0)
    with LinkServer(inbox, port=0, extra_clients="watch") as server:
        a = connect(server.port)
        a.sendall(b"F")
        assert until(lambda: inbox.current() is P.FORWARD)
        w = connect(server.port)
        hello = json.loads(read_line(w))
        assert hello["role"] == "watch" and hello["preference"] == "F"
        w.sendall(b"LLLL")  # a watcher cannot drive
        a.sendall(b"R")
        assert json.loads(read_line(w)) == {"type": "state", "preference": "R"}
        assert inbox.current() is P.RIGHT
        a.close()
        assert json.loads(read_line(w)) == {"type": "state", "preference": "S"}
        w.close()


def test_silent_driver_is_replaced(served: Served) -> None:
    """A half-open connection (silent, never closed) cannot hold the slot forever."""
    inbox, server = served
    a = connect(server.port)
    a.sendall(b'{"preference": "F"')  # half a message, then silence
    time.sleep(0.5)  # > takeover_after_s = 0.4
    b = connect(server.port)
    b.sendall(b"L")
    assert until(lambda: inbox.current() is P.LEFT)
    assert json.loads(read_line(a))["type"] == "closed"
    a.close()
    b.close()


def test_half_closed_client_counts_as_disconnected(served: Served) -> None:
    inbox, server = served
    s = connect(server.port)
    s.sendall(b"F")
    assert until(lambda: inbox.current() is P.FORWARD)
    s.shutdown(socket.SHUT_WR)  # FIN: no more commands can come
    assert until(lambda: inbox.status().reason == "disconnected")
    s.close()


def test_very_long_line_is_bounded(served: Served) -> None:
    inbox, server = served
    s = connect(server.port)
    s.sendall(b'{"preference": "F"}\n')
    assert until(lambda: inbox.current() is P.FORWARD)
    s.sendall(b'{"x": "' + b"a" * 2_000_000)  # 2 MB, no newline
    assert until(lambda: inbox.current() is P.STOP)  # too long: invalid -> Stop
    s.sendall(b'"}\n{"preference": "R"}\n')
    assert until(lambda: inbox.current() is P.RIGHT)
    for conn in server._conns.values():
        assert len(conn.parser._buf) <= conn.parser.config.max_line
    s.close()


def test_flood_of_bytes(served: Served) -> None:
    inbox, server = served
    s = connect(server.port, timeout=60.0)  # 4 MB through a busy 2-core machine
    rng = np.random.default_rng(1)
    payload = rng.choice(np.frombuffer(b"FLRS", dtype=np.uint8), 4_000_000).tobytes() + b"L"
    s.sendall(payload)
    assert until(lambda: inbox.current() is P.LEFT and inbox.version > 1, timeout=20.0)
    s.close()


def test_random_streams_over_real_sockets_never_kill_the_server(served: Served) -> None:
    inbox, server = served
    rng = np.random.default_rng(7)
    for i in range(150):  # most are refused: the previous one is still being closed
        s = connect(server.port)
        head = b"{" if i % 3 == 0 else b""
        s.sendall(head + rng.integers(0, 256, int(rng.integers(1, 3000)), dtype=np.uint8).tobytes())
        if i % 2:
            try:
                s.shutdown(socket.SHUT_WR)
            except OSError:  # already refused and closed by the server
                pass
        s.close()
    assert until(lambda: server.n_accepted + server.n_refused == 150 and not server._conns,
                 timeout=10.0)
    s = connect(server.port)
    s.sendall(b"R")
    assert until(lambda: inbox.current() is P.RIGHT), (server.clients, inbox.status())
    s.close()


def test_token_protects_the_json_protocol_and_refuses_bytes() -> None:
    inbox = PreferenceInbox()
    with LinkServer(inbox, port=0, token="k") as server:
        s = connect(server.port)
        s.sendall(b"F")
        assert json.loads(read_line(s))["type"] == "error"
        assert s.recv(10) == b""
        assert inbox.current() is P.STOP
        s = connect(server.port)
        s.sendall(b'{"preference": "F", "token": "wrong"}\n')
        assert "token" in json.loads(read_line(s))["error"]
        s = connect(server.port)
        s.sendall(b'{"preference": "F", "token": "k"}\n')
        assert until(lambda: inbox.current() is P.FORWARD)
        s.close()


def test_client_keeps_alive_and_reconnects() -> None:
    inbox = PreferenceInbox(timeout_s=0.5)
    server = LinkServer(inbox, port=0).start()
    port = server.port
    client = LinkClient("127.0.0.1", port, keepalive_s=0.1).start()
    try:
        client.send("F")
        assert until(lambda: inbox.current() is P.FORWARD)
        time.sleep(1.0)  # twice the timeout: keep-alives hold the preference
        assert inbox.current() is P.FORWARD
        assert client.role == "driver"
        server.stop()
        assert until(lambda: not client.connected.is_set())
        server = LinkServer(inbox, port=port).start()
        assert until(lambda: inbox.current() is P.FORWARD, timeout=6.0)
        assert client.n_connects >= 2
        client.send("R")
        assert until(lambda: inbox.current() is P.RIGHT)
    finally:
        client.close()
        assert until(lambda: inbox.current() is P.STOP)
        server.stop()


def test_byte_protocol_client_is_the_authors_wire() -> None:
    inbox = PreferenceInbox()
    with LinkServer(inbox, port=0) as server:
        with LinkClient("127.0.0.1", server.port, protocol="byte") as client:
            assert client.encode(P.LEFT) == b"L" and client.encode(P.NONE) == b""
            client.send("L")
            assert until(lambda: inbox.current() is P.LEFT)


def test_parse_host_port() -> None:
    assert parse_host_port("robot.local:6000") == ("robot.local", 6000)
    assert parse_host_port("10.0.0.2") == ("10.0.0.2", 5005)
    assert parse_host_port("[::1]:7000") == ("::1", 7000)
    for bad in (":5005", "host:0", "host:x", "host:70000"):
        with pytest.raises(ValueError):
            parse_host_port(bad)


def test_shared_inbox_keeps_every_named_operator() -> None:
    """--operators shared: every connection drives, named by its JSON operator field, else by
    the connection (the byte protocol); leaving drops only that operator."""
    inbox = PreferenceInbox(timeout_s=5.0, operators="shared")
    server = LinkServer(inbox, port=0).start()
    try:
        a, b, c = connect(server.port), connect(server.port), connect(server.port)
        a.sendall(b'{"preference": "F", "operator": "ana"}\n')
        b.sendall(b'{"preference": "L", "operator": "ben"}\n')
        c.sendall(b"R")
        assert until(lambda: len(inbox.operators()) == 3)
        ops = inbox.operators()
        assert ops["ana"] is P.FORWARD and ops["ben"] is P.LEFT
        (byte_name,) = set(ops) - {"ana", "ben"}
        assert byte_name.startswith("tcp#") and ops[byte_name] is P.RIGHT
        a.sendall(b'{"preference": "S", "operator": "ana"}\n')
        assert until(lambda: inbox.current() is P.STOP)  # a veto from anyone
        b.close()
        assert until(lambda: "ben" not in inbox.operators())
        assert set(inbox.operators()) == {"ana", byte_name}
        a.close()
        c.close()
        assert until(lambda: inbox.status().safe and inbox.status().reason == "disconnected")
    finally:
        server.stop()
