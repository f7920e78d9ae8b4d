"""Finding ROS 1's Python client (rospy) without making it a dependency of fepilot.

Debian's ``python3-rospy`` (and ROS Noetic's) is pure Python under a system ``dist-packages``
directory that a virtual environment does not see. :func:`import_rospy` imports rospy as is when
it is importable, and otherwise appends the known system locations to ``sys.path`` (at the end,
so that the environment's own packages keep priority) and retries.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["ROS_PYTHON_PATHS", "RosUnavailableError", "import_ros_module", "import_rospy",
           "ros_available"]

#: System locations of ROS 1's Python packages, tried in order.
ROS_PYTHON_PATHS: tuple[str, ...] = (
    "/usr/lib/python3/dist-packages",  # Debian / Ubuntu packages (python3-rospy, ...)
    "/opt/ros/noetic/lib/python3/dist-packages",  # ROS Noetic from packages.ros.org
)

_INSTALL_HINT = (
    "ROS 1 is not available: install Debian's packages "
    "(apt-get install python3-rospy python3-genpy python3-genmsg python3-std-msgs "
    "python3-roslaunch) or source a ROS Noetic setup.bash before running fepilot's ROS node"
)


class RosUnavailableError(RuntimeError):
    """Raised when rospy (or genpy/genmsg) cannot be imported."""


def import_ros_module(name: str) -> ModuleType:
    """Import a ROS Python module (``rospy``, ``genpy``, ``std_msgs.msg``, ...).

    Raises
    ------
    RosUnavailableError
        If the module is neither importable nor found in :data:`ROS_PYTHON_PATHS`.
    """
    try:
        return importlib.import_module(name)
    except ImportError:
        pass
    added = False
    for path in ROS_PYTHON_PATHS:
        if Path(path).is_dir() and path not in sys.path:
            sys.path.append(path)
            added = True
    if added:
        importlib.invalidate_caches()
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise RosUnavailableError(f"{_INSTALL_HINT} (cannot import {name!r}: {exc})") from exc


def import_rospy() -> ModuleType:
    """Import and return ``rospy`` (see :func:`import_ros_module`)."""
    return import_ros_module("rospy")


def ros_available() -> bool:
    """Whether rospy, genpy, genmsg and std_msgs can be imported."""
    try:
        for name in ("rospy", "genpy", "genmsg", "std_msgs.msg"):
            import_ros_module(name)
    except RosUnavailableError:
        return False
    return True
