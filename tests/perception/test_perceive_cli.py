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


def test_perceive_with_a_geometry_file(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    tr = Track.loop()
    cam = Camera()
    video = tmp_path / "drive.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 20.0, (640, 480))
    for i in range(20):
        vw.write(cam.render(tr, *tr.pose_at(0.01 * i, -0.03, 0.0)))
    vw.release()
    geo = tmp_path / "lane.toml"
    geo.write_text("lane_width = 0.21\nwhite_width = 0.048\nyellow_width = 0.024\n"
                   "corner_radius = 0.30\n")
    out = tmp_path / "pose.csv"
    assert main(["perceive", "--video", str(video), "--geometry", str(geo), "--fps", "20",
                 "--out", str(out), "--no-progress"]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [float(r["t"]) for r in rows[:3]] == [0.0, 0.05, 0.1]  # --fps sets the time step
    assert np.median(np.abs([float(r["d"]) + 0.03 for r in rows[5:]])) < 0.02
    known = sum(int(r["known"]) for r in rows)
    said = capsys.readouterr().out
    assert f"20 frames, lane pose known in {known} " in said
    # 20 frames: too few to move the pitch; the lane width given is kept (no search)
    assert "camera pitch corrected by +0.0 deg, lane width 0.210 m" in said
    assert main(["perceive", "--video", str(video), "--pitch-search", "nan"]) == 2
    assert "--pitch-search" in capsys.readouterr().err
    assert main(["perceive", "--video", str(video), "--lane-width-search", "-1"]) == 2
    assert "--lane-width-search" in capsys.readouterr().err
    geo.write_text("lane_width = 0.21\nlane_widht = 0.2\n")  # a typo is named
    assert main(["perceive", "--video", str(video), "--geometry", str(geo)]) == 2
    assert "lane_widht" in capsys.readouterr().err
