"""Write one held-out world's videos, truth and calibration files.

Run from the repository root::

    .venv/bin/python -m tests.perception.foreign --seed 1 --family all --duration 60 --out DIR

then, e.g., ``fepilot perceive --video DIR/ccw.avi --calibration DIR/calibration --robot
foreignbot --out est.csv`` and compare with ``DIR/ccw_truth.csv``.
"""

from __future__ import annotations

import argparse
import sys

import cv2

from .scenario import CHOICES, make_config
from .video import ROBOT, write_world


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.perception.foreign",
                                 description="write a held-out world's driving videos")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--family", default="all", choices=CHOICES)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per video")
    ap.add_argument("--fps", type=float, default=20.0)
    ap.add_argument("--directions", nargs="+", default=["ccw", "cw"], choices=["ccw", "cw"])
    ap.add_argument("--robot", default=ROBOT, help="name of the calibration files")
    ap.add_argument("--out", required=True, help="folder to write")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    cfg = make_config(args.seed, args.family)
    written = write_world(cfg, args.out, args.duration, args.fps, tuple(args.directions),
                          args.robot)
    print(cfg.summary())
    for video, truth in written:
        print(f"{video}  {truth}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
