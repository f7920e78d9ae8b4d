"""Serving the console with uvicorn in a background thread (the control loop keeps its own)."""

from __future__ import annotations

import logging
import socket
import threading
import time

import uvicorn
from starlette.applications import Starlette

log = logging.getLogger("fepilot.console")


class ConsoleServer:
    """A uvicorn server for an ASGI app, on a socket bound before the thread starts.

    Parameters
    ----------
    app : Starlette
    host : str
        Address to bind (default loopback only).
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    """

    def __init__(self, app: Starlette, host: str = "127.0.0.1", port: int = 8000) -> None:
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port must be in 0..65535, got {port!r}")
        self.app = app
        self.host = host
        self._port_req = int(port)
        self._sock: socket.socket | None = None
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        """The bound port (0 before :meth:`start`)."""
        return 0 if self._sock is None else int(self._sock.getsockname()[1])

    @property
    def url(self) -> str:
        """``http://host:port/`` of the console."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self, timeout: float = 10.0) -> ConsoleServer:
        """Bind (errors surface here, e.g. a port in use), serve, return once accepting."""
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self._port_req))
        except OSError as exc:
            sock.close()
            raise ValueError(f"cannot bind the console to {self.host}:{self._port_req}: "
                             f"{exc.strerror or exc}") from exc
        sock.listen(128)
        sock.set_inheritable(True)
        self._sock = sock
        config = uvicorn.Config(self.app, log_level="warning", lifespan="on",
                                timeout_graceful_shutdown=1, access_log=False)
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]},
                                        name="fepilot-console", daemon=True)
        self._thread.start()
        t_end = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > t_end:
                raise RuntimeError("the console server did not start")
            time.sleep(0.01)
        log.info("console: serving on %s", self.url)
        return self

    def stop(self) -> None:
        """Ask uvicorn to exit, wait for it, close the socket (idempotent)."""
        console = getattr(self.app.state, "console", None)
        if console is not None:  # end the endless streams first, then the server
            console.close()
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():  # pragma: no cover - a stuck connection
                assert self._server is not None
                self._server.force_exit = True
                self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ConsoleServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
