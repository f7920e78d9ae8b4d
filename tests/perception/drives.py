"""The drives the perception tests and ``benchmarks/eval_perception_randomized.py`` measure.

Each returns one row per frame, (curve, d error, phi error, known): curve is 1.0 on a curve,
the errors are estimate minus the track's own lane pose (m, rad), known the estimate's flag.
"""

from __future__ import annotations

import numpy as np

from fepilot.perception.estimator import LanePoseEstimator
from fepilot.sim.camera import Camera
from fepilot.sim.randomize import Randomization, draw_world
from fepilot.sim.track import Track, wrap_angle


def plain_video_errors(ranges: Randomization, seeds: tuple[int, ...],
                       frames: int) -> np.ndarray:
    """Worlds drawn from ``ranges`` (one per seed), both directions: a plain video (no
    odometry), weaving +-5 cm / +-0.3 rad at 0.22 m/s, 20 frames/s; the estimator gets the
    *reported* calibration and the default lane geometry."""
    rows = []
    for seed in seeds:
        world = draw_world(np.random.default_rng(seed), ranges)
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


def odometry_drive_errors(frames: int = 1000) -> np.ndarray:
    """The default world's loop with odometry: 20 fps, 0.2 m/s, weaving d = 4 cm, phi = 0.25
    rad, the camera's default effects (random lighting, blur, noise)."""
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
