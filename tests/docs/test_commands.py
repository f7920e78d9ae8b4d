"""Every ``fepilot`` command shown in README.md and docs/ parses with the real parser and runs.

Each page's commands run in page order in a folder of their own (so a later command uses an
earlier one's output, e.g. ``train-model --from runs/l/log.csv``), with budget caps appended
(``doc_commands.CAPS``: fewer seeds, shorter runs). The files the pages name as inputs
(``hand.jpg``, ``drive.mp4``, ``calibrations/``) are laid out in that folder first, made from
the test data. Commands that cannot run here (a webcam, a person at a keyboard, a ROS master,
usage synopses) are in ``doc_commands.ALLOWED`` with the reason.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fepilot.cli import build_parser
from tests.docs import doc_commands as dc
from tests.support import REPO

COMMANDS = dc.all_commands()
RUN_PAGES = sorted({c.page for c in COMMANDS
                    if dc.ALLOWED.get((c.page, c.text), ("run",))[0] == "run"})


def _parse(argv: tuple[str, ...]) -> tuple[object | None, str]:
    """(namespace or None, argparse's message) for the words after ``fepilot``."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return build_parser().parse_args(list(argv)), ""
        except SystemExit:
            return None, err.getvalue().strip()


def _subparser_options(sub: str) -> set[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    choices = getattr(action, "choices", {})
    assert sub in choices, f"no sub-command {sub!r}"
    return {opt for a in choices[sub]._actions for opt in a.option_strings}


def test_the_pages_show_commands() -> None:
    """The extraction finds the pages' commands (a broken extractor would test nothing)."""
    pages = {c.page for c in COMMANDS}
    assert {"README.md", "docs/getting-started.md", "docs/experiments.md"} <= pages
    assert len(COMMANDS) >= 40


@pytest.mark.parametrize("cmd", COMMANDS, ids=[c.where for c in COMMANDS])
def test_command_parses(cmd: dc.Command) -> None:
    mode = dc.ALLOWED.get((cmd.page, cmd.text), ("run", ""))[0]
    if mode == "synopsis":
        unknown = sorted(set(dc.synopsis_options(cmd)) - _subparser_options(cmd.subcommand))
        assert not unknown, f"{cmd.where}: `{cmd.text}` names options that do not exist: {unknown}"
        dc.STATS["synopsis"] += 1
        return
    args, message = _parse(cmd.argv)
    assert args is not None, f"{cmd.where}: `{cmd.text}` does not parse: {message}"
    dc.STATS["parsed"] += 1
    if mode == "parse":
        dc.STATS["parse only"] += 1
        return
    capped = dc.capped(cmd)
    args, message = _parse(capped)
    assert args is not None, f"{cmd.where}: with its caps `{' '.join(capped)}`: {message}"
    for key, value in dc.CAPPED.get(cmd.subcommand, {}).items():
        assert getattr(args, key) == value, f"{cmd.where}: the cap on {key} is not honoured"


def test_the_allow_list_is_current() -> None:
    """Every allow-list entry is a command some page still shows, with a reason."""
    shown = {(c.page, c.text) for c in COMMANDS}
    stale = sorted(set(dc.ALLOWED) - shown)
    assert not stale, f"allow-list entries no page shows any more: {stale}"
    assert all(mode in {"parse", "synopsis"} and reason for mode, reason in dc.ALLOWED.values())


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The input files the pages name, made once: photos of hands, a drive video, a
    Duckietown calibration folder."""
    import cv2
    import numpy as np

    from fepilot.sim.camera import Camera
    from fepilot.sim.track import Track

    folder = tmp_path_factory.mktemp("doc-inputs")
    hands = REPO / "tests" / "data" / "hands"
    for name in ("hand.jpg", "a.jpg"):
        shutil.copy(hands / "hagrid_fist.jpg", folder / name)
    shutil.copy(hands / "rpscv_rock.png", folder / "b.png")
    shutil.copytree(REPO / "tests" / "data" / "calibrations", folder / "calibrations")
    shutil.copytree(REPO / "sweeps", folder / "sweeps")  # the shipped studies, as in a clone
    track, camera, rng = Track.loop(), Camera(), np.random.default_rng(0)
    video = cv2.VideoWriter(str(folder / "drive.mp4"), cv2.VideoWriter.fourcc(*"mp4v"), 20.0,
                            (640, 480))
    for i in range(10):
        video.write(camera.render(track, *track.pose_at(0.01 * i, 0.02, 0.05), rng))
    video.release()
    return folder


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("page", RUN_PAGES)
def test_page_commands_run(page: str, inputs: Path, tmp_path: Path) -> None:
    cwd = tmp_path / "page"
    shutil.copytree(inputs, cwd)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO / "src"), str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
        "MPLBACKEND": "Agg"}
    for cmd in (c for c in COMMANDS if c.page == page):
        if (cmd.page, cmd.text) in dc.ALLOWED:
            continue
        argv = dc.capped(cmd)
        start = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "fepilot", *argv], cwd=cwd, env=env,
                             capture_output=True, text=True, timeout=300,
                             stdin=subprocess.DEVNULL)
        dc.STATS["run"] += 1
        dc.STATS["run seconds"] += time.perf_counter() - start
        assert out.returncode == 0, (
            f"{cmd.where}: `{cmd.text}` (run as `fepilot {' '.join(argv)}`) exited "
            f"{out.returncode}:\n{out.stderr[-3000:]}")
    # The outputs the page names (`runs/lap/snapshots.png`) are where it says.
    named = re.findall(r"`(runs/[\w./-]+\.(?:png|csv|json|npz|toml|mcap))`",
                       (REPO / page).read_text(encoding="utf-8"))
    missing = [name for name in named if not (cwd / name).is_file()]
    assert not missing, f"{page} names outputs its commands did not make: {missing}"
