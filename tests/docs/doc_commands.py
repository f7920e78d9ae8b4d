"""The ``fepilot`` commands shown in the documentation: extraction, budget caps, allow-list.

A command is a line of a code block (fenced, or indented by four spaces) of ``README.md`` or
``docs/**/*.md`` whose first word is ``fepilot`` or ``.venv/bin/fepilot`` (a ``$ `` prompt is
dropped). Lines ending in ``\\`` continue on the next line; a usage synopsis wrapped without
``\\`` continues on the indented lines that start with ``[``. Trailing ``# comments`` are
dropped (``shlex`` with ``comments=True``).
"""

from __future__ import annotations

import itertools
import re
import shlex
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from tests.support import REPO

PROGRAMS = ("fepilot", ".venv/bin/fepilot")

# What the tests checked, for the summary line (tests/docs/conftest.py).
STATS: Counter[str] = Counter()

# Code blocks in these languages hold no shell commands.
NOT_SHELL = {"python", "py", "toml", "json", "yaml", "yml", "csv", "ini", "js", "javascript",
             "html", "xml"}

_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")


@dataclass(frozen=True)
class Command:
    """One command as a page shows it."""

    page: str                 # path from the repository root, e.g. "docs/experiments.md"
    line: int                 # 1-based line of its first line
    text: str                 # the command, continuations joined, comment dropped
    argv: tuple[str, ...]     # its words after the program name

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"

    @property
    def subcommand(self) -> str:
        return self.argv[0] if self.argv else ""


