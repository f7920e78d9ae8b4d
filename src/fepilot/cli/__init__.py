"""The ``fepilot`` command: thin argument parsing over the library.

Each sub-command lives in its own module of this package and exposes
``register(subparsers) -> None``; the module adds one parser whose ``func``
default takes the parsed namespace and returns an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Sub-command modules, in the order ``fepilot --help`` lists them.
COMMANDS: tuple[str, ...] = (
    "serve",
    "policy",
    "train_model",
    "experiment",
    "sweep",
    "perceive",
    "gesture",
    "keyboard",
    "ros",
    "export",
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="fepilot",
        description="Interaction regulation by free-energy minimization (integrated policy, "
        "simulated Duckietown testbed, operator link, console, ROS node).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``fepilot`` command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"fepilot {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
