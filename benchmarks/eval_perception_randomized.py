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

import cv2
import numpy as np

from fepilot.perception.estimator import LanePoseEstimator
from fepilot.sim.camera import Camera
from fepilot.sim.randomize import FAMILIES, HELD_OUT, HELD_OUT_SEEDS, draw_world
from fepilot.sim.track import Track, wrap_angle


def errors(ranges: object, seeds: tuple[int, ...], frames: int) -> np.ndarray:
    """Rows (curve, d error, phi error, known) of every frame of both directions."""
    rows = []
    for seed in seeds:
        world = draw_world(np.random.default_rng(seed), ranges)  # type: ignore[arg-type]
        for clockwise in (False, True):
            track = world.track_for(clockwise)
            est = LanePoseEstimator(world.reported)
            rng = np.random.default_rng(seed + 100)
            dt, v = 0.05, 0.22
            for i in range(frames):
                t = i * dt
                d = 0.05 * np.sin(2 * np.pi * t / 5.3 + seed)  # weaving +-5 cm, +-0.3 rad
                phi = 0.3 * np.sin(2 * np.pi * t / 3.7 + 1 + seed)
                x, y, th = track.pose_at(0.3 + v * t, d, phi)
                truth = track.lane_pose(x, y, th)
                e = est.process(world.render(x, y, th, rng, (v, 0.0)), dt)  # no odometry
                rows.append((truth.segment == "curve", e.d - truth.d,
                             float(wrap_angle(e.phi - truth.phi)), e.known))
    return np.array(rows, dtype=float)


def drive_errors(frames: int = 1000) -> np.ndarray:
    """Rows (curve, d error, phi error, known) of the drive of ``test_accuracy.py``."""
    tr = Track.loop()
    cam = Camera()
    est = LanePoseEstimator(cam.calibration)
    rng = np.random.default_rng(0)
    dt, v = 0.05, 0.2
    prev = None
    rows = []
    for i in range(frames):
        s = v * dt * i
        d, phi = 0.04 * np.sin(2 * np.pi * s / 1.7), 0.25 * np.sin(2 * np.pi * s / 1.1 + 1.0)
        x, y, th = tr.pose_at(s, d, phi)
        truth = tr.lane_pose(x, y, th)
        img = cam.render(tr, x, y, th, rng)
        if prev is None:
            e = est.process(img)
        else:  # the command that moved the robot between the two frames (odometry)
            vv = float(np.hypot(x - prev[0], y - prev[1]) / dt)
            ww = float(wrap_angle(th - prev[2])) / dt
            e = est.process(img, dt, vv, ww)
        prev = (x, y, th)
        rows.append((truth.segment == "curve", e.d - truth.d,
                     float(wrap_angle(e.phi - truth.phi)), e.known))
    return np.array(rows, dtype=float)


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
        drive_table(drive_errors())
        return 0
    seeds = tuple(HELD_OUT_SEEDS[: args.seeds])
    print("| family | straight d | straight phi | curve d | curve phi | known |")
    print("|---|---|---|---|---|---|")
    for fam in args.families:
        ranges = HELD_OUT if fam == "all" else HELD_OUT.only(fam)
        print(row("all at once" if fam == "all" else fam, errors(ranges, seeds, args.frames)),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