def pages() -> list[Path]:
    """README.md and every page under docs/, in a fixed order."""
    return [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def code_lines(text: str) -> Iterator[tuple[int, str, bool]]:
    """(line number, line without the block's indentation, first line of its block) of every
    line inside a code block that may hold shell commands."""
    lines = text.splitlines()
    fence: str | None = None
    indent = 0
    shell = True
    prev_blank = True
    indented = False
    first = False
    for number, line in enumerate(lines, 1):
        if fence is not None:
            stripped = line.strip()
            if stripped.startswith(fence[0] * len(fence)) and not stripped.strip(fence[0]):
                fence = None
                prev_blank = False
                continue
            if shell:
                yield number, line[indent:] if not line[:indent].strip() else line.lstrip(), first
                first = False
            continue
        match = _FENCE.match(line)
        if match:
            fence, indent = match["fence"], len(match["indent"].expandtabs(4))
            info = match["info"].strip().lstrip("{").lstrip(".").split()
            shell = not info or info[0].lower() not in NOT_SHELL
            first, indented = True, False
            continue
        if not line.strip():
            prev_blank = True
            continue
        if line.startswith(("    ", "\t")) and (indented or prev_blank):
            yield number, line[4:] if line.startswith("    ") else line[1:], not indented
            indented, prev_blank = True, False
            continue
        indented, prev_blank = False, False


def _is_command(words: list[str]) -> bool:
    return bool(words) and words[0] in PROGRAMS


def extract(path: Path) -> list[Command]:
    """Every fepilot command of one page, in page order."""
    page = path.relative_to(REPO).as_posix()
    found: list[Command] = []
    block = list(code_lines(path.read_text(encoding="utf-8")))
    i = 0
    while i < len(block):
        number, line, _ = block[i]
        line = line.strip()
        if line.startswith("$ "):
            line = line[2:].lstrip()
        i += 1
        try:
            head = shlex.split(line, comments=True)[:1]
        except ValueError:
            head = line.split()[:1]
        if not _is_command(head):
            continue
        joined = line
        while joined.rstrip().endswith("\\") and i < len(block):
            joined = joined.rstrip()[:-1] + " " + block[i][1].strip()
            i += 1
        while i < len(block) and not block[i][2] and block[i][1][:1].isspace() \
                and block[i][1].strip().startswith("["):
            joined += " " + block[i][1].strip()       # a wrapped usage synopsis
            i += 1
        words = shlex.split(joined, comments=True)
        found.append(Command(page, number, " ".join(words), tuple(words[1:])))
    return found


def all_commands() -> list[Command]:
    return [c for p in pages() for c in extract(p)]


# Budget caps, appended to a command before it runs: argparse keeps the last value of a
# repeated option, so the documented command runs at a small size. Every sub-command that a
# page shows must have an entry here (an empty tuple when it is fast as documented).
SERVE_CAPS = ("--duration", "2", "--no-console", "--link-port", "0", "--http-port", "0")
CAPS: dict[str, tuple[str, ...]] = {
    "experiment": ("--runs", "1", "--duration", "4", "--quiet"),
    "serve": SERVE_CAPS,
    "perceive": ("--max-frames", "5", "--no-progress"),
    "train-model": ("--quiet",),
    "policy": (),
    "gesture": (),
    "export": (),
    "sweep": ("--limit", "2", "--workers", "0", "--quiet"),
}
# What the caps must have set in the parsed namespace (so that a cap that stops being
# honoured, e.g. an option that becomes repeatable, fails instead of running at full size).
CAPPED: dict[str, dict[str, object]] = {
    "experiment": {"duration": 4.0, "quiet": True},
    "serve": {"duration": 2.0, "no_console": True, "link_port": 0, "http_port": 0},
    "perceive": {"max_frames": 5},
}


def capped(cmd: Command) -> tuple[str, ...]:
    """The command's words with the budget caps of its sub-command appended."""
    if cmd.subcommand not in CAPS:
        raise KeyError(f"{cmd.where}: no budget caps for sub-command {cmd.subcommand!r}; add "
                       f"an entry to CAPS in {Path(__file__).relative_to(REPO)} "
                       "(an empty tuple if it is fast as documented)")
    caps = list(CAPS[cmd.subcommand])
    if cmd.subcommand == "experiment" and _runs(cmd.argv) > 1:
        caps[caps.index("--runs") + 1] = "2"    # keep the several-seeds path, at two seeds
    if "--foxglove" in cmd.argv:  # the documented port may be taken: any free one, loopback
        caps += ["--foxglove", "127.0.0.1:0"]
    return (*cmd.argv, *caps)


def _runs(argv: tuple[str, ...]) -> int:
    runs = 1
    for flag, value in itertools.pairwise(argv):
        if flag == "--runs":
            runs = int(value)
    return runs


# Commands that cannot run here, keyed by (page, command as extracted), with the reason.
#   "parse":    it must parse with the real parser; it is not run.
#   "synopsis": a usage synopsis ([optional] groups, placeholders); not a command, but every
#               option it names must be an option of its sub-command.
WEBCAM = "needs a webcam and a robot's link server at that address"
KEYBOARD = "needs a person at a terminal (raw keyboard input) and a robot's link server"
ROS = "needs rospy, a ROS master and a Duckiebot's topics"
ALLOWED: dict[tuple[str, str], tuple[str, str]] = {
    ("README.md", ".venv/bin/fepilot gesture --robot 127.0.0.1:5005 --show"):
        ("parse", WEBCAM + " (and a display for --show)"),
    ("README.md", ".venv/bin/fepilot keyboard --robot 127.0.0.1:5005"): ("parse", KEYBOARD),
    ("README.md", "fepilot ros --robot duckiebot01 [--link-port 5005] [--mcap run.mcap]"):
        ("synopsis", ROS),
    ("docs/getting-started.md", ".venv/bin/fepilot keyboard --robot 127.0.0.1:5005"):
        ("parse", KEYBOARD),
    ("docs/getting-started.md", ".venv/bin/fepilot gesture --robot 127.0.0.1:5005 --show"):
        ("parse", WEBCAM + " (and a display for --show)"),
    ("docs/deployment.md", "fepilot ros --robot ROBOT --link-port 5005 --link-host 0.0.0.0 "
                           "--mcap run.mcap --out runs/robot1"): ("parse", ROS),
    ("docs/deployment.md", "fepilot gesture --robot ROBOT.local:5005"): ("parse", WEBCAM),
    ("docs/deployment.md", "fepilot keyboard --robot ROBOT.local:5005"): ("parse", KEYBOARD),
    ("docs/deployment.md", "fepilot ros --robot ROBOT --perception vision [--calibration DIR] "
                           "[--debug-image] ..."): ("synopsis", ROS),
    ("docs/deployment.md", "fepilot export RUN_DIR --rosbag run.bag [--robot duckiebot01] "
                           "[--no-images] [--force]"):
        ("synopsis", "RUN_DIR stands for any run folder"),
    ("docs/deployment.md", "fepilot export RUN_DIR --ros2bag run_ros2 [--storage sqlite3|mcap] "
                           "[--robot NAME]"):
        ("synopsis", "RUN_DIR stands for any run folder"),
    ("docs/sweep.md", "fepilot sweep SPEC.toml --dry-run"):
        ("parse", "SPEC.toml stands for the reader's own study (the shipped one runs above)"),
    ("docs/sweep.md", "fepilot sweep SPEC.toml --limit 4"):
        ("parse", "SPEC.toml stands for the reader's own study (the shipped one runs above)"),
    ("docs/sweep.md", "fepilot sweep SPEC.toml --scheduler tcp://HOST:8786 --out runs/sweep/mine"):
        ("parse", "needs a Dask cluster at HOST (a placeholder)"),
    ("README.md", ".venv/bin/fepilot sweep SPEC.toml --scheduler tcp://HOST:8786 --resume"):
        ("parse", "needs a Dask cluster at HOST (a placeholder)"),
    ("docs/live.md", "fepilot ros --robot duckiebot01 --foxglove 8765"): ("parse", ROS),
    ("docs/learning.md", "fepilot ros --robot duckiebot01 --learn online --out runs/robot1"):
        ("parse", ROS),
    ("docs/learning.md", "fepilot train-model --from runs/robot1/log.csv run2.mcap "
                         "--out env_model.npz [--generative q.npz]"):
        ("synopsis", "learns from a real robot's logs (the fepilot ros run above)"),
    ("docs/operator.md", "fepilot gesture --robot 192.168.1.20:5005"): ("parse", WEBCAM),
    ("docs/operator.md", "fepilot gesture --robot HOST:PORT --camera 1 --show"):
        ("parse", WEBCAM + " (and a display for --show)"),
    ("docs/operator.md", "fepilot gesture --robot HOST:PORT --camera run.mp4"):
        ("parse", "needs a robot's link server at HOST:PORT (a placeholder)"),
    ("docs/operator.md", "fepilot gesture --robot HOST:PORT --protocol byte"): ("parse", WEBCAM),
    ("docs/perception.md", "fepilot perceive --video FILE|INDEX [--calibration DIR] "
                           "[--robot NAME] [--geometry FILE] [--fps F] [--out CSV] [--show] "
                           "[--overlay FILE.avi|FILE.mp4|FILE.png] [--max-frames N] "
                           "[--pitch-search DEG] [--lane-width-search M] [--no-progress]"):
        ("synopsis", "the usage synopsis"),
}


def synopsis_options(cmd: Command) -> list[str]:
    """The options (``--name``) a usage synopsis names."""
    return sorted({w.strip("[]").split("=")[0] for w in cmd.text.split()
                   if w.strip("[]").startswith("--") and w.strip("[]") != "--"})
