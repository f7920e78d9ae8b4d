"""Driving sequences: the weave stays in its bounds, the truth is the track's, files round-trip."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from fepilot.rover.camera import CameraCalibration
from fepilot.sim.randomize import TRAIN, draw_world
from fepilot.sim.sequence import drive_sequence, weave_path, write_sequence
from fepilot.sim.track import Track, wrap_angle

SMALL = replace(TRAIN, frame_sizes=((320, 240),))


@pytest.mark.parametrize("clockwise", [False, True])
def test_weave_stays_within_bounds_and_moves_like_a_unicycle(clockwise: bool) -> None:
    tr = Track.loop(clockwise=clockwise)
    fps, speed = 20.0, 0.2
    for seed in range(3):
        poses, v, omega = weave_path(tr, 800, np.random.default_rng(seed), fps=fps, speed=speed)
        lp = tr.lane_pose(poses[:, 0], poses[:, 1], poses[:, 2])
        assert np.abs(lp.d).max() <= 0.05 and np.abs(lp.phi).max() <= 0.3
        assert np.abs(lp.phi).max() > 0.1 and np.abs(lp.d).max() > 0.02  # it does weave
        assert {"straight", "curve"} <= set(lp.segment.tolist())
        step = np.diff(poses[:, :2], axis=0)
        # no side slip: every step goes where the robot looks (heading at its midpoint; to
        # second order in the step, worst where the road's curvature jumps)
        mid = poses[:-1, 2] + 0.5 * np.asarray(wrap_angle(np.diff(poses[:, 2])))
        side = -step[:, 0] * np.sin(mid) + step[:, 1] * np.cos(mid)
        assert np.median(np.abs(side)) < 5e-6 and np.abs(side).max() < 5e-4
        # odometry matches the motion; the lane centre is covered at `speed` on average
        np.testing.assert_allclose(v[1:-1], np.hypot(*step.T)[1:] * 0.5 * fps
                                   + np.hypot(*step.T)[:-1] * 0.5 * fps, rtol=1e-12)
        assert abs(np.median(v) - speed) < 0.03
        assert np.all(np.abs(omega) < 3.0)


def test_drive_sequence_truth_and_frames() -> None:
    w = draw_world(np.random.default_rng(5), SMALL)
    frames = list(drive_sequence(w, 1.0, "ccw", np.random.default_rng(1)))
    assert len(frames) == 20
    tr = w.track_for(False)
    for k, (img, t) in enumerate(frames):
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        lp = tr.lane_pose(t.x, t.y, t.theta)
        assert (t.frame, t.t) == (k, k / 20.0)
        assert (t.d, t.phi, t.curvature, t.segment, t.s) == (lp.d, lp.phi, lp.curvature,
                                                               lp.segment, lp.s)
    again = list(drive_sequence(w, 1.0, "ccw", np.random.default_rng(1)))
    assert all(np.array_equal(a[0], b[0]) and a[1] == b[1]
               for a, b in zip(frames, again, strict=True))
    clean = next(drive_sequence(w, 1.0, "ccw", np.random.default_rng(1), effects=False))
    assert clean[1] == frames[0][1] and not np.array_equal(clean[0], frames[0][0])
    with pytest.raises(ValueError, match="direction"):
        next(drive_sequence(w, 1.0, "left"))


def test_write_sequence_round_trips(tmp_path: Path) -> None:
    w = draw_world(np.random.default_rng(6), SMALL)
    files = write_sequence(w, tmp_path / "seq", 1.5, "cw", np.random.default_rng(2), robot="simbot")
    assert files.frames == 30
    expected = list(drive_sequence(w, 1.5, "cw", np.random.default_rng(2)))
    cap = cv2.VideoCapture(str(files.video))
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        assert np.array_equal(img, expected[n][0])  # lossless
        n += 1
    assert n == 30
    with open(files.truth, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 30
    for row, (_, t) in zip(rows, expected, strict=True):
        assert float(row["d"]) == t.d and float(row["phi"]) == t.phi
        assert row["segment"] == t.segment and int(row["frame"]) == t.frame
    assert CameraCalibration.load(files.calibration, "simbot") == w.reported
    info = json.loads(files.world.read_text())
    assert info["sequence"]["frames"] == 30 and info["sequence"]["direction"] == "cw"
    assert info["reported_calibration"]["homography"] == list(w.reported.homography)
    pngs = write_sequence(w, tmp_path / "png", 0.2, None, np.random.default_rng(2),
                          video="frames")
    assert len(list(pngs.video.glob("*.png"))) == 4


def test_short_drives_in_randomized_geometry_stay_within_bounds() -> None:
    for seed in range(10):
        w = draw_world(np.random.default_rng(seed), TRAIN.only("geometry"))
        for n in (1, 10, 60):
            poses, _, _ = weave_path(w.track, n, np.random.default_rng(seed))
            lp = w.track.lane_pose(poses[:, 0], poses[:, 1], poses[:, 2])
            assert np.abs(lp.d).max() <= 0.05 and np.abs(lp.phi).max() <= 0.3
