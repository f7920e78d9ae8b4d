"""The live system streams to Foxglove what it records in MCAP; ``serve`` and ``experiment``
with ``--foxglove`` end to end, as separate processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fepilot.recording.mcap import read_messages
from tests.recording.foxglove_client import FoxgloveClient
from tests.support import wait_until

pytestmark = pytest.mark.timeout(120)

SAME = ("/lane_pose", "/lane_pose/truth", "/command", "/preference", "/policy",
        "/camera/image")


def test_the_stream_carries_the_mcap_records_and_the_world(make_system, tmp_path):
    path = tmp_path / "live.mcap"
    system = make_system(mcap=path, foxglove_port=0)
    assert system.foxglove is not None and system.foxglove.port > 0
    assert wait_until(lambda: system.frames.latest() is not None)
    with FoxgloveClient(system.foxglove.url) as client:
        client.subscribe(*SAME, "/tf", "/track")
        assert wait_until(lambda: all(system.foxglove.subscribed(t)
                                      for t in (*SAME, "/tf", "/track")))
        assert wait_until(lambda: len(client.on("/track")) == 1)  # latched on subscribing
        system.submit("F", "test")
        poses = []
        for _ in range(5):
            poses.append(system.vehicle.pose)
            system.step_once()
        assert wait_until(lambda: len(client.on("/command")) == 5
                          and len(client.on("/camera/image")) == 5 and len(client.on("/tf")) == 5)
        system.stop()
        assert system.foxglove.closed
    recorded: dict[str, list[dict]] = {}
    for m in read_messages(path):
        recorded.setdefault(m.topic, []).append(m.data)
    for topic in SAME:  # the same messages as the file, message for message
        streamed = [m.data for m in client.on(topic)]
        assert streamed == recorded[topic][:len(streamed)], topic
        assert len(streamed) >= 1
    assert len(recorded["/command"]) == 6  # the file also has the final (0, 0)
    xy = [(m.data["transforms"][0]["translation"]["x"], m.data["transforms"][0]["translation"]["y"])
          for m in client.on("/tf")]
    np.testing.assert_allclose(xy, [p[:2] for p in poses])
    entities = {e["id"] for e in client.on("/track")[0].data["entities"]}
    assert entities == {"track", "robot"}


def _run(args: list[str], timeout: float = 90) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "fepilot", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _rest(proc: subprocess.Popen[str], timeout: float = 60) -> tuple[str, str]:
    """The rest of the output once the process ended (read through the same buffered files
    as :func:`_url`, which ``communicate`` would bypass)."""
    assert proc.stdout is not None and proc.stderr is not None
    proc.wait(timeout)
    return proc.stdout.read(), proc.stderr.read()


def _url(proc: subprocess.Popen[str], marker: str) -> tuple[str, list[str]]:
    """Read stdout up to the line with ``marker`` and return the ws:// URL on it."""
    assert proc.stdout is not None
    lines: list[str] = []
    for line in proc.stdout:
        lines.append(line)
        if marker in line:
            url = next(w for w in line.split() if w.startswith("ws://"))
            return url, lines
    raise AssertionError(f"no {marker!r} line in {lines}")


@pytest.mark.slow
def test_serve_foxglove_streams_and_exits_cleanly(tmp_path: Path) -> None:
    proc = _run(["serve", "--foxglove", "127.0.0.1:0", "--duration", "3", "--no-console",
                 "--link-port", "0", "--out", str(tmp_path / "run")])
    try:
        url, _ = _url(proc, "Foxglove")
        assert url.startswith("ws://127.0.0.1:") and not url.endswith(":0")
        with FoxgloveClient(url) as client:
            client.subscribe("/command", "/tf", "/track", "/lane_pose")
            assert wait_until(lambda: len(client.on("/command")) >= 2
                              and len(client.on("/tf")) >= 2, timeout=10)
            assert len(client.on("/track")) == 1
        stdout, stderr = _rest(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "stopped (duration reached)" in stdout


@pytest.mark.slow
def test_experiment_foxglove_paces_and_streams(tmp_path: Path) -> None:
    proc = _run(["experiment", "lap", "--duration", "2", "--foxglove", "127.0.0.1:0",
                 "--realtime", "2", "--runs", "2", "--figures", "none", "--quiet",
                 "--out", str(tmp_path / "lap")])
    try:
        url, lines = _url(proc, "Foxglove server")
        with FoxgloveClient(url) as client:
            client.subscribe("/command", "/log")
            assert wait_until(lambda: len(client.on("/command")) >= 15, timeout=30)
            stamps = [m.timestamp_ns for m in client.on("/command")]
        stdout, stderr = _rest(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    text = "".join(lines) + stdout
    assert "simulated time at 2 x wall time" in text and "2 runs one after the other" in text
    assert stamps == sorted(stamps)  # the second run continues after the first
    assert any("run 2 of 2" in m.data["message"] for m in client.on("/log"))


def test_experiment_foxglove_implies_realtime_and_fits_only_runs(capsys, tmp_path):
    from fepilot.cli import main

    assert main(["experiment", "adapt", "--foxglove", "0"]) == 2
    assert "apply to the straight and lap" in capsys.readouterr().err
    assert main(["experiment", "lap", "--realtime", "-1", "--out", str(tmp_path)]) == 2
    assert "--realtime must be a positive factor" in capsys.readouterr().err
    assert main(["experiment", "lap", "--duration", "0.6", "--foxglove", "127.0.0.1:0",
                 "--figures", "none", "--quiet", "--out", str(tmp_path / "lap")]) == 0
    assert "implied by --foxglove" in capsys.readouterr().out
