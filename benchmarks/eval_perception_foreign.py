"""Held-out evaluation of the lane-pose estimator on an independent renderer.

Generates worlds with ``tests/perception/foreign`` (its own tile world, textures, lens,
calibration and camera effects; nothing of ``fepilot.sim``), drives each world's loop in both
directions (ccw: outer lane, cw: inner lane), runs ``fepilot perceive --video V
--calibration DIR --robot R --out CSV`` in-process on every video, and compares with the
world's ground truth. Prints per video and pooled: the fraction of frames with a known
estimate; on straights and on curves, the median and p95 of |d error| (cm) and |phi error|
(rad) over known frames; and the correlation of estimated and true phi. Over all videos:
how often ``known`` is true and, per confidence band, the share of known frames within 2.5
cm and 0.1 rad of the truth. Writes the same as JSON.

Run (3 worlds, everything randomized; a few minutes on 2 cores)::

    .venv/bin/python benchmarks/eval_perception_foreign.py --seeds 1 2 3
    .venv/bin/python benchmarks/eval_perception_foreign.py --family each --duration 20
    .venv/bin/python benchmarks/eval_perception_foreign.py --family camera --seeds 4 5 6

``--family`` randomizes one family (geometry, texture, lighting, camera) with the others at
nominal values, ``none`` keeps all nominal, ``all`` randomizes all, ``each`` runs none and
every family in turn.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository, for tests/

from tests.perception.foreign import FAMILIES, ROBOT, make_config
from tests.perception.foreign.video import build_scene, write_calibration, write_video
from tests.perception.foreign.world import MAPS

DEFAULT_SEEDS = (1, 2, 3)
REPO = Path(__file__).resolve().parents[1]


def code_version() -> dict[str, Any]:
    """The repository commit and whether fepilot's sources differ from it (what was judged)."""
    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    return {"commit": git("rev-parse", "HEAD"),
            "src_modified": bool(git("status", "--porcelain", "--", "src"))}


