"""``fepilot keyboard``: drive the robot's link from a plain terminal."""

from __future__ import annotations

import argparse
import os
import select
import sys
import time
from typing import Any

_HELP = ("arrows/WASD: Up/W Forward, Left/A Left, Right/D Right, Down/S/Space Stop, "
         "N agent (no preference), Q quit")


def register(subparsers: Any) -> None:
    """Add the ``keyboard`` sub-command."""
    p = subparsers.add_parser(
        "keyboard",
        help="drive the robot from the keyboard (arrows or WASD, space = Stop)",
        description="Drive the robot's operator link from a terminal. " + _HELP,
    )
    p.add_argument("--robot", required=True, metavar="HOST:PORT", help="the robot's link server")
    p.add_argument("--protocol", choices=("json", "byte"), default="json")
    p.add_argument("--token", default=None, help="shared secret (JSON protocol)")
    p.add_argument("--keepalive", type=float, default=0.25,
                   help="re-send period in s (the robot stops after 1 s of silence)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``fepilot keyboard``."""
    from fepilot.human.keyboard import KeyDecoder
    from fepilot.link.client import LinkClient, parse_host_port
    from fepilot.rover.preferences import Preference

    host, port = parse_host_port(args.robot)
    fd = sys.stdin.fileno()
    saved = None
    if os.isatty(fd):
        import termios
        import tty

        saved = termios.tcgetattr(fd)
        tty.setcbreak(fd, termios.TCSANOW)  # keys typed early are kept, not flushed
    client = LinkClient(host, port, protocol=args.protocol, token=args.token,
                        keepalive_s=args.keepalive).start()
    out = sys.stdout
    out.write(f"[keyboard] driving {host}:{port} — {_HELP}\r\n")
    out.flush()
    decoder = KeyDecoder()
    shown = ""
    try:
        while True:
            ready, _, _ = select.select([fd], [], [], 0.1)
            keys = []
            if ready:
                data = os.read(fd, 64)
                if not data:
                    break  # end of input
                keys = decoder.feed(data)
            else:
                keys = decoder.flush()
            if any(k.quit for k in keys):
                break
            for k in keys:
                if k.preference is not None:
                    client.send(k.preference)
            state = "connected" if client.connected.is_set() else "connecting..."
            if client.role == "refused":
                state = "refused (another operator is driving)"
            line = f"[keyboard] {client.preference.label:8s} {state}"
            if line != shown:
                out.write("\r" + line + " " * 12 + "\r\n")
                out.flush()
                shown = line
            time.sleep(0)
    except KeyboardInterrupt:
        pass
    finally:
        client.close(final=Preference.STOP)
        if saved is not None:
            import termios

            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        out.write("[keyboard] sent Stop, closed\r\n")
        out.flush()
    return 0
