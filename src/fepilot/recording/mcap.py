"""MCAP run logs that Foxglove displays: lane pose, preference, command, policy, camera.

Every channel is JSON-encoded with a JSON schema, so the file opens in Foxglove (and any MCAP
tool) without our code. Plain values (lane pose, command, preference, the policy over the action
grid) use our own small schemas, plottable in Foxglove's Plot panel (e.g. ``/lane_pose.d``,
``/policy.prob[:]``); images use Foxglove's ``foxglove.CompressedImage`` (JPEG camera frames, a PNG
heat map of the policy over the (v, omega) grid) and events use ``foxglove.Log``.

The records themselves (:class:`JsonRecorder`: message building, validation, the heat map) are
shared with the live Foxglove stream (:class:`fepilot.recording.foxglove.FoxgloveLive`), which
publishes the same topics with the same schemas (:data:`TOPICS`, :data:`SCHEMAS`).

Flush-safety: the writer closes its current chunk and flushes the file at most every
``flush_interval_s`` seconds (0: after every message), so a process that dies loses at most that
much; :func:`read_messages` reads such an unfinished file (no summary section) up to its last
complete record. :meth:`McapLog.close` writes the summary and index, which makes the file
seekable for Foxglove.
"""

from __future__ import annotations

import base64
import json
import math
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from numpy.typing import ArrayLike

__all__ = ["SCHEMAS", "TOPICS", "JsonRecorder", "McapLog", "McapMessage", "read_messages"]

#: Topic of each channel that :class:`McapLog` writes.
TOPICS: dict[str, str] = {
    "lane_pose": "/lane_pose",
    "command": "/command",
    "preference": "/preference",
    "policy": "/policy",
    "policy_heatmap": "/policy/heatmap",
    "image": "/camera/image",
    "log": "/log",
    "env_model": "/env_model",
    "operators": "/operators",
}

_NUMBER: dict[str, Any] = {"type": ["number", "null"]}
_TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}


def _object(title: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props),
    }


