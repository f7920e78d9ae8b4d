"""The operator console's ASGI application (Starlette): page, camera stream, API, WebSocket.

Routes
------
- ``GET /`` the console; ``GET /headset`` the full-screen camera view for a headset browser.
- ``GET /stream.mjpg`` the onboard camera as MJPEG (``multipart/x-mixed-replace``);
  ``GET /frame.jpg`` the latest frame.
- ``GET /api/state``, ``GET /api/config``, ``GET /api/history``.
- ``POST /api/preference`` ``{"preference": "F"|"L"|"R"|"S", "token": ...}``,
  ``POST /api/pause`` ``{"paused": true|false}``, ``POST /api/reset``.
- ``GET /log.csv`` the run's log so far.
- ``WS /ws`` pushes ``{"type": "state", ...}`` every control step and accepts
  ``{"type": "preference", "preference": "F", "token": ...}``, ``{"type": "release"}``,
  ``{"type": "pause", "paused": bool}``, ``{"type": "reset"}``, ``{"type": "ping"}``.

When a token is set, every request that *acts* (preference, pause, reset) must carry it (JSON
field ``token``, header ``X-Fepilot-Token`` or ``Authorization: Bearer``); watching stays open.
Presentation only: no control math here.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import itertools
import json
import logging
from collections.abc import AsyncIterator
from importlib import resources
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from fepilot.console.hub import AsyncFeed, history_rows
from fepilot.live.board import jsonable
from fepilot.live.frames import Frame
from fepilot.live.system import LiveSystem
from fepilot.rover.preferences import Preference

log = logging.getLogger("fepilot.console")

STATIC_DIR = Path(str(resources.files("fepilot.console") / "static"))
BOUNDARY = "fepilotframe"
#: Preferences an operator may send from the console.
CONSOLE_PREFERENCES = ("F", "L", "R", "S")


class Console:
    """The console's shared state: the live system, the token and the async feeds.

    Parameters
    ----------
    system : LiveSystem
    token : str or None
        Required for acting requests when set.
    """

    def __init__(self, system: LiveSystem, token: str | None = None) -> None:
        self.system = system
        self.token = token
        self.state = AsyncFeed(system.state)
        self.frames = AsyncFeed(system.frames.board)
        self._ids = itertools.count(1)
        self.viewers = {"ws": 0, "mjpeg": 0}

    @property
    def token_required(self) -> bool:
        """Whether acting requests need the token."""
        return self.token is not None

    def authorized(self, supplied: object) -> bool:
        """True when no token is required or ``supplied`` equals it (constant time)."""
        if self.token is None:
            return True
        return isinstance(supplied, str) and hmac.compare_digest(
            supplied.encode(), self.token.encode())

    def new_source(self, kind: str, host: str | None) -> str:
        """A unique inbox source name for one viewer."""
        return f"{kind}#{next(self._ids)}:{host or '?'}"

    def act(self, message: dict[str, Any], source: str) -> dict[str, Any]:
        """Apply one acting message; returns the reply (``ok`` False with an ``error``)."""
        kind = message.get("type", "preference")
        if kind == "ping":
            return {"type": "pong", "ok": True}
        if not self.authorized(message.get("token")):
            return {"type": "ack", "ok": False, "status": 403,
                    "error": "a valid token is required to drive this robot"}
        if kind == "preference":
            raw = message.get("preference")
            if not isinstance(raw, str) or raw.strip().upper() not in CONSOLE_PREFERENCES:
                return {"type": "ack", "ok": False, "status": 400,
                        "error": f"preference must be one of F, L, R, S, got {raw!r}"}
            pref = Preference.parse(raw.strip().upper())
            accepted = self.system.submit(pref, source)
            reply: dict[str, Any] = {"type": "ack", "ok": accepted, "preference": pref.value,
                                     "status": 200 if accepted else 409}
            if not accepted:
                reply["error"] = ("another operator is driving "
                                  f"({self.system.selected_inbox.driver})")
            return reply
        if kind == "release":
            self.system.release(source)
            return {"type": "ack", "ok": True}
        if kind == "pause":
            paused = message.get("paused")
            if not isinstance(paused, bool):
                return {"type": "ack", "ok": False, "status": 400,
                        "error": "'paused' must be true or false"}
            self.system.set_paused(paused)
            return {"type": "ack", "ok": True, "paused": paused}
        if kind == "select":
            robot = message.get("robot")
            try:
                self.system.select(robot)  # type: ignore[arg-type]
            except ValueError as exc:
                return {"type": "ack", "ok": False, "status": 400, "error": str(exc)}
            return {"type": "ack", "ok": True, "robot": robot}
        if kind == "reset":
            self.system.request_reset()
            return {"type": "ack", "ok": True}
        return {"type": "ack", "ok": False, "status": 400, "error": f"unknown type {kind!r}"}

    def close(self) -> None:
        """End every stream and WebSocket push (from any thread)."""
        self.state.close_threadsafe()
        self.frames.close_threadsafe()

    def state_dict(self) -> dict[str, Any]:
        """The latest state plus viewer counts and camera figures."""
        state, _ = self.system.state.latest()
        frame = self.system.frames.latest()
        extra = {
            "viewers": dict(self.viewers),
            "camera": {"fps": round(self.system.frames.fps, 2),
                       "seq": frame.seq if frame else 0,
                       "width": frame.width if frame else None,
                       "height": frame.height if frame else None},
            "link_clients": [{"source": s, "role": r} for s, r in self.system.link.clients],
            "token_required": self.token_required,
        }
        return jsonable({**state, **extra})


def _token_of(request: Request, body: dict[str, Any]) -> object:
    if "token" in body:
        return body["token"]
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return request.headers.get("x-fepilot-token")


async def _json_body(request: Request) -> dict[str, Any] | JSONResponse:
    raw = await request.body()
    if len(raw) > 4096:
        return JSONResponse({"ok": False, "error": "body too large"}, status_code=413)
    if not raw.strip():
        return {}
    try:
        body = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return JSONResponse({"ok": False, "error": "body must be JSON"}, status_code=400)
    if not isinstance(body, dict):
        return JSONResponse({"ok": False, "error": "body must be a JSON object"},
                            status_code=400)
    return body


def create_app(system: LiveSystem, token: str | None = None) -> Starlette:
    """The console application for a running :class:`LiveSystem`.

    Parameters
    ----------
    system : LiveSystem
    token : str or None
        When set, acting requests must carry it (watching stays open).
    """
    console = Console(system, token)

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        loop = asyncio.get_running_loop()
        console.state.attach(loop)
        console.frames.attach(loop)
        try:
            yield
        finally:
            console.state.detach()
            console.frames.detach()

    async def page(request: Request) -> Response:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    async def headset(request: Request) -> Response:
        return FileResponse(STATIC_DIR / "headset.html", headers={"Cache-Control": "no-cache"})

    async def api_state(request: Request) -> Response:
        return JSONResponse(console.state_dict())

    async def api_config(request: Request) -> Response:
        cfg = system.config_dict()
        cfg["token_required"] = console.token_required
        cfg["log_available"] = system.log_path is not None
        return JSONResponse(cfg)

    async def api_history(request: Request) -> Response:
        return JSONResponse({"items": history_rows(system.state.history())})

    async def api_act(request: Request, kind: str) -> Response:
        body = await _json_body(request)
        if isinstance(body, JSONResponse):
            return body
        message = {**body, "type": kind, "token": _token_of(request, body)}
        host = request.client.host if request.client else None
        reply = console.act(message, f"http:{host}")
        reply.pop("type", None)
        return JSONResponse(reply, status_code=int(reply.pop("status", 200)))

    async def api_preference(request: Request) -> Response:
        return await api_act(request, "preference")

    async def api_pause(request: Request) -> Response:
        return await api_act(request, "pause")

    async def api_reset(request: Request) -> Response:
        return await api_act(request, "reset")

    async def log_csv(request: Request) -> Response:
        path = system.log_path
        if path is None or not path.exists():
            return JSONResponse({"error": "this run writes no log (no --out)"}, status_code=404)
        data = await asyncio.to_thread(path.read_bytes)  # a snapshot of a growing file
        return Response(data, media_type="text/csv", headers={
            "Content-Disposition": 'attachment; filename="log.csv"',
            "Cache-Control": "no-store"})

    async def frame_jpg(request: Request) -> Response:
        frame = system.frames.latest()
        if frame is None:
            return JSONResponse({"error": "no frame yet"}, status_code=503)
        return Response(frame.jpeg, media_type="image/jpeg",
                        headers={"Cache-Control": "no-store", "X-Frame-Seq": str(frame.seq)})

    async def stream(request: Request) -> Response:
        async def parts() -> AsyncIterator[bytes]:
            console.viewers["mjpeg"] += 1
            try:
                version = -1
                while not console.frames.closed:
                    frame, version_new = await console.frames.next(version)
                    if version_new == version or frame is None:
                        continue
                    version = version_new
                    assert isinstance(frame, Frame)
                    head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(frame.jpeg)}\r\n"
                            f"X-Frame-Seq: {frame.seq}\r\n\r\n").encode()
                    yield head + frame.jpeg + b"\r\n"  # the same bytes for every viewer
            finally:
                console.viewers["mjpeg"] -= 1

        return StreamingResponse(
            parts(), media_type=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
            headers={"Cache-Control": "no-store"})

    async def ws_endpoint(websocket: WebSocket) -> None:
        await websocket.accept()
        host = websocket.client.host if websocket.client else None
        source = console.new_source("ws", host)
        console.viewers["ws"] += 1

        async def push() -> None:
            await websocket.send_text(json.dumps({
                "type": "hello", "source": source, "token_required": console.token_required}))
            await websocket.send_text(json.dumps(
                {"type": "history", "items": history_rows(system.state.history())}))
            version = -1
            while not console.state.closed:
                _, version_new = await console.state.next(version, timeout=1.0)
                if version_new == version:
                    continue
                text, version = console.state.latest_json()
                await websocket.send_text(text)  # serialized once, shared by all viewers

        sender = asyncio.create_task(push())
        try:
            while True:
                raw = await websocket.receive_text()
                try:
                    message = json.loads(raw)
                    if not isinstance(message, dict):
                        raise ValueError("not an object")
                except ValueError:
                    await websocket.send_text(json.dumps(
                        {"type": "ack", "ok": False, "error": "messages must be JSON objects"}))
                    continue
                reply = console.act(message, source)
                if message.get("type") != "ping" or "id" in message:
                    if "id" in message:
                        reply["id"] = message["id"]
                    await websocket.send_text(json.dumps(reply))
            # the loop ends by an exception: a disconnect, or the server closing
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
            system.release(source)  # a driver that leaves triggers the safe mode now
            console.viewers["ws"] -= 1

    routes = [
        Route("/", page),
        Route("/headset", headset),
        Route("/api/state", api_state),
        Route("/api/config", api_config),
        Route("/api/history", api_history),
        Route("/api/preference", api_preference, methods=["POST"]),
        Route("/api/pause", api_pause, methods=["POST"]),
        Route("/api/reset", api_reset, methods=["POST"]),
        Route("/log.csv", log_csv),
        Route("/frame.jpg", frame_jpg),
        Route("/stream.mjpg", stream),
        WebSocketRoute("/ws", ws_endpoint),
        Mount("/static", StaticFiles(directory=STATIC_DIR), name="static"),
    ]
    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.console = console
    return app
