"""Lane-pose accuracy on our own randomized renderer, per randomization family.

Draws worlds from ``fepilot.sim.randomize.HELD_OUT`` with one family randomized at a time
(``HELD_OUT.only(family)``) and with all at once, seeds ``HELD_OUT_SEEDS[:4]``; in each world
it drives both directions as ``tests/perception/test_held_out.py`` does (a plain video: no
odometry, weaving +-5 cm / +-0.3 rad at 0.22 m/s, 20 frames/s; the estimator gets the
*reported* calibration and the default lane geometry). Prints, per family, the median / p95 of
|d error| (cm) and |phi error| (rad) over the known frames, on straights and on curves, and
the fraction of known frames. ``--drive`` instead prints the accuracy table of the default
world (``tests/perception/test_accuracy.py``: 1000 frames driving the loop with odometry,
20 fps, 0.2 m/s, weaving d = 4 cm, phi = 0.25 rad, random lighting / blur / noise).

Run (a few minutes on 2 cores)::

    PYTHONPATH=src .venv/bin/python benchmarks/eval_perception_randomized.py
    PYTHONPATH=src .venv/bin/python benchmarks/eval_perception_randomized.py --drive
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository, for tests/

from tests.perception.drives import odometry_drive_errors, plain_video_errors

from fepilot.sim.randomize import FAMILIES, HELD_OUT, HELD_OUT_SEEDS


def drive_table(err: np.ndarray) -> None:
    """Print the accuracy table: all frames, straights, curves (d in mm)."""
    print("| frames | n | median abs(d err) | p95 abs(d err) | median abs(phi err) | "
          "p95 abs(phi err) |")
    print("|---|---|---|---|---|---|")
    for name, sel in (("all", np.ones(len(err), bool)), ("straight", err[:, 0] == 0),
                      ("curve", err[:, 0] == 1)):
        d, p = np.abs(err[sel, 1]) * 1000, np.abs(err[sel, 2])
        print(f"| {name} | {int(sel.sum())} | {np.median(d):.1f} mm | "
              f"{np.percentile(d, 95):.1f} mm | {np.median(p):.3f} rad | "
              f"{np.percentile(p, 95):.3f} rad |")
    print(f"known: {err[:, 3].mean():.3f}")


def row(name: str, err: np.ndarray) -> str:
    """One table row: straight d, straight phi, curve d, curve phi (median / p95), known."""
    cells = []
    for curve in (0, 1):
        sel = (err[:, 0] == curve) & (err[:, 3] > 0)
        if not sel.any():  # a short drive may see no curve
            cells += ["-", "-"]
            continue
        d, p = np.abs(err[sel, 1]) * 100, np.abs(err[sel, 2])
        cells += [f"{np.median(d):.2f} / {np.percentile(d, 95):.2f}",
                  f"{np.median(p):.3f} / {np.percentile(p, 95):.3f}"]
    return f"| {name} | " + " | ".join(cells) + f" | {err[:, 3].mean():.2f} |"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=200, help="frames per video and direction")
    ap.add_argument("--seeds", type=int, default=4, help="how many of HELD_OUT_SEEDS")
    ap.add_argument("--families", nargs="+", default=[*FAMILIES, "all"],
                    choices=[*FAMILIES, "all"])
    ap.add_argument("--drive", action="store_true",
                    help="the default world's 1000-frame drive with odometry instead")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.drive:
        drive_table(odometry_drive_errors())
        return 0
    seeds = tuple(HELD_OUT_SEEDS[: args.seeds])
    print("| family | straight d | straight phi | curve d | curve phi | known |")
    print("|---|---|---|---|---|---|")
    for fam in args.families:
        ranges = HELD_OUT if fam == "all" else HELD_OUT.only(fam)
        err = plain_video_errors(ranges, seeds, args.frames)
        print(row("all at once" if fam == "all" else fam, err), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
