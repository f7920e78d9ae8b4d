"""``fepilot perceive`` end to end on a recorded (generated) video."""

import csv
from pathlib import Path

import cv2
import numpy as np

from fepilot.cli import main
from fepilot.sim.camera import Camera
from fepilot.sim.track import Track


def test_perceive_video(tmp_path: Path) -> None:
    tr = Track.loop()
    cam = Camera()
    rng = np.random.default_rng(0)
    video = tmp_path / "drive.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 20.0, (640, 480))
    truth = []
    for i in range(30):
        x, y, th = tr.pose_at(0.01 * i, 0.02, 0.05)
        vw.write(cam.render(tr, x, y, th, rng))
        truth.append(tr.lane_pose(x, y, th))
    vw.release()
    out, png = tmp_path / "pose.csv", tmp_path / "overlay.png"
    assert main(["perceive", "--video", str(video), "--out", str(out), "--overlay", str(png)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 30
    d = np.array([float(r["d"]) for r in rows[5:]])
    assert np.median(np.abs(d - 0.02)) < 0.02  # MJPG-compressed frames, still in the lane
    assert cv2.imread(str(png)).shape == (480, 640, 3)


def test_perceive_missing_video(tmp_path: Path) -> None:
    assert main(["perceive", "--video", str(tmp_path / "none.avi")]) == 2
