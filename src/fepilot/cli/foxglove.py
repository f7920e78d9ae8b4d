"""``--foxglove [HOST:]PORT``: the live Foxglove stream option shared by serve, experiment, ros."""

from __future__ import annotations

import argparse
import sys


def add_foxglove_argument(p: argparse.ArgumentParser, what: str) -> None:
    """Add ``--foxglove [HOST:]PORT`` to a sub-command that streams ``what``."""
    p.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                   help=f"stream {what} live to Foxglove: a Foxglove WebSocket server on PORT "
                   "(8765 is Foxglove's usual one; 0: any free port), on 127.0.0.1 unless HOST "
                   "is given; open ws://HOST:PORT in Foxglove with docs/foxglove-layout.json")


def parse_address(text: str) -> tuple[str, int]:
    """``"PORT"``, ``"HOST:PORT"``, ``"[v6]:PORT"`` or ``"HOST"`` as (host, port): loopback and
    Foxglove's usual port by default, port 0 for any free one."""
    from fepilot.link.client import parse_host_port
    from fepilot.recording.foxglove import DEFAULT_HOST, DEFAULT_PORT

    return parse_host_port(text, DEFAULT_PORT, default_host=DEFAULT_HOST, any_port=True)


def foxglove_address(text: str, command: str) -> tuple[str, int]:
    """The (host, port) of ``--foxglove``; warns on stderr when it is reachable from the
    network, and checks that the foxglove-sdk package is there.

    Raises
    ------
    ValueError
        On a malformed address or without the foxglove-sdk package.
    """
    from fepilot.live.config import is_loopback
    from fepilot.recording.foxglove import SDK_REQUIREMENT

    host, port = parse_address(text)
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise ValueError(f"--foxglove needs the foxglove-sdk package: pip install "
                         f"'{SDK_REQUIREMENT}'") from None
    if not is_loopback(host):
        print(f"fepilot {command}: warning: the Foxglove server on {host}:{port} is reachable "
              "from the network; it has no authentication: anyone who can connect sees the "
              "camera and the robot's state", file=sys.stderr, flush=True)
    return host, port
