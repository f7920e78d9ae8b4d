"""Accuracy on the independent renderer (tests/perception/foreign): a regression guard.

One world of the held-out seeds (nominal appearance), a plain video of each travel
direction written to disk and read back (JPEG frames), run through ``fepilot perceive`` as
a user would; the estimator gets the world's Duckietown calibration files, not its lane
geometry. The bounds are the issue's targets; the full evaluation (every randomization
family, more worlds and longer videos) is ``benchmarks/eval_perception_foreign.py``, its
figures in docs/perception.md.
"""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from fepilot.cli import main
from tests.perception.foreign import ROBOT, make_config
from tests.perception.foreign.video import build_scene, write_calibration, write_video

# (direction, speed range m/s): the renderer's drive, and a robot twice as fast as the
# estimator's assumed speed (0.2 m/s), which it must measure from the frames
DRIVES = [("ccw", (0.2, 0.3)), ("cw", (0.2, 0.3)), ("cw", (0.35, 0.5))]


@pytest.fixture(scope="module", params=DRIVES, ids=[f"{d}-{lo}-{hi}" for d, (lo, hi) in DRIVES])
def frames(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
           ) -> dict[str, np.ndarray]:
    """Per frame: curve flag, d and phi errors (m, rad), known; after the first second."""
    cv2.setNumThreads(1)
    direction, speed = request.param
    root = tmp_path_factory.mktemp(f"foreign_{direction}")
    scene = build_scene(make_config(6, "none"))
    cal = write_calibration(scene, root)
    video, truth_csv = write_video(scene, direction, root, duration=12.0, fps=20.0,
                                   speed=speed)
    out = root / "estimate.csv"
    assert main(["perceive", "--video", str(video), "--calibration", str(cal), "--robot", ROBOT,
                 "--out", str(out), "--no-progress"]) == 0
    truth = list(csv.DictReader(truth_csv.open()))
    est = list(csv.DictReader(out.open()))
    assert len(est) == len(truth) == 240
    t = np.array([float(r["t"]) for r in truth])
    keep = t >= 1.0

    def col(rows: list[dict[str, str]], key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows])[keep]

    return {"curve": np.array([r["segment"] != "straight" for r in truth])[keep],
            "d": np.abs(col(est, "d") - col(truth, "d")),
            "phi": np.abs(col(est, "phi") - col(truth, "phi")),
            "known": np.array([r["known"] == "1" for r in est])[keep]}


def _q(a: np.ndarray, p: float) -> float:
    return float(np.percentile(a, p))


@pytest.mark.slow
def test_known_most_of_the_time(frames: dict[str, np.ndarray]) -> None:
    assert frames["known"].mean() >= 0.9


@pytest.mark.slow
def test_straights(frames: dict[str, np.ndarray]) -> None:
    sel = ~frames["curve"] & frames["known"]
    assert sel.sum() > 80
    d, phi = frames["d"][sel], frames["phi"][sel]
    assert _q(d, 50) <= 0.015 and _q(d, 95) <= 0.04
    assert _q(phi, 50) <= 0.05 and _q(phi, 95) <= 0.15


@pytest.mark.slow
def test_curves(frames: dict[str, np.ndarray]) -> None:
    sel = frames["curve"] & frames["known"]
    assert sel.sum() > 40
    assert _q(frames["d"][sel], 50) <= 0.025
    assert _q(frames["phi"][sel], 50) <= 0.10
