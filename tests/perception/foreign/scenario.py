"""World configurations: nominal values, and randomization one family at a time.

Families: ``geometry`` (map, lane and line widths, dashes), ``texture`` (materials, paint
colours and wear, floor, off-road tiles, clutter, room size), ``lighting`` (lamps, ambient,
shadows, exposure and auto-exposure, white balance, glare, blur, noise, gamma, JPEG),
``camera`` (image size, field of view, lens distortion, principal point, height, pitch,
roll, yaw, calibration error).
``make_config(seed, family)`` draws the named family (or all of them for ``"all"``, none for
``"none"``) from the seed and keeps the others nominal; each family has its own child seed,
so a family's draw does not depend on which others are drawn.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from .effects import Photometry
from .lens import Lens, Mount
from .texture import FLOORS, OFFROAD_TILES, Lamp, Look, Shadow
from .world import MAPS, RoadSpec

FAMILIES = ("geometry", "texture", "lighting", "camera")
CHOICES = (*FAMILIES, "all", "none")


@dataclass(frozen=True)
class Lighting:
    """The room's light. Lamp and shadow positions are fractions of the map's extent (x, y);
    lamp powers and the ambient light are rescaled when built so that the mean irradiance on
    the road is 1 (before shadows)."""

    lamps: tuple[Lamp, ...] = (Lamp(0.3, 0.4, 2.2, 1.0), Lamp(0.75, 0.6, 2.3, 0.8))
    ambient: tuple[float, float, float] = (0.4, 0.4, 0.4)
    gradient: tuple[float, float] = (0.0, 0.0)  # relative change per metre in X and Y
    wall_brightness: float = 0.55
    shadows: tuple[Shadow, ...] = ()


@dataclass(frozen=True)
class WorldConfig:
    """Everything that makes one held-out world (see the modules for the fields' units)."""

    seed: int
    family: str
    map_name: str = "loop3x4"
    road: RoadSpec = field(default_factory=RoadSpec)
    look: Look = field(default_factory=Look)
    lighting: Lighting = field(default_factory=Lighting)
    photo: Photometry = field(default_factory=Photometry)
    lens: Lens = field(default_factory=Lens)
    mount: Mount = field(default_factory=Mount)
    calib_error: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m height, deg pitch, deg roll
    wall_radius: float = 2.2  # m from the camera
    texel: float = 0.002  # m, finest floor texture
    ss: int = 2  # samples per pixel along each axis

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    def summary(self) -> dict[str, Any]:
        """The few numbers that most describe the world, for tables."""
        ln, m, r = self.lens, self.mount, self.road
        return {"map": self.map_name, "size": f"{ln.width}x{ln.height}",
                "hfov": round(ln.hfov_deg, 1), "beta": round(ln.beta, 2),
                "height": round(m.height, 3), "pitch": round(m.pitch_deg, 1),
                "lane": round(r.lane_width, 3), "white": round(r.white_width, 3),
                "yellow": round(r.yellow_width, 3), "yellow_hue": round(self.look.yellow_hsv[0], 1),
                "floor": self.look.floor, "exposure": round(self.photo.exposure, 2)}


def make_config(seed: int, family: str = "all") -> WorldConfig:
    """The world of ``seed`` with ``family`` randomized (``"all"``, ``"none"`` or one of
    ``FAMILIES``)."""
    if family not in CHOICES:
        raise ValueError(f"family must be one of {CHOICES}, got {family!r}")
    kids = np.random.SeedSequence(int(seed)).spawn(len(FAMILIES))
    rngs = {f: np.random.default_rng(k) for f, k in zip(FAMILIES, kids, strict=True)}
    cfg = WorldConfig(seed=int(seed), family=family)
    on = FAMILIES if family == "all" else ((family,) if family in FAMILIES else ())
    if "geometry" in on:
        cfg = _geometry(cfg, rngs["geometry"])
    if "texture" in on:
        cfg = _texture(cfg, rngs["texture"])
    if "lighting" in on:
        cfg = _lighting(cfg, rngs["lighting"])
    if "camera" in on:
        cfg = _camera(cfg, rngs["camera"])
    return cfg


def _geometry(cfg: WorldConfig, rng: np.random.Generator) -> WorldConfig:
    maps = sorted(MAPS)
    white, yellow = rng.uniform(0.045, 0.050), rng.uniform(0.024, 0.030)
    tile = 0.585
    lane_max = min(0.24, 0.5 * tile - 0.5 * yellow - white)
    on, off = rng.uniform(0.06, 0.10), rng.uniform(0.05, 0.10)
    road = RoadSpec(tile, rng.uniform(0.20, lane_max), white, yellow, on, off,
                    rng.uniform(0, on + off))
    return replace(cfg, map_name=maps[int(rng.integers(len(maps)))], road=road)


def _texture(cfg: WorldConfig, rng: np.random.Generator) -> WorldConfig:
    v = rng.uniform(25, 70)
    mat = tuple(float(np.clip(v + rng.uniform(-4, 4), 0, 255)) for _ in range(3))
    w = rng.uniform(200, 245)
    blue = rng.uniform(0, 12)
    white = (w - blue / 2, w - blue / 4, min(255.0, w + blue / 2))
    floor = FLOORS[int(rng.integers(len(FLOORS)))]
    floor_rgb = {
        "wood": (rng.uniform(110, 190), rng.uniform(75, 135), rng.uniform(40, 95)),
        "concrete": tuple([rng.uniform(110, 170)] * 3),
        "carpet": tuple(rng.uniform(50, 160, 3)),
        "grass": (rng.uniform(40, 90), rng.uniform(90, 150), rng.uniform(30, 70)),
        "mat": mat,
    }[floor]
    look = Look(
        mat_rgb=mat, mat_grain=rng.uniform(0.05, 0.2), mat_mottle=rng.uniform(0.03, 0.12),
        mat_specks=rng.uniform(0, 0.03), tile_jitter=rng.uniform(0, 0.1),
        seam_depth=rng.uniform(0.3, 0.9), white_rgb=white,
        yellow_hsv=(rng.uniform(36, 58), rng.uniform(0.65, 0.95), rng.uniform(0.75, 0.95)),
        yellow_hue_spread=rng.uniform(0, 5), paint_mottle=rng.uniform(0.02, 0.12),
        edge_rag=rng.uniform(0.0003, 0.0015), wear=rng.uniform(0, 0.12),
        gaps=rng.uniform(0, 0.04), floor=floor,
        floor_rgb=tuple(float(c) for c in floor_rgb),  # type: ignore[arg-type]
        offroad_tile=OFFROAD_TILES[int(rng.integers(len(OFFROAD_TILES)))],
        border_tiles=int(rng.integers(2)), clutter=int(rng.integers(0, 11)))
    return replace(cfg, look=look, wall_radius=rng.uniform(1.5, 3.0))


def _colour_temperature(rng: np.random.Generator, spread: float) -> tuple[float, float, float]:
    t = rng.uniform(-1, 1) * spread  # -1 warm .. +1 cool
    return (1.0 - 0.25 * t, 1.0, 1.0 + 0.3 * t)


def _lighting(cfg: WorldConfig, rng: np.random.Generator) -> WorldConfig:
    lamps = tuple(Lamp(rng.uniform(-0.2, 1.2), rng.uniform(-0.2, 1.2), rng.uniform(1.6, 2.8),
                       rng.uniform(0.4, 1.5), _colour_temperature(rng, 1.0))
                  for _ in range(int(rng.integers(1, 5))))
    a = rng.uniform(0.15, 0.6)
    amb = tuple(a * c for c in _colour_temperature(rng, 0.6))
    shadows = tuple(Shadow(rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0.1, 0.5),
                           rng.uniform(0.05, 0.3), rng.uniform(0, math.pi), rng.uniform(0.2, 0.7),
                           rng.uniform(0.02, 0.15), bool(rng.random() < 0.5))
                    for _ in range(int(rng.integers(0, 4))))
    light = Lighting(lamps, amb, (rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15)),  # type: ignore[arg-type]
                     rng.uniform(0.3, 0.9), shadows)
    photo = Photometry(
        exposure=float(math.exp(rng.uniform(math.log(0.6), math.log(1.6)))),
        auto_exposure=rng.uniform(0, 1), ae_target=rng.uniform(0.08, 0.2),
        exposure_wobble=rng.uniform(0, 0.1), exposure_period=rng.uniform(2, 10),
        white_balance=(rng.uniform(0.82, 1.18), 1.0, rng.uniform(0.82, 1.18)),
        saturation=rng.uniform(0.7, 1.3), vignetting=rng.uniform(0, 0.6),
        glare=rng.uniform(0, 1.0), glare_size=rng.uniform(0.6, 1.6), veil=rng.uniform(0, 0.04),
        exposure_time=rng.uniform(0.004, 0.03), defocus=rng.uniform(0.2, 1.3),
        read_noise=rng.uniform(0.002, 0.015), shot_noise=rng.uniform(0.001, 0.01),
        chroma_noise=rng.uniform(0, 1), gamma=rng.uniform(1.8, 2.6),
        jpeg_quality=int(rng.integers(40, 96)))
    return replace(cfg, lighting=light, photo=photo)


