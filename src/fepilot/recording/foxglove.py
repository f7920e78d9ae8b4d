"""A live Foxglove stream of a running system: the MCAP channels over a WebSocket server.

:class:`FoxgloveLive` runs a Foxglove WebSocket server (the ``foxglove-sdk`` package) and
publishes the same channels, topics and JSON schemas as :class:`~fepilot.recording.mcap.McapLog`
(:data:`~fepilot.recording.mcap.TOPICS`): lane pose seen and true, preference, pi*(u|x) over
the action grid (and its heat map), command, environment model, operators, camera frames and
events. It implements :class:`~fepilot.recording.sinks.RecordSink`, so the drive loop records
into it as into a file. With a simulated world it also publishes

- ``/tf``: the robot's world pose as a ``foxglove.FrameTransforms`` (parent ``map``, child
  ``base_link``), each control step (:meth:`FoxgloveLive.world_pose`);
- ``/track``: the road as a ``foxglove.SceneUpdate`` in frame ``map`` (road surface, white
  lines and yellow dashes as line strips, the robot's body in ``base_link``), sent when the
  track is set and again to every new subscriber (:meth:`FoxgloveLive.track`).

Publishing never waits: with no client subscribed to a channel a message costs a dictionary
lookup (images and the heat map are not even encoded); the SDK queues each client's messages
and drops the oldest when a slow client falls behind (``backlog`` messages); a failure of the
server is logged once and the message dropped, never raised into the control loop.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from fepilot.recording.mcap import SCHEMAS, TOPICS, JsonRecorder, _stamp

if TYPE_CHECKING:
    import foxglove

    from fepilot.sim.track import Track

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "LIVE_SCHEMAS",
    "LIVE_TOPICS",
    "SDK_REQUIREMENT",
    "TRUTH_TOPIC",
    "FoxgloveLive",
    "scene_update",
    "track_stations",
]

_log = logging.getLogger("fepilot.foxglove")

#: Where the server listens unless told otherwise (loopback: this machine only).
DEFAULT_HOST = "127.0.0.1"
#: Foxglove's usual WebSocket port.
DEFAULT_PORT = 8765
#: What to install when the SDK is missing.
SDK_REQUIREMENT = "foxglove-sdk>=0.30,<0.31"

#: Topics of the live stream beyond the MCAP file's: the robot's world pose and the track.
LIVE_TOPICS: dict[str, str] = {"transform": "/tf", "scene": "/track"}
#: The simulator's ground truth of the lane pose (as the live system records it).
TRUTH_TOPIC = "/lane_pose/truth"

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"},
         "required": list("xyz")}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"},
         "required": list("xyzw")}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"},
          "required": list("rgba")}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT},
         "required": ["position", "orientation"]}
_TIME = SCHEMAS["foxglove.Log"]["properties"]["timestamp"]
_DURATION = {"type": "object", "properties": {"sec": {"type": "integer"},
                                              "nsec": {"type": "integer", "minimum": 0}}}
_ARRAY = {"type": "array", "items": {"type": "object"}}

#: JSON schemas (Foxglove's well-known message types, the fields we use) of :data:`LIVE_TOPICS`.
LIVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransforms": {
        "title": "foxglove.FrameTransforms",
        "description": "An array of FrameTransform messages",
        "type": "object",
        "properties": {"transforms": {"type": "array", "items": {
            "title": "foxglove.FrameTransform",
            "type": "object",
            "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                           "child_frame_id": {"type": "string"}, "translation": _VEC3,
                           "rotation": _QUAT},
            "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                         "rotation"],
        }}},
        "required": ["transforms"],
    },
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": _ARRAY,
            "entities": {"type": "array", "items": {
                "title": "foxglove.SceneEntity",
                "type": "object",
                "properties": {
                    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                    "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
                    "metadata": _ARRAY, "arrows": _ARRAY, "cubes": _ARRAY, "spheres": _ARRAY,
                    "cylinders": _ARRAY, "triangles": _ARRAY, "texts": _ARRAY, "models": _ARRAY,
                    "lines": {"type": "array", "items": {
                        "title": "foxglove.LinePrimitive",
                        "type": "object",
                        "properties": {
                            "type": {"type": "integer", "enum": [0, 1, 2]},
                            "pose": _POSE, "thickness": {"type": "number"},
                            "scale_invariant": {"type": "boolean"},
                            "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
                            "colors": {"type": "array", "items": _COLOR},
                            "indices": {"type": "array", "items": {"type": "integer"}},
                        },
                    }},
                },
            }},
        },
        "required": ["deletions", "entities"],
    },
}

#: Schema name of every topic the stream advertises from the start.
_CHANNELS: dict[str, str] = {
    TOPICS["lane_pose"]: "fepilot.LanePose",
    TRUTH_TOPIC: "fepilot.LanePose",
    TOPICS["command"]: "fepilot.Command",
    TOPICS["preference"]: "fepilot.Preference",
    TOPICS["policy"]: "fepilot.Policy",
    TOPICS["policy_heatmap"]: "foxglove.CompressedImage",
    TOPICS["image"]: "foxglove.CompressedImage",
    TOPICS["log"]: "foxglove.Log",
    TOPICS["env_model"]: "fepilot.EnvModel",
    TOPICS["operators"]: "fepilot.Operators",
    LIVE_TOPICS["transform"]: "foxglove.FrameTransforms",
    LIVE_TOPICS["scene"]: "foxglove.SceneUpdate",
}
#: Channels that need a simulated world (no world pose or track on a real robot).
_WORLD_TOPICS = (TRUTH_TOPIC, LIVE_TOPICS["transform"], LIVE_TOPICS["scene"])

_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
_ROAD = {"r": 0.18, "g": 0.18, "b": 0.2, "a": 1.0}
_WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
_YELLOW = {"r": 1.0, "g": 0.85, "b": 0.0, "a": 1.0}
_DUCKIE = {"r": 1.0, "g": 0.75, "b": 0.1, "a": 1.0}
#: Longest arc between two points of a line strip on a curve, rad.
_ARC_STEP = math.radians(5.0)


def _import_sdk() -> Any:
    try:
        import foxglove
    except ImportError as exc:  # a partial install: name what is missing
        raise ImportError(f"the live Foxglove stream needs the foxglove-sdk package: "
                          f"pip install '{SDK_REQUIREMENT}'") from exc
    return foxglove


class FoxgloveLive(JsonRecorder):
    """A Foxglove WebSocket server streaming a run's records (see the module docstring).

    The server starts when the object is made and stops with :meth:`close`.

    Parameters
    ----------
    host : str
        Address to listen on (default loopback: only this machine can connect).
    port : int
        Port to listen on; 0 picks a free one (see :attr:`port`).
    world : bool
        Advertise the simulated world's channels (``/lane_pose/truth``, ``/tf``, ``/track``);
        False on a real robot, which knows neither its world pose nor the track.
    jpeg_quality : int
        JPEG quality (1..100) of :meth:`image`.
    backlog : int
        Messages queued per client before the oldest are dropped (a slow client).
    name : str
        Server name shown by Foxglove.

    Raises
    ------
    ImportError
        Without the foxglove-sdk package.
    ValueError
        If the server cannot listen on ``host:port``.

    Notes
    -----
    Times ``t`` are seconds (>= 0) on the run's log clock (wall time since the epoch for the
    live system; the start's wall time plus simulated time for an experiment); they become the
    messages' timestamps. The methods are thread-safe.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 world: bool = True, jpeg_quality: int = 85, backlog: int = 256,
                 name: str = "fepilot") -> None:
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality!r}")
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {port!r}")
        if int(backlog) < 1:
            raise ValueError(f"backlog must be >= 1, got {backlog!r}")
        sdk = _import_sdk()
        self.host = host
        self.world = bool(world)
        self.jpeg_quality = int(jpeg_quality)
        self._lock = threading.Lock()
        self._closed = False
        self._failed = False
        self._scene: bytes | None = None
        self._last_ns = 0  # the latest timestamp sent
        self._shift_ns = 0  # added to every time since the last new_run()
        self._rebase = False
        self.messages_sent = 0
        self._context = sdk.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, schema in _CHANNELS.items():
            if self.world or topic not in _WORLD_TOPICS:
                self._channel(topic, schema)
        try:
            self._server = sdk.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=_listener(self, sdk), message_backlog_size=int(backlog))
        except RuntimeError as exc:
            for ch in self._channels.values():
                ch.close()
            raise ValueError(f"cannot start the Foxglove server on {host}:{port}: {exc}") from exc
        self.port: int = int(self._server.port)

    @property
    def url(self) -> str:
        """The address to open in Foxglove (``ws://HOST:PORT``)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    # -- channels ------------------------------------------------------------------------
    def _channel(self, topic: str, schema: str) -> foxglove.Channel:
        ch = self._channels.get(topic)
        if ch is None:
            import foxglove

            ch = foxglove.Channel(topic, schema={**SCHEMAS, **LIVE_SCHEMAS}[schema],
                                  context=self._context)
            self._channels[topic] = ch
        return ch

    def subscribed(self, topic: str) -> bool:
        """Whether a client is subscribed to ``topic`` now."""
        ch = self._channels.get(topic)
        return ch is not None and not self._closed and ch.has_sinks()

    def _wants(self, topic: str) -> bool:
        return self.subscribed(topic)

    def new_run(self) -> None:
        """The next records start a new run on a clock of its own: from then on their times are
        shifted, if need be, so that they continue after the latest message sent instead of
        going back in time (a run paced faster than real time ends ahead of the wall clock)."""
        with self._lock:
            self._rebase = True

    def _time_ns(self, t: float) -> int:
        t_ns = super()._time_ns(t)
        with self._lock:
            if self._rebase:
                self._rebase = False
                self._shift_ns = max(0, self._last_ns + 1 - t_ns)
            return t_ns + self._shift_ns

    def _write(self, topic: str, schema: str, t: float, payload: Mapping[str, Any]) -> None:
        t_ns = self._time_ns(t)
        with self._lock:
            if self._closed:
                return
            self._last_ns = max(self._last_ns, t_ns)
            ch = self._channel(topic, schema)
        if not ch.has_sinks():  # nobody listens: nothing to encode or send
            return
        self._send(ch, json.dumps(payload, allow_nan=False, separators=(",", ":")).encode(),
                   t_ns)

    def _send(self, ch: foxglove.Channel, data: bytes, t_ns: int) -> None:
        try:
            ch.log(data, log_time=t_ns)  # queued per client; never waits for one
            with self._lock:
                self.messages_sent += 1
        except Exception as exc:  # the stream is a viewer: it must never stop the robot
            if not self._failed:
                self._failed = True
                _log.warning("Foxglove stream: message dropped (%s: %s); further failures "
                             "are dropped silently", type(exc).__name__, exc)

    # -- the simulated world -------------------------------------------------------------
    def world_pose(self, t: float, x: float, y: float, theta: float) -> None:
        """Publish the robot's world pose (m, m, rad) as the transform map -> base_link."""
        if not self.world:
            raise ValueError("this Foxglove stream has no world (world=False)")
        t_ns = self._time_ns(t)
        half = 0.5 * float(theta)
        payload = {"transforms": [{
            "timestamp": _stamp(t_ns), "parent_frame_id": "map", "child_frame_id": "base_link",
            "translation": {"x": float(x), "y": float(y), "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
        }]}
        self._write(LIVE_TOPICS["transform"], "foxglove.FrameTransforms", t, payload)

    def track(self, track: Track, t: float | None = None) -> None:
        """Publish the track as scene markers in frame ``map`` (and to every new subscriber).

        ``t`` (s, the log clock) stamps the scene; default: the latest message's time, or now.
        """
        if not self.world:
            raise ValueError("this Foxglove stream has no world (world=False)")
        t_ns = self._time_ns(t) if t is not None else (self._last_ns or time.time_ns())
        data = json.dumps(scene_update(track, t_ns), allow_nan=False,
                          separators=(",", ":")).encode()
        with self._lock:
            self._scene = data
            self._last_ns = max(self._last_ns, t_ns)
        self._publish_scene()

    def _publish_scene(self) -> None:
        with self._lock:
            data, t_ns, ch = self._scene, self._last_ns, self._channels.get(LIVE_TOPICS["scene"])
            if self._closed or data is None or ch is None:
                return
        if ch.has_sinks():
            self._send(ch, data, t_ns)

    def _on_subscribe(self, topic: str) -> None:
        """A client subscribed to ``topic`` (the SDK's thread): latch the track to it."""
        if topic == LIVE_TOPICS["scene"]:
            self._publish_scene()

    # -- life cycle ----------------------------------------------------------------------
    def close(self) -> None:
        """Stop the server (clients are disconnected); idempotent. Later records are dropped."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._server.stop()
        finally:
            for ch in self._channels.values():
                ch.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _listener(live: FoxgloveLive, sdk: Any) -> Any:
    """The SDK's server callbacks: a new subscriber to ``/track`` gets the scene at once. A
    subclass of the SDK's ``ServerListener``, whose other callbacks do nothing."""

    class Listener(sdk.websocket.ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            try:
                live._on_subscribe(str(channel.topic))
            except Exception:  # never raise into the server's thread
                _log.exception("Foxglove stream: on_subscribe failed")

    return Listener()


def _point(xy: np.ndarray, z: float = 0.0) -> dict[str, float]:
    return {"x": round(float(xy[0]), 5), "y": round(float(xy[1]), 5), "z": z}


def _line(kind: int, points: list[dict[str, float]], thickness: float,
          color: dict[str, float]) -> dict[str, Any]:
    return {"type": kind, "pose": _IDENTITY, "thickness": thickness, "scale_invariant": False,
            "points": points, "color": color, "colors": [], "indices": []}


def _entity(entity_id: str, frame_id: str, t_ns: int, **primitives: list[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "timestamp": _stamp(t_ns), "frame_id": frame_id, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_id != "map", "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = primitives.get(kind, [])
    return out


def track_stations(track: Track) -> np.ndarray:
    """Stations (m) along the road centre line where a line strip needs a point: each piece's
    start, every 5 degrees on arcs, and the end (S,)."""
    out: list[np.ndarray] = []
    for s0, length, k in zip(track.s0, track.L, track.k, strict=True):
        n = 1 if k == 0.0 else max(1, math.ceil(abs(k) * length / _ARC_STEP))
        out.append(np.linspace(s0, s0 + length, n + 1)[:-1])
    out.append(np.array([track.length]))
    return np.concatenate(out)


def scene_update(track: Track, t_ns: int) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` of a track (frame ``map``) and the robot's body (frame
    ``base_link``): the road surface, the two white lines and the yellow dashes."""
    g = track.geometry
    s = track_stations(track)
    inner = 0.5 * g.yellow_width + g.lane_width
    road_xy, _ = track.centre_point(s, 0.0)
    lines = [_line(0, [_point(p, -0.002) for p in road_xy], 2.0 * g.half_road, _ROAD)]
    for e in (-(inner + 0.5 * g.white_width), inner + 0.5 * g.white_width):
        xy, _ = track.centre_point(s, e)
        lines.append(_line(0, [_point(p) for p in xy], g.white_width, _WHITE))
    starts = np.arange(0.0, track.length, g.dash_on + g.dash_off)
    ends = np.minimum(starts + g.dash_on, track.length)
    a, _ = track.centre_point(starts, 0.0)
    b, _ = track.centre_point(ends, 0.0)
    dashes = [_point(p) for pair in zip(a, b, strict=True) for p in pair]
    lines.append(_line(2, dashes, g.yellow_width, _YELLOW))
    body = {"pose": {"position": {"x": 0.03, "y": 0.0, "z": 0.05},
                     "orientation": _IDENTITY["orientation"]},
            "size": {"x": 0.18, "y": 0.12, "z": 0.1}, "color": _DUCKIE}
    heading = {"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.11},
                        "orientation": _IDENTITY["orientation"]},
               "shaft_length": 0.12, "shaft_diameter": 0.015, "head_length": 0.05,
               "head_diameter": 0.04, "color": {"r": 0.9, "g": 0.1, "b": 0.1, "a": 1.0}}
    return {"deletions": [], "entities": [
        _entity("track", "map", t_ns, lines=lines),
        _entity("robot", "base_link", t_ns, cubes=[body], arrows=[heading]),
    ]}
