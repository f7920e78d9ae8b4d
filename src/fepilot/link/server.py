"""The robot side of the operator link: a TCP server feeding a :class:`PreferenceInbox`.

One listening socket (127.0.0.1:5005 unless told otherwise), a ``selectors`` loop in one
background thread, and per connection a :class:`~fepilot.link.protocol.LinkParser` that
auto-detects the authors' one-byte protocol or our JSON lines. Arbitration with a single-driver
inbox: the first connection drives; while it is connected, further connections are refused with
a one-line JSON message (``extra_clients="refuse"``) or kept as read-only watchers that receive
the state (``extra_clients="watch"``). A driver silent for ``takeover_after_s`` loses its slot
to the next connection (this also frees the slot held by a half-open connection). With a shared
inbox (``operators = "shared"``) every connection, up to ``max_connections``, is an operator:
named by the first JSON ``operator`` field it sends, else by the connection (one operator per
byte-protocol connection).
"""

from __future__ import annotations

import itertools
import json
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from fepilot.link.inbox import PreferenceInbox
from fepilot.link.protocol import EventKind, LinkParser, ParserConfig
from fepilot.rover.preferences import Preference

__all__ = ["LinkServer"]

log = logging.getLogger("fepilot.link")

_RECV = 65536
_MAX_OUT = 65536  # bytes queued to a slow reader before further messages are dropped


@dataclass
class _Conn:
    sock: socket.socket
    source: str
    parser: LinkParser
    role: str  # "driver" | "watch"
    t_rx: float
    out: bytearray = field(default_factory=bytearray)
    last_pref: Preference | None = None
    welcomed: bool = False
    n_invalid: int = 0
    closing: bool = False
    operator: str | None = None  # the JSON ``operator`` name, once sent
    robot: int = 0  # the robot it drives (the JSON ``robot`` field, once sent)

    @property
    def name(self) -> str:
        """Who this connection is to the inbox: its operator name, or the connection."""
        return self.operator if self.operator is not None else self.source


