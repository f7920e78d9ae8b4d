"""Driving videos of a held-out world, with ground truth and the robot's calibration files.

``build_scene(config)`` makes the world, its textures, the true camera, the calibration a
real robot would carry, the renderer and the imaging chain. ``drive`` makes a smooth weaving
drive along the right lane (a unicycle steered to follow a sum of sines in d; heading
continuous). ``write_video`` renders it to an MJPG ``.avi`` plus ``<name>_truth.csv``, whose
lane pose comes from the world's tile geometry (``World.lane_pose``), not from the drive.

Layout written by ``write_world`` for one world::

    DIR/config.json
    DIR/calibration/camera_intrinsic/<robot>.yaml
    DIR/calibration/camera_extrinsic/<robot>.yaml
    DIR/ccw.avi, DIR/ccw_truth.csv     (counter-clockwise: the outer lane)
    DIR/cw.avi,  DIR/cw_truth.csv      (clockwise: the inner lane)
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from .background import Panorama
from .effects import Imaging
from .lens import Calibration, CameraModel, calibrate, calibration_camera
from .render import Renderer
from .scenario import WorldConfig
from .texture import GroundTexture, Lamp, irradiance
from .world import World

FloatArray = NDArray[np.float64]
TRUTH_COLUMNS = ("frame", "t", "x", "y", "theta", "d", "phi", "curvature", "segment",
                 "to_boundary", "tile", "v", "omega")
ROBOT = "foreignbot"


@dataclass
class Scene:
    """A built world: geometry, true camera, calibration, renderer, imaging parameters."""

    config: WorldConfig
    world: World
    camera: CameraModel
    calibration: Calibration
    renderer: Renderer
    lamps: tuple[Lamp, ...]

    def imaging(self, rng: np.random.Generator) -> Imaging:
        return Imaging(self.camera, self.config.photo, self.lamps, rng)


def _rng(seed: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), *stream]))


def build_scene(cfg: WorldConfig) -> Scene:
    """Build everything of a world configuration (a few seconds: the floor texture)."""
    world = World(cfg.map_name, cfg.road)
    sx, sy = world.size
    li = cfg.lighting
    lamps = tuple(Lamp(lp.x * sx, lp.y * sy, lp.height, lp.power, lp.rgb) for lp in li.lamps)
    # normalize: mean irradiance over the road tiles = 1
    T = cfg.road.tile
    pts = np.array([((c + fx) * T, (r + fy) * T) for (r, c) in (t.cell for t in world.tiles)
                    for fx in np.linspace(0.1, 0.9, 5) for fy in np.linspace(0.1, 0.9, 5)],
                   np.float32)
    E = irradiance(pts[:, :1], pts[:, 1:], lamps, li.ambient, li.gradient)
    k = 1.0 / float(E.mean())
    lamps = tuple(Lamp(lp.x, lp.y, lp.height, lp.power * k, lp.rgb) for lp in lamps)
    ambient = tuple(a * k for a in li.ambient)
    shadows = tuple(replace(sh, x=sh.x * sx, y=sh.y * sy) for sh in li.shadows)
    ground = GroundTexture(world, cfg.look, lamps, ambient, li.gradient,  # type: ignore[arg-type]
                           _rng(cfg.seed, 1), res=cfg.texel, margin=cfg.wall_radius + 0.3,
                           shadows=shadows)
    camera = CameraModel(cfg.lens, cfg.mount)
    pano = Panorama(_rng(cfg.seed, 2), cfg.mount.height, cfg.wall_radius, li.wall_brightness)
    cal = calibrate(calibration_camera(camera, *cfg.calib_error), _rng(cfg.seed, 3))
    return Scene(cfg, world, camera, cal, Renderer(camera, ground, pano, ss=cfg.ss), lamps)


@dataclass
class Drive:
    """A drive sampled at the frame times (arrays of length n)."""

    t: FloatArray
    s: FloatArray  # m, lane arc length
    d: FloatArray  # m, as steered (the truth file recomputes it from the pose)
    phi: FloatArray  # rad
    v: FloatArray  # m/s, robot speed
    omega: FloatArray  # rad/s, yaw rate


def drive(world: World, direction: str, duration: float, fps: float, rng: np.random.Generator,
          d_max: float = 0.05, phi_max: float = 0.3, speed: tuple[float, float] = (0.2, 0.3),
          substeps: int = 10) -> Drive:
    """Weave along the right lane: d follows a random sum of two sines of the lane arc length
    (scaled until |d| reaches ``d_max`` or the slope reaches ``tan(phi_max)``), steered by a
    unicycle whose heading error relaxes to the one that follows it."""
    L = world.lane_length(direction)
    lam = (rng.uniform(1.2, 2.5), rng.uniform(0.35, 0.7))
    ph = rng.uniform(0, 2 * math.pi, 2)
    amp = np.array([1.0, rng.uniform(0.25, 0.6)])
    ss = np.linspace(0, 40.0, 20001)
    terms = list(zip(amp, lam, ph, strict=True))
    shape = sum(a * np.sin(2 * math.pi * ss / lm + p) for a, lm, p in terms)
    slope = sum(a * 2 * math.pi / lm * np.cos(2 * math.pi * ss / lm + p) for a, lm, p in terms)
    scale = min(d_max / np.abs(shape).max(), math.tan(phi_max) / np.abs(slope).max())
    terms = [(a * scale, lm, p) for a, lm, p in terms]

    def target(s: float) -> tuple[float, float]:
        d = sum(a * math.sin(2 * math.pi * s / lm + p) for a, lm, p in terms)
        dd = sum(a * 2 * math.pi / lm * math.cos(2 * math.pi * s / lm + p) for a, lm, p in terms)
        return d, dd

    pieces = world.lane_pieces(direction)
    ends = np.cumsum([p.length for p in pieces])
    kappas = [p.kappa for p in pieces]

    def kappa(s: float) -> float:
        return kappas[min(int(np.searchsorted(ends, s % L, side="right")), len(kappas) - 1)]

    v_mid, v_amp = 0.5 * (speed[0] + speed[1]), 0.5 * (speed[1] - speed[0])
    tv, pv = rng.uniform(6, 15), rng.uniform(0, 2 * math.pi)
    kp, kphi = 6.0, 25.0  # 1/m: lateral and heading gains of the steering
    s = rng.uniform(0, L)
    d, dd = target(s)
    phi = math.atan(dd)
    n = round(duration * fps)
    h = 1.0 / (fps * substeps)
    out = np.zeros((n, 6))
    t = 0.0
    for k in range(n):
        v = v_mid + v_amp * math.sin(2 * math.pi * t / tv + pv)
        kap = kappa(s)
        d_t, dd_t = target(s)
        phi_des = math.atan((dd_t + kp * (d_t - d)) / (1 - kap * d))
        dphi = kphi * v * (phi_des - phi)
        s_dot = v * math.cos(phi) / (1 - kap * d)
        out[k] = (t, s, d, phi, v, dphi + kap * s_dot)
        for _ in range(substeps):
            v = v_mid + v_amp * math.sin(2 * math.pi * t / tv + pv)
            kap = kappa(s)
            d_t, dd_t = target(s)
            phi_des = math.atan((dd_t + kp * (d_t - d)) / (1 - kap * d))
            s_dot = v * math.cos(phi) / (1 - kap * d)
            s, d, phi = (s + h * s_dot, d + h * v * math.sin(phi),
                         phi + h * kphi * v * (phi_des - phi))
            t += h
    return Drive(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 5])


def write_calibration(scene: Scene, directory: Path, robot: str = ROBOT) -> Path:
    """Write the calibration files atomically (several writers may race on one world)."""
    tmp = Path(tempfile.mkdtemp(prefix=".cal", dir=directory))
    scene.calibration.write(tmp, robot)
    root = directory / "calibration"
    for sub in ("camera_intrinsic", "camera_extrinsic"):
        (root / sub).mkdir(parents=True, exist_ok=True)
        os.replace(tmp / sub / f"{robot}.yaml", root / sub / f"{robot}.yaml")
        (tmp / sub).rmdir()
    tmp.rmdir()
    return root


def write_video(scene: Scene, direction: str, directory: Path, duration: float = 60.0,
                fps: float = 20.0, robot: str = ROBOT,
                speed: tuple[float, float] = (0.2, 0.3)) -> tuple[Path, Path]:
    """Render one direction's drive (speed varying within ``speed``, m/s); returns (video,
    truth CSV)."""
    directory.mkdir(parents=True, exist_ok=True)
    seed = scene.config.seed
    k = ("ccw", "cw").index(direction)
    dr = drive(scene.world, direction, duration, fps, _rng(seed, 4, k), speed=speed)
    imaging = scene.imaging(_rng(seed, 5, k))
    lens = scene.camera.lens
    video, truth = directory / f"{direction}.avi", directory / f"{direction}_truth.csv"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps,
                         (lens.width, lens.height))
    if not vw.isOpened():
        raise RuntimeError(f"cannot write {video}")
    vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 90)
    with truth.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRUTH_COLUMNS)
        for i in range(len(dr.t)):
            x, y, th = scene.world.pose_at(dr.s[i], dr.d[i], dr.phi[i], direction)
            lp = scene.world.lane_pose(x, y, th, direction)
            frame = imaging.apply(scene.renderer.render(x, y, th), (x, y, th), dr.v[i],
                                  dr.omega[i], dr.t[i])
            vw.write(frame)
            w.writerow([i, f"{dr.t[i]:.4f}", f"{x:.5f}", f"{y:.5f}", f"{th:.5f}", f"{lp.d:.5f}",
                        f"{lp.phi:.5f}", f"{lp.curvature:.4f}", lp.segment,
                        f"{lp.to_boundary:.4f}", lp.tile_index, f"{dr.v[i]:.4f}",
                        f"{dr.omega[i]:.4f}"])
    vw.release()
    return video, truth


def write_world(cfg: WorldConfig, directory: str | Path, duration: float = 60.0,
                fps: float = 20.0, directions: tuple[str, ...] = ("ccw", "cw"),
                robot: str = ROBOT) -> list[tuple[Path, Path]]:
    """Build a world and write its calibration, configuration and one video per direction."""
    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    scene = build_scene(cfg)
    write_calibration(scene, root, robot)
    (root / "config.json").write_text(cfg.to_json(), encoding="utf-8")
    return [write_video(scene, d, root, duration, fps, robot) for d in directions]