def joins_curves(map_name: str) -> bool:
    """Whether a map's loop joins two curves without a straight between them (an S-bend)."""
    route = MAPS[map_name][0]
    return any(a != "S" and b != "S" for a, b in zip(route, route[1:] + route[:1], strict=True))


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Render one (world, direction) video, run ``fepilot perceive`` on it, join with truth."""
    from fepilot.cli import main as fepilot_main

    cv2.setNumThreads(1)
    cfg = make_config(job["seed"], job["family"])
    root = Path(job["out"]) / f"{job['family']}_{job['seed']}"
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = build_scene(cfg)
    cal_dir = write_calibration(scene, root)
    (root / "config.json").write_text(cfg.to_json(), encoding="utf-8")
    video, truth_csv = write_video(scene, job["direction"], root, job["duration"], job["fps"],
                                   speed=tuple(job["speed"]))
    t1 = time.perf_counter()
    est_csv = root / f"{job['direction']}_perceive.csv"
    argv = ["perceive", "--video", str(video), "--calibration", str(cal_dir), "--robot", ROBOT,
            "--out", str(est_csv)]
    if job["tell_geometry"]:
        r = cfg.road
        geo = root / "geometry.json"
        geo.write_text(json.dumps({"lane_width": r.lane_width, "white_width": r.white_width,
                                   "yellow_width": r.yellow_width, "dash_on": r.dash_on,
                                   "dash_off": r.dash_off, "corner_radius": 0.5 * r.tile,
                                   "curve_joins": joins_curves(cfg.map_name)}))
        argv += ["--geometry", str(geo)]
    with contextlib.redirect_stdout(io.StringIO()):
        code = fepilot_main(argv)
    if code != 0:
        raise RuntimeError(f"fepilot perceive exited with {code} on {video}")
    t2 = time.perf_counter()
    truth = list(csv.DictReader(truth_csv.open()))
    est = list(csv.DictReader(est_csv.open()))
    n = min(len(truth), len(est))
    if job["clean"]:
        video.unlink()
    return {
        "name": f"{job['family']}/{job['seed']}/{job['direction']}", "family": job["family"],
        "seed": job["seed"], "direction": job["direction"], "world": cfg.summary(),
        "calibration_rms_px": scene.calibration.rms_intrinsic,
        "t": [float(r["t"]) for r in truth[:n]],
        "d_true": [float(r["d"]) for r in truth[:n]],
        "phi_true": [float(r["phi"]) for r in truth[:n]],
        "curve": [r["segment"] != "straight" for r in truth[:n]],
        "d_est": [float(r["d"]) for r in est[:n]],
        "phi_est": [float(r["phi"]) for r in est[:n]],
        "known": [r["known"] == "1" for r in est[:n]],
        "confidence": [float(r["confidence"]) for r in est[:n]],
        "seconds_render": t1 - t0, "seconds_perceive": t2 - t1,
    }


def metrics(rows: list[dict[str, Any]], skip: float) -> dict[str, Any]:
    """Known fraction, |d| / |phi| error quantiles on straights and curves, phi correlation."""
    def cat(key: str) -> np.ndarray:
        return np.concatenate([np.asarray(r[key]) for r in rows])

    t = cat("t")
    use = t >= skip
    known, curve = cat("known")[use], cat("curve")[use]
    d_err = np.abs(cat("d_est") - cat("d_true"))[use]
    dphi = cat("phi_est") - cat("phi_true")
    phi_err = np.abs((dphi + math.pi) % (2 * math.pi) - math.pi)[use]
    out: dict[str, Any] = {"frames": int(use.sum()), "known": float(known.mean()) if use.any()
                           else float("nan")}
    for name, sel in (("straight", ~curve), ("curve", curve), ("all", np.ones_like(curve))):
        m = sel & known

        def q(a: np.ndarray, p: float, _m: np.ndarray = m) -> float:
            return float(np.percentile(a[_m], p)) if _m.any() else float("nan")

        out[name] = {"n": int(m.sum()),
                     "known": float(known[sel].mean()) if sel.any() else float("nan"),
                     "d_med_cm": 100 * q(d_err, 50), "d_p95_cm": 100 * q(d_err, 95),
                     "phi_med": q(phi_err, 50), "phi_p95": q(phi_err, 95)}
    # calibration of the confidence: per band, its share of the known frames and how many
    # of those are within 2.5 cm and 0.1 rad of the truth
    good = (d_err <= 0.025) & (phi_err <= 0.1)
    conf = cat("confidence")[use]
    out["confidence"] = {}
    for lo, hi in CONFIDENCE_BANDS:
        m = known & (conf >= lo) & (conf < hi)
        out["confidence"][f"{lo:.1f}-{min(hi, 1.0):.1f}"] = {
            "share": float(m.sum() / max(known.sum(), 1)),
            "within": float(good[m].mean()) if m.any() else float("nan")}
    out["within_known"] = float(good[known].mean()) if known.any() else float("nan")
    pe, pt = cat("phi_est")[use][known], cat("phi_true")[use][known]
    out["phi_corr"] = (float(np.corrcoef(pe, pt)[0, 1]) if len(pe) > 2 and pe.std() > 0
                       else float("nan"))
    return out


CONFIDENCE_BANDS = ((0.0, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.01))

HEADER = ("video", "known", "str d50", "str d95", "str p50", "str p95", "crv d50", "crv d95",
          "crv p50", "crv p95", "corr")


def table_row(name: str, m: dict[str, Any]) -> str:
    s, c = m["straight"], m["curve"]
    cells = [f"{m['known']:.2f}", f"{s['d_med_cm']:.1f}", f"{s['d_p95_cm']:.1f}",
             f"{s['phi_med']:.3f}", f"{s['phi_p95']:.3f}", f"{c['d_med_cm']:.1f}",
             f"{c['d_p95_cm']:.1f}", f"{c['phi_med']:.3f}", f"{c['phi_p95']:.3f}",
             f"{m['phi_corr']:.2f}"]
    return f"{name:<24}" + "".join(f"{x:>8}" for x in cells)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_SEEDS))
    ap.add_argument("--family", default="all", choices=[*FAMILIES, "all", "none", "each"])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per video")
    ap.add_argument("--fps", type=float, default=20.0)
    ap.add_argument("--speed", type=float, nargs=2, default=[0.2, 0.3], metavar=("LO", "HI"),
                    help="the robot's speed varies within LO..HI m/s (default 0.2 0.3)")
    ap.add_argument("--directions", nargs="+", default=["ccw", "cw"], choices=["ccw", "cw"])
    ap.add_argument("--skip", type=float, default=1.0,
                    help="seconds at the start of each video left out of the errors")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "fepilot_foreign_eval"),
                    help="folder for the worlds, videos, truth and estimates")
    ap.add_argument("--json", help="results file (default OUT/results.json)")
    ap.add_argument("--clean", action="store_true", help="delete each video after perceiving")
    ap.add_argument("--tell-geometry", action="store_true",
                    help="pass each world's paint geometry and whether its map joins two curves "
                    "(S-bends) to perceive (--geometry)")
    args = ap.parse_args(argv)
    families = ["none", *FAMILIES] if args.family == "each" else [args.family]
    jobs = [{"seed": s, "family": f, "direction": d, "duration": args.duration, "fps": args.fps,
             "speed": args.speed, "out": args.out, "clean": args.clean,
             "tell_geometry": args.tell_geometry}
            for f in families for s in args.seeds for d in args.directions]
    t0 = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as ex:
            rows = list(ex.map(run_job, jobs))
    else:
        rows = [run_job(j) for j in jobs]
    wall = time.perf_counter() - t0
    print(f"{len(rows)} videos, {args.duration:g} s at {args.fps:g} fps, {wall:.0f} s wall "
          f"({args.jobs} jobs); errors over known frames after {args.skip:g} s; d in cm, "
          "phi in rad")
    print(f"{'':<24}" + "".join(f"{h:>8}" for h in HEADER[1:]))
    result: dict[str, Any] = {"args": vars(args), "code": code_version(), "videos": {},
                              "pooled": {}}
    for r in rows:
        m = metrics([r], args.skip)
        w = r["world"]
        result["videos"][r["name"]] = {"metrics": m, "world": w,
                                       "calibration_rms_px": r["calibration_rms_px"],
                                       "seconds_render": r["seconds_render"],
                                       "seconds_perceive": r["seconds_perceive"]}
        print(table_row(r["name"], m) + f"   {w['map']} {w['size']} hfov {w['hfov']} "
              f"lane {w['lane']} {w['floor']}")
    for f in families:
        for label, sel in ((f"{f}: ccw", "ccw"), (f"{f}: cw", "cw"), (f"{f}: pooled", None)):
            part = [r for r in rows if r["family"] == f and (sel is None or r["direction"] == sel)]
            if part:
                m = metrics(part, args.skip)
                result["pooled"][label] = m
                print(table_row(label, m))
    m = metrics(rows, args.skip)
    result["pooled"]["all"] = m
    bands = ", ".join(f"{k} {v['share']:.0%} of frames, {v['within']:.1%} within"
                      for k, v in m["confidence"].items())
    print(f"all videos: known {m['known']:.1%}; known frames within 2.5 cm and 0.1 rad: "
          f"{m['within_known']:.1%}; by confidence: {bands}")
    out_json = Path(args.json) if args.json else Path(args.out) / "results.json"
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(result, indent=1), encoding="utf-8")
    print(f"results: {out_json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
