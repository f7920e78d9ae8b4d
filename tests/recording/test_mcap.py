"""McapLog: files read back with the mcap library's own reader, checked field by field."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader

from fepilot.recording.mcap import TOPICS, McapLog, read_messages

_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,),
    "array": (list,), "object": (dict,), "null": (type(None),),
}


def _conforms(value: Any, schema: dict[str, Any]) -> bool:
    """A small JSON-schema check (type, properties, required, items, enum, bounds)."""
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else types
        ok = any(isinstance(value, _JSON_TYPES[n]) and not (
            n in ("number", "integer") and isinstance(value, bool)) for n in names)
        if not ok:
            return False
    if "enum" in schema and value not in schema["enum"]:
        return False
    if "minimum" in schema and value < schema["minimum"]:
        return False
    if "maximum" in schema and value > schema["maximum"]:
        return False
    if isinstance(value, dict):
        if any(k not in value for k in schema.get("required", [])):
            return False
        for key, sub in schema.get("properties", {}).items():
            if key in value and not _conforms(value[key], sub):
                return False
    if isinstance(value, list) and "items" in schema:
        return all(_conforms(v, schema["items"]) for v in value)
    return True


def _gradient(h: int = 120, w: int = 160) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    return np.stack([xx * 255 // w, yy * 255 // h, (xx + yy) * 255 // (w + h)], axis=-1).astype(
        np.uint8)


def _write_sample(path: Path, flush_interval_s: float = 1.0) -> dict[str, Any]:
    actions = np.array([[0.0, 0.0], [0.1, -1.0], [0.1, 1.0], [0.2, 0.0], [0.0, 1.0]])
    probs = np.array([0.1, 0.05, 0.15, 0.6, 0.1])
    img = _gradient()
    with McapLog(path, metadata={"preset": "straight"}, flush_interval_s=flush_interval_s) as log:
        log.attach(0.0, "config.toml", "dt = 0.2\n")
        for k in range(5):
            t = 10.0 + 0.2 * k
            log.lane_pose(t, 0.01 * k, -0.02 * k)
            log.preference(t, "F" if k < 3 else "L")
            log.command(t, 0.2, 0.1 * k, barrier=k == 4)
        log.lane_pose(11.5, float("nan"), 0.0)
        log.policy(11.0, actions, probs, chosen=(0.2, 0.0), barrier=False)
        log.image(11.25, img)
        log.log(11.3, "pose timeout", level="warning")
    return {"actions": actions, "probs": probs, "img": img}


def test_channels_schemas_and_contents_read_back_with_the_mcap_reader(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_sample(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # close() wrote the summary: the file is indexed
        assert summary.statistics is not None and summary.statistics.message_count == 20
        msgs = [(s, c, json.loads(m.data), m.log_time) for s, c, m in reader.iter_messages()]
    topics = {c.topic for _, c, _, _ in msgs}
    assert topics == {TOPICS[k] for k in ("lane_pose", "preference", "command", "policy",
                                          "policy_heatmap", "image", "log")}
    for schema, channel, data, _ in msgs:
        assert channel.message_encoding == "json"
        assert schema is not None and schema.encoding == "jsonschema"
        assert _conforms(data, json.loads(schema.data)), (schema.name, data)
    names = {c.topic: s.name for s, c, _, _ in msgs if s is not None}
    assert names[TOPICS["image"]] == "foxglove.CompressedImage"
    assert names[TOPICS["policy_heatmap"]] == "foxglove.CompressedImage"
    assert names[TOPICS["log"]] == "foxglove.Log"
    poses = [(d, t) for _, c, d, t in msgs if c.topic == TOPICS["lane_pose"]]
    assert [p["d"] for p, _ in poses] == [0.0, 0.01, 0.02, 0.03, 0.04, None]  # NaN -> null
    assert poses[1][1] == 10_200_000_000  # log time in ns
    cmds = [d for _, c, d, _ in msgs if c.topic == TOPICS["command"]]
    assert [c["barrier"] for c in cmds] == [False] * 4 + [True]
    prefs = [d["preference"] for _, c, d, _ in msgs if c.topic == TOPICS["preference"]]
    assert prefs == ["F", "F", "F", "L", "L"]


def test_metadata_and_attachment(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_sample(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: a.data for a in reader.iter_attachments()}
    assert meta["fepilot"] == {"preset": "straight"}
    assert atts["config.toml"] == b"dt = 0.2\n"


def test_camera_frame_is_a_jpeg_of_the_image(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sample = _write_sample(path)
    (img_msg,) = [m for m in read_messages(path) if m.topic == TOPICS["image"]]
    assert img_msg.data["format"] == "jpeg"
    assert img_msg.data["timestamp"] == {"sec": 11, "nsec": 250_000_000}
    raw = base64.b64decode(img_msg.data["data"])
    assert raw[:3] == b"\xff\xd8\xff"  # JPEG start-of-image marker
    decoded = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == sample["img"].shape
    assert np.abs(decoded.astype(int) - sample["img"].astype(int)).mean() < 3.0


def test_policy_message_and_heatmap(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sample = _write_sample(path)
    msgs = list(read_messages(path))
    (pol,) = [m.data for m in msgs if m.topic == TOPICS["policy"]]
    assert np.allclose(pol["v"], sample["actions"][:, 0])
    assert np.allclose(pol["omega"], sample["actions"][:, 1])
    assert np.allclose(pol["prob"], sample["probs"])
    assert (pol["chosen_v"], pol["chosen_omega"]) == (0.2, 0.0)
    (heat,) = [m.data for m in msgs if m.topic == TOPICS["policy_heatmap"]]
    assert heat["format"] == "png"
    png = cv2.imdecode(np.frombuffer(base64.b64decode(heat["data"]), np.uint8), cv2.IMREAD_COLOR)
    # v in {0, 0.1, 0.2} -> 3 columns; omega in {-1, 0, 1} -> 3 rows (omega = 1 on top).
    cell = png.shape[0] // 3
    assert png.shape[:2] == (3 * cell, 3 * cell)
    centers = png[cell // 2::cell, cell // 2::cell].astype(int)  # (3, 3, 3) BGR
    brightness = centers.sum(axis=-1)
    # The most probable action (v=0.2, omega=0) is the brightest cell (row 1, column 2).
    assert np.unravel_index(np.argmax(brightness), brightness.shape) == (1, 2)
    # Infeasible grid points (v=0 / omega=-1, v=0.2 / omega=+-1) are grey.
    for r, c in [(2, 0), (0, 2), (2, 2)]:
        assert tuple(centers[r, c]) == (96, 96, 96)


def test_crashed_run_leaves_a_readable_file(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    script = textwrap.dedent(f"""
        import os
        from fepilot.recording.mcap import McapLog
        log = McapLog({str(path)!r}, flush_interval_s=0.0)
        for k in range(20):
            log.lane_pose(0.2 * k, 0.001 * k, 0.0)
            log.command(0.2 * k, 0.2, 0.0)
        os._exit(1)  # dies without close(): no summary, no footer
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode == 1, proc.stderr.decode()
    msgs = list(read_messages(path))
    assert len(msgs) == 40
    assert [m.data["d"] for m in msgs if m.topic == TOPICS["lane_pose"]][-1] == pytest.approx(
        0.019)
    # mcap's own streaming reader reads it too, up to the missing footer.
    with open(path, "rb") as f:
        got = []
        try:
            for _, channel, _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                got.append(channel.topic)
        except Exception as exc:  # the truncated end is the only error allowed
            assert "EndOfFile" in type(exc).__name__
    assert len(got) == 40


def test_truncated_tail_is_ignored(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_sample(path, flush_interval_s=0.0)  # one chunk per message
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    full = list(read_messages(path))
    cut.write_bytes(data[: len(data) // 2])
    part = list(read_messages(cut))
    assert 0 < len(part) < len(full)
    assert [m.data for m in part] == [m.data for m in full[: len(part)]]


def test_bad_input_is_refused(tmp_path: Path) -> None:
    log = McapLog(tmp_path / "x.mcap")
    with pytest.raises(ValueError, match="log time"):
        log.command(-1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="log time"):
        log.command(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError, match="image"):
        log.image(0.0, np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError, match="actions"):
        log.policy(0.0, np.zeros((3, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="preference"):
        log.preference(0.0, "sideways")
    with pytest.raises(ValueError, match="level"):
        log.log(0.0, "x", level="loud")
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        log.command(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="compression"):
        McapLog(tmp_path / "y.mcap", compression="gzip")
