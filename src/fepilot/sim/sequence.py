"""Continuous driving sequences through a world: camera frames with their ground truth.

``drive_sequence(world, duration, direction, rng)`` drives a robot around the loop at a
constant speed along its lane, weaving smoothly within +-5 cm and +-0.3 rad of the right-lane centre
line (a random sum of three sinusoids of d; the heading is the direction of motion, so the
motion is a unicycle's), and yields each frame (rendered with the world's per-frame effects
and motion blur) with its ``FrameTruth`` from ``Track.lane_pose``. ``write_sequence`` writes
one to a directory: a video (lossless FFV1 by default), ``truth.csv``, a Duckietown
calibration directory of the camera *as reported* (``calibration/camera_intrinsic/<robot>.yaml``
and ``camera_extrinsic/<robot>.yaml``) and ``world.json`` with everything drawn.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.sim.track import Track, wrap_angle

if TYPE_CHECKING:
    from fepilot.sim.randomize import World

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame.

    Attributes
    ----------
    frame : int
    t : float
        Time, s (frame / fps).
    x, y, theta : float
        World pose, m and rad.
    d, phi, curvature, segment, s : float, float, float, str, float
        ``Track.lane_pose`` of the pose (m, rad, 1/m, "straight"/"curve", m).
    v, omega : float
        The robot's speed and yaw rate at the frame (central differences), m/s and rad/s:
        the odometry an estimator would get, and the motion of the motion blur.
    """

    frame: int
    t: float
    x: float
    y: float
    theta: float
    d: float
    phi: float
    curvature: float
    segment: str
    s: float
    v: float
    omega: float


@dataclass(frozen=True)
class SequenceFiles:
    """What ``write_sequence`` wrote (paths inside ``directory``)."""

    directory: Path
    video: Path
    truth: Path
    calibration: Path
    world: Path
    frames: int


