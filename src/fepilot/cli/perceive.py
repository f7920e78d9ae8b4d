"""``fepilot perceive``: lane pose (d, phi, confidence) of every frame of a video or camera."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``perceive`` sub-command."""
    p = subparsers.add_parser("perceive", help="estimate the lane pose from a video or camera")
    p.add_argument("--video", required=True, help="video file, or camera index (e.g. 0)")
    p.add_argument("--calibration", help="Duckietown calibration directory (camera_intrinsic/, "
                   "camera_extrinsic/); default: the simulator's camera")
    p.add_argument("--robot", help="robot name of the calibration files")
    p.add_argument("--geometry", help="lane geometry file (.json or .toml: lane_width, "
                   "white_width, yellow_width, dash_on, dash_off, curvatures or corner_radius, "
                   "curve_joins); "
                   "default: Duckietown's paint on the paper's loop")
    p.add_argument("--fps", type=float, default=0.0,
                   help="frame rate of the video (default: the file's, else 30)")
    p.add_argument("--out", help="CSV file for frame, t, d, phi, confidence, known")
    p.add_argument("--pitch-search", type=float, default=2.0, metavar="DEG",
                   help="largest correction of the calibration's camera pitch searched "
                   "online, deg (0: trust the calibration; default 2)")
    p.add_argument("--lane-width-search", type=float, default=None, metavar="M",
                   help="largest correction of the lane width searched online, m (0: trust "
                   "the geometry; default 0.03, or 0 with --geometry)")
    p.add_argument("--show", action="store_true", help="show an overlay window")
    p.add_argument("--overlay", help="write the overlay to this video (.avi/.mp4) or, for a "
                   "name ending in .png, the last overlay frame")
    p.add_argument("--max-frames", type=int, default=0, help="stop after N frames (0: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the estimator over the frames; returns the exit code."""
    import cv2
    import numpy as np

    from fepilot.perception.estimator import LanePoseEstimator
    from fepilot.perception.overlay import draw_overlay
    from fepilot.perception.pitch_search import LaneWidthSearchConfig, PitchSearchConfig
    from fepilot.perception.votes import LaneGeometry
    from fepilot.rover.camera import CameraCalibration

    cal = (CameraCalibration.load(args.calibration, args.robot) if args.calibration
           else CameraCalibration.default())
    geometry = LaneGeometry.load(args.geometry) if args.geometry else None
    source: int | str = int(args.video) if str(args.video).isdigit() else str(args.video)
    if isinstance(source, str) and not Path(source).exists():
        raise FileNotFoundError(f"video {source} does not exist")
    cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise ValueError(f"cannot open video {args.video!r}")
    fps = args.fps if args.fps > 0 else (cap.get(cv2.CAP_PROP_FPS) or 30.0)
    fps = fps if 0 < fps < 1000 else 30.0
    if not (math.isfinite(args.pitch_search) and 0 <= args.pitch_search <= 10):
        raise ValueError(f"--pitch-search must be in [0, 10] deg, got {args.pitch_search}")
    width = (args.lane_width_search if args.lane_width_search is not None
             else 0.0 if geometry is not None else LaneWidthSearchConfig().span_m)
    if not (math.isfinite(width) and 0 <= width <= 0.1):
        raise ValueError(f"--lane-width-search must be in [0, 0.1] m, got {width}")
    est = LanePoseEstimator(cal, geometry,
                            pitch_search=PitchSearchConfig(span_deg=args.pitch_search),
                            lane_width_search=LaneWidthSearchConfig(span_m=width))
    out_f = open(args.out, "w", newline="") if args.out else None
    writer = csv.writer(out_f) if out_f else None
    if writer:
        writer.writerow(["frame", "t", "d", "phi", "confidence", "known"])
    vw = None
    png = args.overlay if args.overlay and args.overlay.lower().endswith(".png") else None
    from tqdm import tqdm

    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if isinstance(source, str) else 0
    if args.max_frames:
        total = min(total, args.max_frames) if total > 0 else args.max_frames
    bar = tqdm(total=total or None, desc="perceive", unit="frame",
               disable=args.no_progress or not sys.stderr.isatty())
    n = n_known = 0
    last_overlay = None
    try:
        while True:
            ok, raw = cap.read()
            if not ok or raw is None:
                break
            frame = np.ascontiguousarray(raw, dtype=np.uint8)
            e = est.process(frame, 1.0 / fps)  # a plain video: the motion is unknown
            if writer and out_f:
                writer.writerow([n, f"{n / fps:.4f}", f"{e.d:.5f}", f"{e.phi:.5f}",
                                 f"{e.confidence:.4f}", int(e.known)])
                out_f.flush()
            if args.show or args.overlay:
                last_overlay = draw_overlay(frame, est, e)
                if args.overlay and not png:
                    if vw is None:
                        fourcc = cv2.VideoWriter.fourcc(*("mp4v" if args.overlay.endswith(".mp4")
                                                          else "MJPG"))
                        vw = cv2.VideoWriter(args.overlay, fourcc, fps,
                                             (frame.shape[1], frame.shape[0]))
                    vw.write(last_overlay)
                if args.show:
                    cv2.imshow("fepilot perceive", last_overlay)
                    if cv2.waitKey(1) & 0xFF in (27, ord("q")):
                        break
            n += 1
            n_known += bool(e.known)
            bar.update(1)
            if args.max_frames and n >= args.max_frames:
                break
    finally:
        bar.close()
        cap.release()
        if vw is not None:
            vw.release()
        if out_f:
            out_f.close()
        if args.show:
            cv2.destroyAllWindows()
    if png and last_overlay is not None:
        cv2.imwrite(png, last_overlay)
    if n == 0:
        print("fepilot perceive: no frames read", file=sys.stderr)
        return 1
    print(f"fepilot perceive: {n} frames, lane pose known in {n_known} ({n_known / n:.0%}), "
          f"camera pitch corrected by {est.pitch_search.correction_deg:+.1f} deg, lane width "
          f"{est.filter.geometry.lane_width:.3f} m"
          + (f"; estimates in {args.out}" if args.out else ""))
    return 0