def _camera(cfg: WorldConfig, rng: np.random.Generator) -> WorldConfig:
    size = [(640, 480), (320, 240), (1280, 720)][int(rng.choice(3, p=[0.6, 0.2, 0.2]))]
    hfov = rng.uniform(70, 120)
    beta = float(np.clip(rng.uniform(0, 1) * (0.4 + (hfov - 70) / 60), 0, 1))
    for _ in range(50):  # a radial term that keeps the mapping monotonic
        try:
            lens = Lens(size[0], size[1], hfov, beta, rng.uniform(-0.03, 0.03),
                        rng.uniform(-0.002, 0.002), rng.uniform(-0.002, 0.002),
                        rng.uniform(-0.03, 0.03) * size[0], rng.uniform(-0.03, 0.03) * size[1],
                        rng.uniform(0.99, 1.01))
            break
        except ValueError:
            continue
    else:  # pragma: no cover
        lens = Lens(size[0], size[1], hfov, beta)
    mount = Mount(rng.uniform(0.08, 0.14), rng.uniform(10, 25), rng.uniform(-2, 2),
                  rng.uniform(-2, 2), rng.uniform(0.04, 0.10), rng.uniform(-0.01, 0.01))
    err = (rng.uniform(-0.004, 0.004), rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5))
    return replace(cfg, lens=lens, mount=mount, calib_error=err)
