"""Fixtures for tests against a real ROS master: roscore on a free port, a client node, our node.

Every process started here (roscore and its children, our node) is started in its own session
and ended by its process-group id at teardown.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from fepilot.ros.rosenv import import_ros_module, ros_available

REPO = Path(__file__).resolve().parents[2]


def _skip_reason() -> str | None:
    if not ros_available():
        return ("ROS is not installed (apt-get install python3-rospy python3-roslaunch "
                "python3-genpy python3-genmsg python3-std-msgs)")
    if shutil.which("roscore") is None:
        return "roscore is not installed (apt-get install python3-roslaunch)"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _end_group(proc: subprocess.Popen[Any], sig: int = signal.SIGINT, wait_s: float = 10.0) -> None:
    """End a process we started (and its children, in its own process group)."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            proc.wait(wait_s)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    try:  # children left behind (roscore's rosmaster and rosout) share the group id
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if proc.poll() is None:
        proc.wait(5)


@pytest.fixture(scope="session")
def ros_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """A running roscore on a free port; the environment for processes that use it."""
    reason = _skip_reason()
    if reason is not None:
        pytest.skip(reason)
    home = tmp_path_factory.mktemp("ros_home")
    port = _free_port()
    env = {
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
    }
    saved = {k: os.environ.get(k) for k in [*env, "ROS_HOSTNAME"]}
    os.environ.pop("ROS_HOSTNAME", None)
    os.environ.update(env)
    log = open(home / "roscore.log", "wb")
    proc = subprocess.Popen(["roscore", "-p", str(port)], stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=dict(os.environ),
                            start_new_session=True)
    try:
        rosgraph = import_ros_module("rosgraph")
        deadline = time.monotonic() + 30.0
        while not rosgraph.is_master_online(env["ROS_MASTER_URI"]):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("roscore did not start: "
                                   + (home / "roscore.log").read_text(errors="replace")[-2000:])
            time.sleep(0.2)
        yield dict(os.environ)
    finally:
        _end_group(proc)
        log.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="session")
def rospy_client(ros_env: dict[str, str]) -> Iterator[Any]:
    """rospy, initialised once as the test's own node (rospy allows one node per process)."""
    rospy = import_ros_module("rospy")
    rospy.init_node("fepilot_test_client", anonymous=True, disable_signals=True)
    yield rospy
    rospy.signal_shutdown("tests done")


class NodeProcess:
    """``fepilot ros`` running as a subprocess; its stdout lines arrive on a queue."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.output: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fepilot", "ros", *args], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, cwd=REPO, text=True,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)

    def wait_for(self, text: str, timeout: float = 60.0) -> str:
        """The first output line containing ``text`` (fails on exit or timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.output):
                if text in line:
                    return line
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f"node never printed {text!r}; output:\n{''.join(self.output)}")

    def interrupt(self) -> None:
        """SIGINT to the node, as Ctrl-C would send."""
        os.killpg(self.proc.pid, signal.SIGINT)

    def close(self) -> None:
        _end_group(self.proc)
        self._reader.join(5)


@pytest.fixture
def start_node(ros_env: dict[str, str]) -> Iterator[Any]:
    """A factory: ``start_node(*args, env={...})`` runs ``fepilot ros --robot testbot *args``
    (``env``: extra environment variables)."""
    nodes: list[NodeProcess] = []
    base = dict(ros_env)
    base.pop("PYTHONPATH", None)  # our code must find rospy on its own

    def _start(*args: str, env: dict[str, str] | None = None) -> NodeProcess:
        node = NodeProcess(["--robot", "testbot", *args], {**base, **(env or {})})
        nodes.append(node)
        node.wait_for("ready")
        return node

    yield _start
    for node in nodes:
        node.close()
