"""The operator side of the link: a client that keeps the robot informed, and reconnects.

:class:`LinkClient` holds the operator's current preference and sends it whenever it changes
and again every ``keepalive_s`` (the robot falls back to its safe mode after 1 s of silence).
A background thread owns the socket: it connects, reconnects with a capped exponential
back-off when the robot goes away, reads the server's JSON status lines (welcome / refused /
error) and sends. Two wire formats: ``"json"`` (ours; preference, timestamp, sequence number,
token) and ``"byte"`` (the authors' one ASCII byte; it cannot express ``NONE``, for which it
sends nothing, nor carry a token).
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time

from fepilot.rover.preferences import Preference

__all__ = ["LinkClient", "parse_host_port"]

log = logging.getLogger("fepilot.link.client")


def parse_host_port(text: str, default_port: int = 5005, *, default_host: str | None = None,
                    any_port: bool = False) -> tuple[str, int]:
    """Split ``"HOST:PORT"`` (or ``"HOST"``, or ``"[v6]:PORT"``) into (host, port).

    With ``default_host``, a bare ``"PORT"`` is accepted too; with ``any_port``, port 0 (any
    free port, for a server) is.

    Raises
    ------
    ValueError
        On an empty host or a port outside 1..65535 (0..65535 with ``any_port``).
    """
    text = text.strip()
    low = 0 if any_port else 1
    if default_host is not None and text.isdigit():
        host, port_s = default_host, text
    elif text.startswith("["):
        host, _, rest = text[1:].partition("]")
        port_s = rest[1:] if rest.startswith(":") else ""
    elif text.count(":") == 1:
        host, port_s = text.split(":")
    else:
        host, port_s = text, ""
    if not host:
        raise ValueError(f"no host in {text!r}; expected HOST:PORT")
    try:
        port = int(port_s) if port_s else default_port
    except ValueError:
        raise ValueError(f"bad port in {text!r}; expected HOST:PORT") from None
    if not low <= port <= 65535:
        raise ValueError(f"port {port} out of range {low}..65535")
    return host, port


class LinkClient:
    """A reconnecting sender of preferences.

    Parameters
    ----------
    host, port : str, int
        The robot's link server.
    protocol : {"json", "byte"}
    token : str or None
        Shared secret (JSON protocol only).
    keepalive_s : float
        Re-send period of the current preference (s); well under the robot's 1 s timeout.
    reconnect : bool
        Reconnect after a failure (with back-off up to ``max_backoff_s``).
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        protocol: str = "json",
        token: str | None = None,
        keepalive_s: float = 0.25,
        reconnect: bool = True,
        max_backoff_s: float = 2.0,
    ) -> None:
        if protocol not in ("json", "byte"):
            raise ValueError(f"protocol must be 'json' or 'byte', got {protocol!r}")
        if protocol == "byte" and token is not None:
            raise ValueError("the byte protocol cannot carry a token; use protocol='json'")
        if not 0 < keepalive_s < 1.0:
            raise ValueError(f"keepalive_s must be in (0, 1) s, got {keepalive_s!r}")
        self.host, self.port = host, int(port)
        self.protocol = protocol
        self.token = token
        self.keepalive_s = float(keepalive_s)
        self.reconnect = reconnect
        self.max_backoff_s = float(max_backoff_s)
        self._pref = Preference.STOP
        self._seq = 0
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self.role: str | None = None  # "driver" / "watch" once the server says so
        self.last_error: str | None = None
        self.connected = threading.Event()
        self.n_sent = 0
        self.n_connects = 0

    # -- public --------------------------------------------------------------------------
    def start(self) -> LinkClient:
        """Start the background thread (it connects on its own)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fepilot-link-client",
                                            daemon=True)
            self._thread.start()
        return self

    def send(self, preference: Preference | str) -> None:
        """Set the current preference; it goes out at once if it changed."""
        pref = Preference.parse(preference)
        with self._lock:
            changed = pref != self._pref
            self._pref = pref
        if changed:
            self._dirty.set()

    @property
    def preference(self) -> Preference:
        """The preference being sent."""
        with self._lock:
            return self._pref

    def close(self, final: Preference | None = Preference.STOP) -> None:
        """Send ``final`` (default Stop) if connected, then close and join the thread."""
        if final is not None:
            with self._lock:
                self._pref = final
            self._send_current()
        self._stop.set()
        self._dirty.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        self._drop()

    def __enter__(self) -> LinkClient:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -----------------------------------------------------------------------
    def encode(self, pref: Preference) -> bytes:
        """The wire bytes of one message for ``pref`` (and advance the sequence number)."""
        if self.protocol == "byte":
            return b"" if pref is Preference.NONE else pref.value.encode("ascii")
        self._seq += 1
        msg: dict[str, object] = {"preference": pref.value, "seq": self._seq, "t": time.time()}
        if self.token is not None:
            msg["token"] = self.token
        return (json.dumps(msg) + "\n").encode()

    def _drop(self) -> None:
        with self._lock:
            sock, self._sock = self._sock, None
        self.connected.clear()
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def _send_current(self) -> bool:
        with self._lock:
            sock = self._sock
            data = self.encode(self._pref)
            if sock is None:
                return False
            if not data:
                return True
            try:
                sock.sendall(data)
                self.n_sent += 1
                return True
            except OSError as exc:
                self.last_error = f"send failed: {exc}"
        self._drop()
        return False

    def _connect(self) -> bool:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=2.0)
        except OSError as exc:
            self.last_error = f"cannot connect to {self.host}:{self.port}: {exc}"
            return False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(None)
        with self._lock:
            self._sock = sock
        self.n_connects += 1
        self.connected.set()
        threading.Thread(target=self._reader, args=(sock,), daemon=True,
                         name="fepilot-link-reader").start()
        log.info("link client: connected to %s:%d", self.host, self.port)
        return True

    def _reader(self, sock: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                data = sock.recv(4096)
            except OSError:
                break
            if not data:
                break
            buf = (buf + data)[-65536:]
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._on_line(line)
        if self._sock is sock:
            self.last_error = self.last_error or "connection closed by the robot"
            self._drop()

    def _on_line(self, line: bytes) -> None:
        try:
            msg = json.loads(line)
        except (ValueError, RecursionError):
            return
        if not isinstance(msg, dict):
            return
        kind = msg.get("type")
        if kind == "welcome":
            self.role = str(msg.get("role"))
        elif kind in ("refused", "closed", "error"):
            self.last_error = f"robot: {kind}: {msg.get('reason') or msg.get('error')}"
            log.warning("link client: %s", self.last_error)
            if kind == "refused":
                self.role = "refused"

    def _run(self) -> None:
        backoff = 0.1
        while not self._stop.is_set():
            if self._sock is None:
                if self.n_connects and not self.reconnect:
                    return
                if not self._connect():
                    if not self.reconnect:
                        return
                    self._stop.wait(backoff)
                    backoff = min(2 * backoff, self.max_backoff_s)
                    continue
                backoff = 0.1
                self._send_current()
            fired = self._dirty.wait(self.keepalive_s)
            if self._stop.is_set():
                return
            if fired:
                self._dirty.clear()
            self._send_current()