def weave_path(track: Track, n: int, rng: np.random.Generator, *, fps: float = 20.0,
               speed: float = 0.2, d_max: float = 0.05, phi_max: float = 0.3
               ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Poses (n, 3) of a weaving drive, and its speed (n,) and yaw rate (n,).

    Starts at a random station of a loop and advances so that the right-lane centre line
    is covered at ``speed``. d(s) is a sum of three sinusoids with random phases and
    amplitudes whose sum is 0.6-1.0 ``d_max`` (a bound of |d|); the heading follows the
    path's tangent, and the wavelengths (0.5-2 m before scaling) are scaled so that the
    largest |phi| of the drive comes nearest a drawn 0.6-1.0 ``phi_max``, never above it.
    """
    if n < 1 or not (fps > 0 and speed > 0 and d_max >= 0 and phi_max > 0):
        raise ValueError("weave_path needs n >= 1, fps > 0, speed > 0, d_max >= 0, phi_max > 0")
    dt = 1.0 / fps
    off = track.geometry.lane_offset
    s = np.empty(n)
    s[0] = float(rng.uniform(0.0, track.length)) if track.closed else 0.05
    for k in range(1, n):  # the lane centre line (offset `off`) advances at `speed`
        i = int(np.searchsorted(track.s0, s[k - 1] % track.length, side="right") - 1)
        s[k] = s[k - 1] + speed * dt / (1.0 - off * float(track.k[max(i, 0)]))
    s0 = float(s[0])
    wavelengths = rng.uniform(0.5, 2.0, 3)
    amps, phases = rng.uniform(0.3, 1.0, 3), rng.uniform(0.0, 2 * np.pi, 3)
    d_amp = float(rng.uniform(0.6, 1.0)) * d_max
    phi_goal = float(rng.uniform(0.6, 1.0)) * phi_max
    h = 1e-4  # m of station, for the tangent

    def path(st: FloatArray, wl: FloatArray, scale: float) -> tuple[FloatArray, FloatArray]:
        def d_of(x: FloatArray) -> FloatArray:
            return scale * np.asarray(
                np.sum(amps * np.sin(2 * np.pi * (x[:, None] - s0) / wl + phases), axis=1))

        xy, _ = track.centre_point(st, off + d_of(st))
        ahead, _ = track.centre_point(st + h, off + d_of(st + h))
        behind, _ = track.centre_point(st - h, off + d_of(st - h))
        return xy, np.arctan2(ahead[:, 1] - behind[:, 1], ahead[:, 0] - behind[:, 0])

    # |d| <= d_amp whatever the phases; the wavelengths' scale is the one (of a geometric
    # grid) whose largest |phi| over the drive comes nearest phi_goal without passing phi_max
    scale = d_amp / float(np.sum(amps))
    grid = np.concatenate([s, np.linspace(float(s[0]), float(s[-1]),
                                          max(int((s[-1] - s[0]) / 0.002), 2) + 1)])
    best, best_c = math.inf, 8.0
    for c in np.geomspace(0.25, 8.0, 41):
        gxy, gth = path(grid, wavelengths * c, scale)
        worst = float(np.max(np.abs(track.lane_pose(gxy[:, 0], gxy[:, 1], gth).phi)))
        if worst <= phi_max and abs(worst - phi_goal) < best:
            best, best_c = abs(worst - phi_goal), float(c)
    wavelengths = wavelengths * best_c
    xy, theta = path(s, wavelengths, scale)
    poses = np.column_stack([xy, theta])
    if n == 1:
        return poses, np.array([speed]), np.zeros(1)
    step = np.hypot(*np.diff(xy, axis=0).T) / dt  # (n - 1,)
    turn = np.asarray(wrap_angle(np.diff(theta))) / dt
    v = np.concatenate([[step[0]], 0.5 * (step[1:] + step[:-1]), [step[-1]]])
    omega = np.concatenate([[turn[0]], 0.5 * (turn[1:] + turn[:-1]), [turn[-1]]])
    return poses, v, omega


def _direction(world: World, direction: str | None) -> Track:
    if direction is None:
        return world.track
    if direction not in ("ccw", "cw"):
        raise ValueError(f"direction must be 'ccw', 'cw' or None, got {direction!r}")
    return world.track_for(direction == "cw")


def drive_sequence(world: World, duration: float, direction: str | None = None,
                   rng: np.random.Generator | None = None, *, fps: float = 20.0,
                   speed: float = 0.2, d_max: float = 0.05, phi_max: float = 0.3,
                   effects: bool = True) -> Iterator[tuple[NDArray[np.uint8], FrameTruth]]:
    """Frames and ground truth of a weaving drive of ``duration`` s (see the module docstring).

    Parameters
    ----------
    world : World
    duration : float
        Seconds; round(duration * fps) frames.
    direction : "ccw", "cw" or None
        Around the loop counter-clockwise (right lane outside) or clockwise; None: the
        world's own direction.
    rng : numpy.random.Generator, optional
        The path and the frames' effects (two generators seeded from it); default seed 0.
    fps, speed, d_max, phi_max : float
        Frame rate (1/s), speed along the lane's centre line (m/s), weave bounds (m, rad).
    effects : bool
        Draw per-frame effects and motion blur (else clean frames, room lighting only).
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive, got {duration!r}")
    track = _direction(world, direction)
    rng = rng if rng is not None else np.random.default_rng(0)
    path_seed, fx_seed = (int(v) for v in rng.integers(0, 2**63 - 1, size=2))
    n = max(1, round(duration * fps))
    poses, v, omega = weave_path(track, n, np.random.default_rng(path_seed), fps=fps,
                                 speed=speed, d_max=d_max, phi_max=phi_max)
    fx_rng = np.random.default_rng(fx_seed)
    for k in range(n):
        x, y, th = (float(c) for c in poses[k])
        lp = track.lane_pose(x, y, th)
        truth = FrameTruth(k, k / fps, x, y, th, float(lp.d), float(lp.phi),
                           float(lp.curvature), str(lp.segment), float(lp.s), float(v[k]),
                           float(omega[k]))
        frame = (world.render(x, y, th, fx_rng, motion=(truth.v, truth.omega)) if effects
                 else world.render(x, y, th))
        yield frame, truth


def write_sequence(world: World, directory: str | Path, duration: float,
                   direction: str | None = None, rng: np.random.Generator | None = None, *,
                   robot: str = "sim", fps: float = 20.0, speed: float = 0.2,
                   video: str = "video.avi", effects: bool = True) -> SequenceFiles:
    """Write a ``drive_sequence`` to ``directory`` (created; files of the same names replaced).

    ``video`` ending in ``.avi`` is written losslessly (FFV1), ``.mp4`` with MPEG-4 (lossy);
    a name without a suffix is a folder of PNG frames (``000000.png``, ...). The calibration
    written is ``world.reported`` (what an estimator is given); ``world.json`` holds
    ``world.to_dict()`` (the true camera too) and the sequence's settings.
    """
    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    out_video = root / video
    suffix = out_video.suffix.lower()
    if suffix not in ("", ".avi", ".mp4"):
        raise ValueError(f"video must end in .avi or .mp4, or have no suffix, got {video!r}")
    calib = root / "calibration"
    world.reported.to_duckietown(calib, robot)
    writer = None
    n = 0
    truth_path = root / "truth.csv"
    names = [f.name for f in fields(FrameTruth)]
    with open(truth_path, "w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(names)
        try:
            for frame, truth in drive_sequence(world, duration, direction, rng, fps=fps,
                                               speed=speed, effects=effects):
                if suffix == "":
                    out_video.mkdir(exist_ok=True)
                    cv2.imwrite(str(out_video / f"{truth.frame:06d}.png"), frame)
                else:
                    if writer is None:
                        fourcc = cv2.VideoWriter.fourcc(*("FFV1" if suffix == ".avi" else "mp4v"))
                        writer = cv2.VideoWriter(str(out_video), fourcc, fps,
                                                 (frame.shape[1], frame.shape[0]))
                        if not writer.isOpened():
                            raise RuntimeError(f"cannot write the video {out_video}")
                    writer.write(frame)
                out.writerow([_cell(v) for v in asdict(truth).values()])
                n += 1
        finally:
            if writer is not None:
                writer.release()
    info: dict[str, Any] = world.to_dict()
    info["sequence"] = {"duration": duration, "direction": direction, "fps": fps,
                        "speed": speed, "frames": n, "robot": robot, "effects": effects,
                        "video": video}
    world_path = root / "world.json"
    world_path.write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
    return SequenceFiles(root, out_video, truth_path, calib, world_path, n)


def _cell(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)