#: JSON schema of each message type, by schema name (what each channel declares).
SCHEMAS: dict[str, dict[str, Any]] = {
    "fepilot.LanePose": _object(
        "fepilot.LanePose",
        "Lane pose (d, phi): lateral offset (m, left positive) and heading error (rad)",
        {"t": {"type": "number"}, "d": _NUMBER, "phi": _NUMBER},
    ),
    "fepilot.Command": _object(
        "fepilot.Command",
        "The command sent to the robot: linear (m/s) and angular (rad/s) velocity",
        {"t": {"type": "number"}, "v": _NUMBER, "omega": _NUMBER,
         "barrier": {"type": ["boolean", "null"]}},
    ),
    "fepilot.Preference": _object(
        "fepilot.Preference",
        "The human preference in force (F, L, R, S or none)",
        {"t": {"type": "number"}, "preference": {"type": "string"}, "label": {"type": "string"}},
    ),
    "fepilot.Policy": _object(
        "fepilot.Policy",
        "The integrated policy pi*(u|x) over the feasible action grid (M actions)",
        {
            "t": {"type": "number"},
            "v": {"type": "array", "items": {"type": "number"}},
            "omega": {"type": "array", "items": {"type": "number"}},
            "prob": {"type": "array", "items": {"type": "number"}},
            "chosen_v": _NUMBER,
            "chosen_omega": _NUMBER,
            "barrier": {"type": ["boolean", "null"]},
        },
    ),
    "fepilot.EnvModel": _object(
        "fepilot.EnvModel",
        "The environment model p(x'|x,u): its predicted next lane pose for the command sent "
        "and its current parameters theta",
        {"t": {"type": "number"}, "pred_d": _NUMBER, "pred_phi": _NUMBER,
         "theta": {"type": "object", "additionalProperties": {"type": "number"}}},
    ),
    "fepilot.Operators": _object(
        "fepilot.Operators",
        "The operators present, their preference and trust (sigma_v, sigma_omega, pooling "
        "weight), and who vetoed with a Stop",
        {"t": {"type": "number"},
         "operators": {"type": "array", "items": {"type": "object"}},
         "veto": {"type": "array", "items": {"type": "string"}}},
    ),
    "foxglove.CompressedImage": _object(
        "foxglove.CompressedImage",
        "A compressed image",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        },
    ),
    "foxglove.Log": _object(
        "foxglove.Log",
        "A log message",
        {
            "timestamp": _TIME,
            "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    ),
}

_LOG_LEVELS: dict[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _num(x: float) -> float | None:
    """A JSON-safe number: non-finite values become null (JSON has no NaN)."""
    f = float(x)
    return f if math.isfinite(f) else None


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


class JsonRecorder:
    """The records of a run as JSON messages on the :data:`TOPICS` channels.

    Every method builds its message (validated, non-finite numbers as null) and hands it to
    :meth:`_write`, which a subclass implements: :class:`McapLog` writes a file,
    :class:`fepilot.recording.foxglove.FoxgloveLive` streams it to Foxglove. ``jpeg_quality``
    (1..100) is the JPEG quality of :meth:`image`.
    """

    jpeg_quality: int = 85

    def _write(self, topic: str, schema: str, t: float, payload: Mapping[str, Any]) -> None:
        """Deliver one message on ``topic`` (schema name ``schema``) at time ``t`` (s)."""
        raise NotImplementedError

    def _wants(self, topic: str) -> bool:
        """Whether a message on ``topic`` would go anywhere (images are encoded only then)."""
        return True

    def _time_ns(self, t: float) -> int:
        """A log time (s, finite, >= 0) in integer nanoseconds."""
        t = float(t)
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"log time must be finite and >= 0 s, got {t!r}")
        return round(t * 1e9)

    # -- records -------------------------------------------------------------------------
    def lane_pose(
        self, t: float, d: float, phi: float, *, topic: str = TOPICS["lane_pose"]
    ) -> None:
        """Log a lane pose; non-finite values are stored as null.

        ``topic`` lets a simulator log its ground truth next to the estimate
        (e.g. ``"/lane_pose/truth"``).
        """
        self._write(topic, "fepilot.LanePose", t, {"t": float(t), "d": _num(d), "phi": _num(phi)})

    def command(self, t: float, v: float, omega: float, *, barrier: bool | None = None) -> None:
        """Log the command (v, omega) sent to the robot and, if known, the barrier flag."""
        payload = {"t": float(t), "v": _num(v), "omega": _num(omega),
                   "barrier": None if barrier is None else bool(barrier)}
        self._write(TOPICS["command"], "fepilot.Command", t, payload)

    def env_model(self, t: float, pred: tuple[float, float],
                  theta: Mapping[str, float]) -> None:
        """Log the environment model's one-step prediction (d', phi') for the command sent and
        its parameters ``theta_*``."""
        payload = {"t": float(t), "pred_d": _num(pred[0]), "pred_phi": _num(pred[1]),
                   "theta": {k: _num(v) for k, v in theta.items()}}
        self._write(TOPICS["env_model"], "fepilot.EnvModel", t, payload)

    def operators(self, t: float, operators: Sequence[Mapping[str, Any]],
                  veto: Sequence[str] = ()) -> None:
        """Log the operators present (``OperatorState.to_dict`` each) and the Stop veto."""
        ops = [{k: (_num(v) if isinstance(v, float) else v) for k, v in o.items()}
               for o in operators]
        self._write(TOPICS["operators"], "fepilot.Operators", t,
                    {"t": float(t), "operators": ops, "veto": [str(n) for n in veto]})

    def preference(self, t: float, pref: object) -> None:
        """Log the preference in force (a ``Preference`` or its wire symbol)."""
        from fepilot.rover.preferences import Preference

        p = Preference.parse(pref)
        payload = {"t": float(t), "preference": p.value, "label": p.label}
        self._write(TOPICS["preference"], "fepilot.Preference", t, payload)

    def policy(
        self,
        t: float,
        actions: ArrayLike,
        probs: ArrayLike,
        *,
        chosen: tuple[float, float] | None = None,
        barrier: bool | None = None,
        heatmap: bool = True,
    ) -> None:
        """Log the policy over the action grid: ``actions`` (M, 2) as (v, omega), ``probs`` (M,).

        With ``heatmap`` a PNG image of the policy over the (v, omega) grid goes to
        ``/policy/heatmap`` (columns: v increasing; rows: omega decreasing, so Left is up;
        infeasible cells grey; brightest cell = most probable).
        """
        a = np.asarray(actions, dtype=np.float64)
        p = np.asarray(probs, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or p.shape != (a.shape[0],):
            raise ValueError(f"actions must be (M, 2) and probs (M,), got {a.shape} and {p.shape}")
        payload = {
            "t": float(t),
            "v": [_num(x) for x in a[:, 0]],
            "omega": [_num(x) for x in a[:, 1]],
            "prob": [_num(x) for x in p],
            "chosen_v": None if chosen is None else _num(chosen[0]),
            "chosen_omega": None if chosen is None else _num(chosen[1]),
            "barrier": None if barrier is None else bool(barrier),
        }
        self._write(TOPICS["policy"], "fepilot.Policy", t, payload)
        if (heatmap and a.shape[0] > 0 and np.all(np.isfinite(a))
                and self._wants(TOPICS["policy_heatmap"])):
            png = _policy_png(a, p)
            self._image_bytes(t, png, "png", TOPICS["policy_heatmap"], "policy")

    def image(
        self,
        t: float,
        bgr: ArrayLike,
        *,
        topic: str = TOPICS["image"],
        frame_id: str = "camera",
    ) -> None:
        """Log a camera frame, (H, W, 3) BGR or (H, W) grey uint8, as a JPEG CompressedImage."""
        img = np.asarray(bgr)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise ValueError(f"image must be uint8 (H, W, 3) BGR or (H, W), got {img.dtype} "
                             f"{img.shape}")
        if not self._wants(topic):
            return
        import cv2  # lazily: a log without images needs no OpenCV

        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV fails only on empty images
            raise ValueError("JPEG encoding failed")
        self._image_bytes(t, buf.tobytes(), "jpeg", topic, frame_id)

    def jpeg(
        self, t: float, data: bytes, *, topic: str = TOPICS["image"], frame_id: str = "camera"
    ) -> None:
        """Log an already JPEG-encoded camera frame as a CompressedImage (no re-encoding)."""
        if not data.startswith(b"\xff\xd8"):
            raise ValueError("not JPEG data (missing the SOI marker)")
        self._image_bytes(t, data, "jpeg", topic, frame_id)

    def control_step(
        self,
        t: float,
        *,
        d: float,
        phi: float,
        preference: object,
        actions: ArrayLike,
        probs: ArrayLike,
        v: float,
        omega: float,
        barrier: bool,
        truth: tuple[float, float] | None = None,
        jpeg: bytes | None = None,
    ) -> None:
        """Log one control step: lane pose (and ground truth), preference, policy, command and
        (optionally) the camera frame the step saw."""
        self.lane_pose(t, d, phi)
        if truth is not None:
            self.lane_pose(t, truth[0], truth[1], topic="/lane_pose/truth")
        self.preference(t, preference)
        self.policy(t, actions, probs, chosen=(v, omega), barrier=barrier)
        self.command(t, v, omega, barrier=barrier)
        if jpeg is not None:
            self.jpeg(t, jpeg)

    def _image_bytes(self, t: float, data: bytes, fmt: str, topic: str, frame_id: str) -> None:
        if not self._wants(topic):
            return
        payload = {
            "timestamp": _stamp(self._time_ns(t)),
            "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"),
            "format": fmt,
        }
        self._write(topic, "foxglove.CompressedImage", t, payload)

    def log(self, t: float, message: str, *, level: str = "info", name: str = "fepilot") -> None:
        """Log an event (e.g. a safety stop) as a ``foxglove.Log`` message."""
        if level not in _LOG_LEVELS:
            raise ValueError(f"unknown log level {level!r}: expected one of {list(_LOG_LEVELS)}")
        payload = {"timestamp": _stamp(self._time_ns(t)), "level": _LOG_LEVELS[level],
                   "message": str(message), "name": name, "file": "", "line": 0}
        self._write(TOPICS["log"], "foxglove.Log", t, payload)


class McapLog(JsonRecorder):
    """An MCAP file of one run, written as the run goes.

    Parameters
    ----------
    path
        Output file; its parent directory is created.
    flush_interval_s
        Longest time (s) between flushes to disk; 0 flushes after every message.
    jpeg_quality
        JPEG quality (1..100) of camera frames.
    compression
        Chunk compression: ``"zstd"``, ``"lz4"`` or ``"none"``.
    metadata
        Optional string key/values stored as the file's ``fepilot`` metadata record.

    Notes
    -----
    Times ``t`` are seconds (>= 0) on the run's own clock (simulated time, or wall time since
    the epoch on a robot); they become the messages' log and publish times. The methods are
    thread-safe.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        flush_interval_s: float = 1.0,
        jpeg_quality: int = 85,
        compression: str = "zstd",
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        if not (math.isfinite(flush_interval_s) and flush_interval_s >= 0):
            raise ValueError(f"flush_interval_s must be >= 0, got {flush_interval_s!r}")
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality!r}")
        if compression not in _COMPRESSIONS:
            raise ValueError(
                f"unknown compression {compression!r}: expected one of {sorted(_COMPRESSIONS)}"
            )
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_interval_s = float(flush_interval_s)
        self.jpeg_quality = int(jpeg_quality)
        self._lock = threading.Lock()
        self._file: IO[bytes] = open(self.path, "wb")
        self._writer = Writer(self._file, compression=_COMPRESSIONS[compression])
        self._writer.start(profile="", library="fepilot")
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._closed = False
        self._last_flush = time.monotonic()
        self.messages_written = 0
        if metadata:
            self._writer.add_metadata("fepilot", {str(k): str(v) for k, v in metadata.items()})
        self._writer.flush()  # the header is on disk from the start

    # -- channels ------------------------------------------------------------------------
    def _channel(self, topic: str, schema: str) -> int:
        key = f"{topic}\0{schema}"
        cid = self._channels.get(key)
        if cid is None:
            sid = self._schema_ids.get(schema)
            if sid is None:
                data = json.dumps(SCHEMAS[schema]).encode()
                sid = self._writer.register_schema(schema, SchemaEncoding.JSONSchema, data)
                self._schema_ids[schema] = sid
            cid = self._writer.register_channel(topic, MessageEncoding.JSON, sid)
            self._channels[key] = cid
        return cid

    def _write(self, topic: str, schema: str, t: float, payload: Mapping[str, Any]) -> None:
        t_ns = self._time_ns(t)
        data = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                raise ValueError(f"McapLog {self.path} is closed")
            cid = self._channel(topic, schema)
            self._writer.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns)
            self.messages_written += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_interval_s:
                self._writer.flush()
                self._last_flush = now

    def attach(
        self, t: float, name: str, data: bytes | str, media_type: str = "text/plain"
    ) -> None:
        """Attach a file (e.g. the run's ``config.toml``) to the recording."""
        raw = data.encode() if isinstance(data, str) else bytes(data)
        t_ns = self._time_ns(t)
        with self._lock:
            if self._closed:
                raise ValueError(f"McapLog {self.path} is closed")
            self._writer.add_attachment(t_ns, t_ns, name, media_type, raw)
            self._writer.flush()
            self._last_flush = time.monotonic()

    # -- life cycle ----------------------------------------------------------------------
    def flush(self) -> None:
        """Write everything buffered so far to disk."""
        with self._lock:
            if not self._closed:
                self._writer.flush()
                self._last_flush = time.monotonic()

    def close(self) -> None:
        """Finish the file (summary and index) and close it; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def __enter__(self) -> McapLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _policy_png(actions: np.ndarray, probs: np.ndarray, cell_px: int = 12) -> bytes:
    """A PNG heat map of probs over the (v, omega) grid spanned by ``actions`` (M, 2)."""
    import cv2

    v_vals, iv = np.unique(np.round(actions[:, 0], 9), return_inverse=True)
    w_vals, iw = np.unique(np.round(actions[:, 1], 9), return_inverse=True)
    grid = np.full((w_vals.size, v_vals.size), -1.0)
    p = np.where(np.isfinite(probs), probs, 0.0)
    peak = float(p.max()) if p.size and p.max() > 0 else 1.0
    grid[w_vals.size - 1 - iw, iv] = p / peak  # row 0 = largest omega (Left up)
    gray = np.clip(grid * 255.0, 0, 255).astype(np.uint8)
    color = cv2.applyColorMap(gray, cv2.COLORMAP_VIRIDIS)
    color[grid < 0] = (96, 96, 96)
    big = np.repeat(np.repeat(color, cell_px, axis=0), cell_px, axis=1)
    ok, buf = cv2.imencode(".png", big)
    if not ok:  # pragma: no cover
        raise ValueError("PNG encoding failed")
    return bytes(buf.tobytes())


@dataclass(frozen=True)
class McapMessage:
    """One decoded message of an MCAP file written by :class:`McapLog`."""

    topic: str
    schema: str
    log_time_ns: int
    data: dict[str, Any]


def read_messages(path: str | Path) -> Iterator[McapMessage]:
    """Yield the JSON messages of an MCAP file in file order.

    Reads the file sequentially, so an unfinished file (a crashed run without summary) yields
    every message up to its last complete record instead of failing.
    """
    with open(path, "rb") as f:
        reader = NonSeekingReader(f)
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError):  # truncated tail of a crashed run
                return
            yield McapMessage(
                topic=channel.topic,
                schema=schema.name if schema is not None else "",
                log_time_ns=message.log_time,
                data=json.loads(message.data),
            )
