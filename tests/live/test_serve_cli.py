"""``fepilot serve`` end to end, as a separate process on free ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fepilot.recording.csvlog import COLUMNS, read_log
from tests.support import wait_until

pytestmark = pytest.mark.slow


def serve(out: Path, *extra: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "fepilot", "serve", "--out", str(out), "--link-port", "0",
           "--http-port", "0", *extra]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def test_serve_duration_writes_complete_logs(tmp_path):
    out = tmp_path / "run"
    proc = serve(out, "--duration", "3")
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "console         http://127.0.0.1:" in stdout
    assert str(out) in stdout
    log = read_log(out / "log.csv")
    assert len(log["step"]) == 16  # 3 s / 0.2 s control steps, then the halt row
    assert set(COLUMNS) <= set(log)
    assert np.all(np.isfinite(log["chosen_v"])) and np.all(np.isfinite(log["chosen_omega"]))
    assert log["chosen_v"][-1] == 0 and log["chosen_omega"][-1] == 0 and log["halt"][-1] == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 16 and metrics["experiment"] == "live"
    assert metrics["live"]["stop_reason"] == "duration reached"
    assert "d_mean" in metrics and "in_lane_fraction" in metrics


def test_sigterm_leaves_a_valid_log_and_a_final_zero_command(tmp_path):
    out = tmp_path / "run"
    proc = serve(out)
    try:
        log_file = out / "log.csv"
        assert wait_until(lambda: log_file.exists()
                          and len(log_file.read_text().splitlines()) >= 5, timeout=30)
        time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "stopped (SIGTERM)" in stdout
    lines = log_file.read_text().splitlines()
    width = len(lines[0].split(","))
    assert all(len(line.split(",")) == width for line in lines)  # no torn row
    log = read_log(log_file)
    assert log["halt"][-1] == 1 and log["chosen_v"][-1] == 0 and log["chosen_omega"][-1] == 0
    assert list(log["step"]) == list(range(len(log["step"])))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["live"]["stop_reason"] == "SIGTERM"
    assert metrics["live"]["final_command"] == [0.0, 0.0]


def test_serve_refuses_a_busy_port(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = serve(tmp_path / "run", "--duration", "1", "--http-port", str(port))
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "cannot bind the console" in stderr


def test_serve_mcap_without_a_file_records_beside_the_log(tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "run"
    proc = serve(out, "--duration", "1", "--mcap")
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    with (out / "run.mcap").open("rb") as f:
        commands = [m for _, c, m in make_reader(f).iter_messages() if c.topic == "/command"]
    assert len(commands) == len(read_log(out / "log.csv")["step"])
