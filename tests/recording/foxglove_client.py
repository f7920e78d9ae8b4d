"""A small client of the Foxglove WebSocket protocol, written from its specification.

It speaks the subprotocol ``foxglove.sdk.v1`` (what the SDK's server and the Foxglove app agree
on): the server's text messages are JSON objects with an ``op`` (``serverInfo``, ``advertise``,
...); the client subscribes with ``{"op": "subscribe", "subscriptions": [{"id", "channelId"}]}``;
each message then arrives as a binary ``messageData`` frame: opcode 0x01, the subscription id
(uint32, little-endian), the timestamp (uint64 ns, little-endian), the payload (here JSON).
"""

from __future__ import annotations

import base64
import json
import socket
import struct
import threading
from dataclasses import dataclass
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.support import wait_until

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


@dataclass(frozen=True)
class Received:
    """One decoded ``messageData`` frame."""

    topic: str
    subscription: int
    timestamp_ns: int
    data: dict[str, Any]


def decode_message_data(frame: bytes) -> tuple[int, int, bytes]:
    """(subscription id, timestamp ns, payload) of a binary ``messageData`` frame."""
    if frame[0] != MESSAGE_DATA:
        raise ValueError(f"not a messageData frame: opcode {frame[0]:#x}")
    sub, ts = struct.unpack_from("<IQ", frame, 1)
    return sub, ts, frame[13:]


class FoxgloveClient:
    """Connect, read ``serverInfo``, collect ``advertise`` and decoded messages on a thread."""

    def __init__(self, url: str, timeout: float = 5.0) -> None:
        self.ws: ClientConnection = connect(url, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                                            max_size=None, open_timeout=timeout)
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] = json.loads(self.ws.recv(timeout=timeout))
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.received: list[Received] = []
        self.other_ops: list[dict[str, Any]] = []
        self._topics: dict[int, str] = {}  # subscription id -> topic
        self._next_id = 1
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    with self._lock:
                        if msg["op"] == "advertise":
                            for ch in msg["channels"]:
                                self.channels[ch["topic"]] = ch
                        elif msg["op"] == "unadvertise":
                            gone = set(msg["channelIds"])
                            self.channels = {t: c for t, c in self.channels.items()
                                             if c["id"] not in gone}
                        else:
                            self.other_ops.append(msg)
                    continue
                sub, ts, payload = decode_message_data(frame)
                with self._lock:
                    self.received.append(Received(self._topics[sub], sub, ts,
                                                  json.loads(payload)))
        except (ConnectionClosed, OSError):
            return

    def wait_advertised(self, *topics: str, timeout: float = 5.0) -> None:
        """Wait until every topic has been advertised."""
        assert wait_until(lambda: all(t in self.channels for t in topics), timeout), (
            f"not advertised: {sorted(set(topics) - set(self.channels))}")

    def subscribe(self, *topics: str) -> None:
        """Subscribe to advertised topics (one subscription id each)."""
        self.wait_advertised(*topics)
        subs = []
        with self._lock:
            for topic in topics:
                sid = self._next_id
                self._next_id += 1
                self._topics[sid] = topic
                subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def on(self, topic: str) -> list[Received]:
        """The messages received so far on ``topic``, in arrival order."""
        with self._lock:
            return [r for r in self.received if r.topic == topic]

    def drop(self) -> None:
        """Vanish without a closing handshake (a crashed viewer, a pulled cable)."""
        sock = self.ws.socket
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        sock.close()
        self._thread.join(5)

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def stalled_subscriber(port: int, channel: int) -> socket.socket:
    """A raw client that does the WebSocket handshake, subscribes and then never reads."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a tiny window, soon full
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(b"0123456789abcdef").decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n"
                  "\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:  # the server's answer; then we stop reading
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    sub = json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]})
    assert len(sub) < 126
    # one masked text frame (mask key 0: the payload goes as it is)
    sock.sendall(bytes([0x81, 0x80 | len(sub)]) + b"\0\0\0\0" + sub.encode())
    return sock