class LinkServer:
    """TCP server speaking the byte and JSON-line operator protocols.

    Parameters
    ----------
    inbox : PreferenceInbox
        Where accepted preferences go.
    host : str
        Address to bind (default ``"127.0.0.1"``: loopback only).
    port : int
        TCP port (default 5005, the authors'); 0 picks a free one (see :attr:`port`).
    token : str or None
        Shared secret JSON messages must carry; with a token the byte protocol is refused.
    on_invalid : Preference or None
        What an unknown byte or malformed message counts as (default Stop; None ignores it).
    extra_clients : {"refuse", "watch"}
        What happens to connections while a driver is connected.
    takeover_after_s : float
        A driver silent this long (s) is replaced by the next connection.
    max_line : int
        Longest JSON line in bytes.
    max_connections : int
        Connections held at once (driver and watchers); more are refused.
    inboxes : sequence of PreferenceInbox, optional
        One inbox per robot (``fepilot serve --robots N``): a connection drives the robot its
        latest JSON ``robot`` field named (default 0, and always 0 for the byte protocol); every
        connection is accepted and each robot's inbox arbitrates its own drivers (a refused
        preference gets an error line).
    """

    def __init__(
        self,
        inbox: PreferenceInbox,
        host: str = "127.0.0.1",
        port: int = 5005,
        token: str | None = None,
        *,
        on_invalid: Preference | None = Preference.STOP,
        extra_clients: str = "refuse",
        takeover_after_s: float = 5.0,
        max_line: int = 4096,
        max_connections: int = 16,
        inboxes: list[PreferenceInbox] | None = None,
    ) -> None:
        if extra_clients not in ("refuse", "watch"):
            raise ValueError(f"extra_clients must be 'refuse' or 'watch', got {extra_clients!r}")
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port must be in 0..65535, got {port!r}")
        if takeover_after_s <= 0 or max_connections < 1:
            raise ValueError("takeover_after_s must be > 0 and max_connections >= 1")
        self.inbox = inbox
        self.inboxes = list(inboxes) if inboxes else [inbox]
        if self.inboxes[0] is not inbox:
            raise ValueError("inboxes[0] must be the server's inbox (robot 0)")
        self.host = host
        self._port_req = int(port)
        self.extra_clients = extra_clients
        self.takeover_after_s = float(takeover_after_s)
        self.max_connections = int(max_connections)
        self._pcfg = ParserConfig(on_invalid=on_invalid, max_line=max_line, token=token)
        self._sel: selectors.BaseSelector | None = None
        self._lsock: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._conns: dict[int, _Conn] = {}
        self._ids = itertools.count(1)
        self._port = 0
        self.n_accepted = 0
        self.n_refused = 0

    # -- life cycle ----------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The bound port (the real one when 0 was asked); 0 before :meth:`start`."""
        return self._port

    @property
    def clients(self) -> list[tuple[str, str]]:
        """(source, role) of the connections held now (a snapshot; for status displays)."""
        return [(c.source, c.role) for c in list(self._conns.values())]

    def start(self) -> LinkServer:
        """Bind, listen and serve in a background thread; returns once listening."""
        if self._thread is not None:
            raise RuntimeError("LinkServer already started")
        infos = socket.getaddrinfo(self.host, self._port_req, type=socket.SOCK_STREAM)
        family, _, _, _, addr = infos[0]
        lsock = socket.socket(family, socket.SOCK_STREAM)
        lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            lsock.bind(addr)
        except OSError:
            lsock.close()
            raise
        lsock.listen(16)
        lsock.setblocking(False)
        self._lsock = lsock
        self._port = int(lsock.getsockname()[1])
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(lsock, selectors.EVENT_READ, "listen")
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name="fepilot-link", daemon=True)
        self._thread.start()
        log.info("link: listening on %s:%d", self.host, self._port)
        return self

    def stop(self) -> None:
        """Stop serving and close every socket (the driver counts as disconnected)."""
        if self._thread is None:
            return
        self._running.clear()
        assert self._wake_w is not None
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        self._thread.join(timeout=5.0)
        self._thread = None
        for conn in list(self._conns.values()):
            self._close(conn, "server stopping")
        for s in (self._lsock, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        if self._sel is not None:
            self._sel.close()
        log.info("link: stopped")

    def __enter__(self) -> LinkServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the loop ------------------------------------------------------------------------
    def _loop(self) -> None:
        assert self._sel is not None
        while self._running.is_set():
            try:
                ready = self._sel.select(timeout=0.5)
            except OSError:  # pragma: no cover - selector closed under us
                break
            for key, mask in ready:
                if key.data == "listen":
                    self._accept()
                elif key.data == "wake":
                    try:
                        assert self._wake_r is not None
                        self._wake_r.recv(64)
                    except OSError:
                        pass
                else:
                    conn = self._conns.get(key.fd)
                    if conn is None:
                        continue
                    try:
                        if mask & selectors.EVENT_READ:
                            self._read(conn)
                        if mask & selectors.EVENT_WRITE and not conn.closing:
                            self._flush(conn)
                    except Exception:  # never let one connection kill the server
                        log.exception("link: error on %s; closing it", conn.source)
                        self._close(conn, "internal error")

    def _driver(self) -> _Conn | None:
        for c in self._conns.values():
            if c.role == "driver":
                return c
        return None

    def _accept(self) -> None:
        assert self._lsock is not None and self._sel is not None
        while True:
            try:
                sock, addr = self._lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. EMFILE
                log.warning("link: accept failed: %s", exc)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
            source = f"tcp#{next(self._ids)}:{addr[0]}:{addr[1]}"
            now = time.monotonic()
            driver = self._driver()
            each = self.inbox.shared or len(self.inboxes) > 1  # arbitration in the inboxes
            if (not each and driver is not None
                    and now - driver.t_rx > self.takeover_after_s):
                self._send_line(driver, {"type": "closed", "reason": "replaced after "
                                         f"{now - driver.t_rx:.1f} s of silence"})
                self._flush(driver)
                self._close(driver, "silent driver replaced")
                driver = None
            if driver is None or (each and len(self._conns) < self.max_connections):
                role = "driver"
            elif self.extra_clients == "watch" and len(self._conns) < self.max_connections:
                role = "watch"
            else:
                self._refuse(sock, source, "another operator is driving" if driver else "full")
                continue
            conn = _Conn(sock, source, LinkParser(self._pcfg), role, now)
            self._conns[sock.fileno()] = conn
            self._sel.register(sock, selectors.EVENT_READ)
            self.n_accepted += 1
            log.info("link: %s connected as %s", source, role)
            if role == "watch":
                self._send_line(conn, {"type": "welcome", "role": "watch",
                                       "preference": self.inbox.current().value})

    def _refuse(self, sock: socket.socket, source: str, reason: str) -> None:
        self.n_refused += 1
        log.info("link: refused %s: %s", source, reason)
        try:
            sock.send((json.dumps({"type": "refused", "reason": reason}) + "\n").encode())
        except OSError:
            pass
        sock.close()

    def _read(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(_RECV)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._close(conn, f"receive error: {exc}")
            return
        if not data:
            self._close(conn, "peer closed")
            return
        conn.t_rx = time.monotonic()
        if conn.role != "driver":
            return  # watchers are read-only; their input is discarded
        submit: Preference | None = None
        greet = False
        for ev in conn.parser.feed(data):
            if ev.operator is not None and conn.operator is None:
                conn.operator = ev.operator
                log.info("link: %s is operator %r", conn.source, ev.operator)
            elif ev.operator is not None and ev.operator != conn.operator:
                log.warning("link: %s sent operator %r after %r; a connection keeps its first "
                            "name", conn.source, ev.operator, conn.operator)
            if ev.robot is not None and ev.robot != conn.robot:
                if ev.robot >= len(self.inboxes):
                    self._send_line(conn, {"type": "error", "error": f"no robot {ev.robot}: "
                                           f"robots 0..{len(self.inboxes) - 1}"})
                    continue
                self.inboxes[conn.robot].disconnect(conn.name)  # it now drives another robot
                conn.robot = ev.robot
            if ev.kind is EventKind.PREFERENCE:
                submit = ev.preference
                greet = True
            elif ev.kind is EventKind.KEEPALIVE:
                submit = submit if submit is not None else conn.last_pref
                greet = True
            elif ev.kind is EventKind.INVALID:
                conn.n_invalid += 1
                if conn.n_invalid <= 10 or conn.n_invalid % 1000 == 0:
                    log.warning("link: %s sent invalid input (%s), treated as %s [#%d]",
                                conn.source, ev.detail,
                                ev.preference.label if ev.preference else "nothing",
                                conn.n_invalid)
                if ev.preference is not None:
                    submit = ev.preference
                if conn.parser.mode == "json" and conn.n_invalid <= 10:
                    self._send_line(conn, {"type": "error", "error": ev.detail})
            elif ev.kind is EventKind.STALE:
                log.debug("link: %s stale message dropped (%s)", conn.source, ev.detail)
            elif ev.kind is EventKind.AUTH_FAILED:
                log.warning("link: %s failed authentication: %s", conn.source, ev.detail)
                self._send_line(conn, {"type": "error", "error": ev.detail})
                self._flush(conn)
                self._close(conn, "authentication failed")
                return
            if conn.closing:  # a failed send of an error line closed it: submit nothing
                return
        if submit is not None:
            conn.last_pref = submit
            inbox = self.inboxes[conn.robot]
            changed = inbox.current() != submit
            if not inbox.submit(submit, conn.name) and len(self.inboxes) > 1:
                conn.n_invalid += 1
                if conn.n_invalid <= 10 and conn.parser.mode == "json":
                    self._send_line(conn, {"type": "error", "error": f"robot {conn.robot}: "
                                           f"another operator is driving ({inbox.driver})"})
                changed = False
            if changed:
                self._broadcast({"type": "state", "preference": submit.value})
        if greet and conn.parser.mode == "json" and not conn.welcomed:
            conn.welcomed = True
            self._send_line(conn, {"type": "welcome", "role": "driver"})

    def _broadcast(self, msg: dict[str, object]) -> None:
        for c in list(self._conns.values()):
            if c.role == "watch":
                self._send_line(c, msg)

    def _send_line(self, conn: _Conn, msg: dict[str, object]) -> None:
        if conn.closing:
            return
        line = (json.dumps(msg) + "\n").encode()
        if len(conn.out) + len(line) > _MAX_OUT:
            return  # a reader that does not read loses messages, never our memory
        conn.out += line
        self._flush(conn)

    def _flush(self, conn: _Conn) -> None:
        assert self._sel is not None
        if conn.closing:
            return
        if conn.out:
            try:
                n = conn.sock.send(conn.out)
                del conn.out[:n]
            except (BlockingIOError, InterruptedError):
                pass
            except OSError as exc:
                self._close(conn, f"send error: {exc}")
                return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.out else 0)
        try:
            self._sel.modify(conn.sock, events)
        except (KeyError, ValueError):
            pass

    def _close(self, conn: _Conn, reason: str) -> None:
        if conn.closing:
            return
        conn.closing = True
        fd = conn.sock.fileno()
        self._conns.pop(fd, None)
        if self._sel is not None:
            try:
                self._sel.unregister(conn.sock)
            except (KeyError, ValueError, OSError):
                pass
        conn.sock.close()
        if conn.role == "driver":
            self.inboxes[conn.robot].disconnect(conn.name)
            self._broadcast({"type": "state", "preference": self.inbox.current().value})
        log.info("link: %s closed (%s)", conn.source, reason)
