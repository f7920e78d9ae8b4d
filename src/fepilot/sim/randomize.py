"""Domain randomization of the simulated world: what varies between Duckietown mats, cameras and
rooms (per episode, a "world") and between camera frames.

``Randomization`` holds the ranges, one field per quantity, each in one family:

- ``geometry``: lane, tape and dash sizes, the painted yellow line's offset from the geometric
  centre, the other lane's line, corner radius, quarter-discs in the corners, direction;
- ``camera``: height, pitch, field of view, lens distortion, principal point, mount offset, yaw
  and roll, frame size, and the error of the calibration reported to the estimator;
- ``texture``: the mat (colour, multi-scale noise, grain, specks, tile seams), tape colours
  and wear, the surroundings (grass, floor, wood, carpet; blobs), the background (wall, sky);
- ``lighting``: the room's exposure and white balance, and per frame exposure, white
  balance, gain, colour cast, offset and glare;
- ``effects``: per frame defocus blur, motion blur, sensor noise, JPEG compression.

``TRAIN`` and ``HELD_OUT`` (wider in every family) are the named ranges, ``NOMINAL`` the
simulator's defaults (no randomization); ``ranges.only("camera")`` keeps one family and puts
the others at nominal. ``draw_world(rng, ranges)`` draws a ``World``: track, painted mat,
true and reported camera, appearance and the per-frame effect drawer; ``World.render`` gives
the BGR frame of a pose. See docs/simulator.md, "Randomized worlds".
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.core.config import check_keys
from fepilot.rover.camera import CameraCalibration
from fepilot.sim.camera import Appearance, Camera, Effects
from fepilot.sim.frame_effects import FrameEffects, FrameRanges
from fepilot.sim.lens import CameraSpec, focal_for_fov, lens_covers_image
from fepilot.sim.paint import Mat, Paint
from fepilot.sim.surface import (
    BACKGROUNDS,
    SURROUNDINGS,
    Look,
    background_panorama,
    build_world_texture,
    hsv_to_bgr,
)
from fepilot.sim.track import Track, TrackGeometry

Range = tuple[float, float]
FAMILIES = ("geometry", "camera", "texture", "lighting", "effects")
#: Seeds of the held-out worlds for reports (``draw_world(np.random.default_rng(s), HELD_OUT)``).
HELD_OUT_SEEDS = (1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007)

_DEFAULT_HFOV = CameraSpec().hfov_deg()  # the default camera's field of view, about 106 deg


def _m(family: str, held_out: Any, nominal: Any) -> dict[str, Any]:
    """A field's metadata: its family, held-out and nominal value (the default is TRAIN's)."""
    return {"family": family, "held_out": held_out, "nominal": nominal}


def _c(v: float) -> Range:
    return (v, v)


@dataclass(frozen=True)
class Randomization:
    """Ranges (lo, hi) drawn uniformly, probabilities, and choices of a randomized world.

    The defaults are ``TRAIN``. Lengths in metres, angles in degrees, colours as noted.
    Probabilities are per world, except ``glare_prob`` (per frame). Counts are ranges drawn
    as rounded uniform numbers. Each field's family, held-out and nominal value are in its
    ``metadata``; docs/simulator.md lists them all.
    """

    # geometry: the track and how it is painted (per world)
    lane_width: Range = field(default=(0.20, 0.24),
                              metadata=_m("geometry", (0.19, 0.25), _c(0.21)))
    white_width: Range = field(default=(0.04, 0.05),
                               metadata=_m("geometry", (0.035, 0.055), _c(0.048)))
    yellow_width: Range = field(default=(0.025, 0.03),
                                metadata=_m("geometry", (0.02, 0.035), _c(0.024)))
    dash_on: Range = field(default=(0.05, 0.11),
                           metadata=_m("geometry", (0.04, 0.13), _c(0.1)))
    dash_off: Range = field(default=(0.025, 0.11),
                            metadata=_m("geometry", (0.02, 0.13), _c(0.1)))
    dash_phase: Range = field(default=(0.0, 1.0),
                              metadata=_m("geometry", (0.0, 1.0), _c(0.0)))  # of a period
    yellow_offset: Range = field(default=(-0.005, 0.005),
                                 metadata=_m("geometry", (-0.008, 0.008), _c(0.0)))
    other_lane_offset: Range = field(default=(-0.01, 0.01),
                                     metadata=_m("geometry", (-0.015, 0.015), _c(0.0)))
    other_white_width: Range = field(default=(0.04, 0.05),
                                     metadata=_m("geometry", (0.035, 0.055), _c(0.048)))
    corner_radius: Range = field(default=(0.28, 0.31),
                                 metadata=_m("geometry", (0.27, 0.33), _c(0.30)))
    inner_disc_prob: float = field(default=0.5,
                                   metadata=_m("geometry", 0.5, 0.0))
    clockwise_prob: float = field(default=0.5,
                                  metadata=_m("geometry", 0.5, 0.0))
    # camera: the true camera (per world)
    cam_height: Range = field(default=(0.08, 0.14),
                              metadata=_m("camera", (0.07, 0.16), _c(0.10)))
    pitch_deg: Range = field(default=(10.0, 25.0),
                             metadata=_m("camera", (8.0, 28.0), _c(20.0)))
    hfov_deg: Range = field(default=(70.0, 120.0),
                            metadata=_m("camera", (65.0, 130.0), _c(_DEFAULT_HFOV)))
    k1: Range = field(default=(-0.25, -0.05),
                      metadata=_m("camera", (-0.32, 0.0), _c(-0.18)))
    k2: Range = field(default=(0.0, 0.05),
                      metadata=_m("camera", (0.0, 0.08), _c(0.03)))
    tangential: Range = field(default=(-0.002, 0.002),
                              metadata=_m("camera", (-0.004, 0.004), _c(0.0)))  # p1, p2
    principal_shift: Range = field(default=(-0.02, 0.02),
                                   metadata=_m("camera", (-0.03, 0.03), _c(0.0)))  # of W, H
    cam_x_offset: Range = field(default=(0.06, 0.08),
                                metadata=_m("camera", (0.05, 0.09), _c(0.07)))
    yaw_deg: Range = field(default=(-2.0, 2.0),
                           metadata=_m("camera", (-3.0, 3.0), _c(0.0)))
    roll_deg: Range = field(default=(-2.0, 2.0),
                            metadata=_m("camera", (-3.0, 3.0), _c(0.0)))
    frame_sizes: tuple[tuple[int, int], ...] = field(
        default=((640, 480), (320, 240), (480, 360)),
        metadata=_m("camera", ((640, 480), (320, 240), (480, 360), (800, 600), (640, 360)),
                    ((640, 480),)))
    # camera: the calibration reported to the estimator minus the truth (per world)
    height_error: Range = field(default=(-0.005, 0.005),
                                metadata=_m("camera", (-0.008, 0.008), _c(0.0)))
    pitch_error_deg: Range = field(default=(-1.0, 1.0),
                                   metadata=_m("camera", (-1.5, 1.5), _c(0.0)))
    focal_error: Range = field(default=(-0.03, 0.03),
                               metadata=_m("camera", (-0.05, 0.05), _c(0.0)))  # relative
    yaw_error_deg: Range = field(default=(-0.5, 0.5),
                                 metadata=_m("camera", (-1.0, 1.0), _c(0.0)))
    roll_error_deg: Range = field(default=(-0.5, 0.5),
                                  metadata=_m("camera", (-1.0, 1.0), _c(0.0)))
    k1_error: Range = field(default=(-0.02, 0.02),
                            metadata=_m("camera", (-0.04, 0.04), _c(0.0)))
    # texture: mat, tape, surroundings, background (per world); colours in grey levels
    road_grey: Range = field(default=(25.0, 60.0),
                             metadata=_m("texture", (15.0, 75.0), _c(44.0)))
    road_tint: Range = field(default=(-0.1, 0.1),
                             metadata=_m("texture", (-0.15, 0.15), _c(0.0)))  # per channel
    mottle: Range = field(default=(2.0, 10.0),
                          metadata=_m("texture", (0.0, 16.0), _c(5.0)))
    grain: Range = field(default=(0.0, 5.0),
                         metadata=_m("texture", (0.0, 9.0), _c(0.0)))
    specks: Range = field(default=(0.0, 0.003),
                          metadata=_m("texture", (0.0, 0.008), _c(0.0)))  # of the texels
    seams: Range = field(default=(0.0, 12.0),
                         metadata=_m("texture", (0.0, 20.0), _c(0.0)))
    yellow_hue: Range = field(default=(17.0, 30.0),
                              metadata=_m("texture", (13.0, 34.0), _c(24.0)))  # OpenCV, deg/2
    yellow_sat: Range = field(default=(0.65, 1.0),
                              metadata=_m("texture", (0.5, 1.0), _c(0.87)))
    yellow_val: Range = field(default=(0.75, 1.0),
                              metadata=_m("texture", (0.6, 1.0), _c(0.93)))
    white_grey: Range = field(default=(190.0, 240.0),
                              metadata=_m("texture", (170.0, 250.0), _c(228.0)))
    white_tint: Range = field(default=(-0.06, 0.06),
                              metadata=_m("texture", (-0.1, 0.1), _c(0.0)))  # + bluish
    wear_gaps: Range = field(default=(0.0, 0.04),
                             metadata=_m("texture", (0.0, 0.08), _c(0.0)))
    wear_ragged: Range = field(default=(0.0, 0.0015),
                               metadata=_m("texture", (0.0, 0.0025), _c(0.0)))
    wear_fade: Range = field(default=(0.0, 0.35),
                             metadata=_m("texture", (0.0, 0.55), _c(0.0)))
    road_margin: Range = field(default=(0.03, 0.25),
                               metadata=_m("texture", (0.02, 0.35), _c(0.12)))
    surroundings: tuple[str, ...] = field(default=("grass", "floor", "wood"),
                                          metadata=_m("texture", SURROUNDINGS, ("floor",)))
    surround_value: Range = field(default=(0.3, 0.8),
                                  metadata=_m("texture", (0.2, 0.9), _c(0.49)))
    blobs: Range = field(default=(0.0, 6.0),
                         metadata=_m("texture", (0.0, 12.0), _c(0.0)))
    backgrounds: tuple[str, ...] = field(default=BACKGROUNDS,
                                         metadata=_m("texture", BACKGROUNDS, ("wall",)))
    wall_grey: Range = field(default=(90.0, 210.0),
                             metadata=_m("texture", (60.0, 235.0), _c(144.0)))
    wall_tint: Range = field(default=(-0.1, 0.1),
                             metadata=_m("texture", (-0.15, 0.15), _c(0.0)))
    panels: Range = field(default=(0.0, 5.0),
                          metadata=_m("texture", (0.0, 9.0), _c(0.0)))
    max_range: Range = field(default=(2.0, 3.5),
                             metadata=_m("texture", (1.5, 4.0), _c(3.0)))
    # lighting: the room (per world) and each frame
    room_ev: Range = field(default=(-0.7, 0.5),
                           metadata=_m("lighting", (-1.0, 0.8), _c(0.0)))
    room_temp: Range = field(default=(-0.12, 0.12),
                             metadata=_m("lighting", (-0.2, 0.2), _c(0.0)))
    room_tint: Range = field(default=(-0.04, 0.04),
                             metadata=_m("lighting", (-0.07, 0.07), _c(0.0)))
    exposure_ev: Range = field(default=(-0.2, 0.2),
                               metadata=_m("lighting", (-0.35, 0.35), _c(0.0)))
    wb_jitter: Range = field(default=(-0.03, 0.03),
                             metadata=_m("lighting", (-0.05, 0.05), _c(0.0)))
    gain: Range = field(default=(0.6, 1.4),
                        metadata=_m("lighting", (0.5, 1.6), _c(1.0)))
    cast: Range = field(default=(-0.08, 0.08),
                        metadata=_m("lighting", (-0.12, 0.12), _c(0.0)))
    bias: Range = field(default=(-12.0, 12.0),
                        metadata=_m("lighting", (-18.0, 18.0), _c(0.0)))
    glare_prob: float = field(default=0.3,
                              metadata=_m("lighting", 0.5, 0.0))
    glare_strength: Range = field(default=(60.0, 200.0),
                                  metadata=_m("lighting", (60.0, 255.0), _c(0.0)))
    glare_size: Range = field(default=(0.03, 0.12),
                              metadata=_m("lighting", (0.02, 0.2), _c(0.0)))  # of the width
    # effects: each frame
    blur_sigma: Range = field(default=(0.0, 1.2),
                              metadata=_m("effects", (0.0, 1.8), _c(0.0)))
    noise_sigma: Range = field(default=(0.0, 6.0),
                               metadata=_m("effects", (0.0, 10.0), _c(0.0)))
    jpeg_quality: Range = field(default=(40.0, 95.0),
                                metadata=_m("effects", (20.0, 95.0), _c(100.0)))
    exposure_time: Range = field(default=(0.005, 0.02),
                                 metadata=_m("effects", (0.0, 0.033), _c(0.0)))  # s

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("surroundings", "backgrounds"):
                allowed = SURROUNDINGS if f.name == "surroundings" else BACKGROUNDS
                if not v or any(c not in allowed for c in v) or isinstance(v, str):
                    raise ValueError(f"Randomization.{f.name} must be a non-empty list of "
                                     f"{allowed}, got {v!r}")
            elif f.name == "frame_sizes":
                if not v or not all(len(s) == 2 and all(isinstance(n, int) and 32 <= n <= 4096
                                                        for n in s) for s in v):
                    raise ValueError("Randomization.frame_sizes must be (width, height) pairs "
                                     "of integers in [32, 4096]")
            elif f.name.endswith("_prob"):
                if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                    raise ValueError(f"Randomization.{f.name} must be in [0, 1], got {v!r}")
            else:
                if not (isinstance(v, tuple) and len(v) == 2
                        and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
                        and v[0] <= v[1]):
                    raise ValueError(f"Randomization.{f.name} must be a (lo, hi) pair of finite "
                                     f"numbers with lo <= hi, got {v!r}")
                lo, hi = _LIMITS.get(f.name, (-math.inf, math.inf))
                if v[0] < lo or v[1] > hi:
                    raise ValueError(f"Randomization.{f.name} must lie in [{lo}, {hi}], got {v!r}")

    # ------------------------------------------------------------------ presets and families
    @classmethod
    def preset(cls, name: str) -> Randomization:
        """``"train"``, ``"held_out"`` or ``"nominal"``."""
        if name not in ("train", "held_out", "nominal"):
            raise ValueError(f"unknown Randomization preset {name!r}; "
                             "known: train, held_out, nominal")
        if name == "train":
            return cls()
        return cls(**{f.name: f.metadata[name] for f in fields(cls)})

    @staticmethod
    def family_of(name: str) -> str:
        """The family of field ``name``."""
        for f in fields(Randomization):
            if f.name == name:
                return str(f.metadata["family"])
        raise ValueError(f"unknown Randomization field {name!r}")

    def only(self, *families: str) -> Randomization:
        """These families' ranges, every other family at nominal."""
        for fam in families:
            if fam not in FAMILIES:
                raise ValueError(f"unknown randomization family {fam!r}; known: {FAMILIES}")
        return replace(self, **{f.name: f.metadata["nominal"] for f in fields(self)
                                if f.metadata["family"] not in families})

    def is_nominal(self, family: str) -> bool:
        """Whether every field of ``family`` is at its nominal value."""
        if family not in FAMILIES:
            raise ValueError(f"unknown randomization family {family!r}; known: {FAMILIES}")
        return all(getattr(self, f.name) == f.metadata["nominal"] for f in fields(self)
                   if f.metadata["family"] == family)

    def contains(self, other: Randomization) -> bool:
        """Whether every range of ``other`` lies inside this one's, every choice of ``other``
        is one of this one's, and no probability of ``other`` is higher."""
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if f.name in ("surroundings", "backgrounds", "frame_sizes"):
                if not set(b) <= set(a):
                    return False
            elif f.name.endswith("_prob"):
                if b > a:
                    return False
            elif not (a[0] <= b[0] and b[1] <= a[1]):
                return False
        return True

    def frame_ranges(self) -> FrameRanges:
        """The per-frame part (lighting and effects) for ``FrameEffects``."""
        return FrameRanges(**{f.name: getattr(self, f.name) for f in fields(FrameRanges)})

    # ------------------------------------------------------------------ loading and saving
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Randomization:
        """Build from a mapping of field values (lists for pairs); an unknown key is an error
        that names it. ``preset`` (default ``"train"``) is the base for missing fields;
        ``only`` (a list of families) then keeps those families only."""
        check_keys(cls.__name__, data, [f.name for f in fields(cls)] + ["preset", "only"])
        base = cls.preset(str(data.get("preset", "train")))
        values: dict[str, Any] = {}
        for key, v in data.items():
            if key in ("preset", "only"):
                continue
            if key == "frame_sizes":
                values[key] = tuple(tuple(s) for s in v)
            elif isinstance(v, list):
                values[key] = tuple(v)
            else:
                values[key] = v
        out = replace(base, **values)
        if "only" in data:
            only = data["only"]
            out = out.only(*([only] if isinstance(only, str) else only))
        return out

    @classmethod
    def from_toml(cls, text: str) -> Randomization:
        """Parse TOML text (keys as ``from_dict``)."""
        return cls.from_dict(tomllib.loads(text))

    @classmethod
    def load(cls, path: str | Path) -> Randomization:
        """Read a TOML file (keys as ``from_dict``)."""
        p = Path(path)
        try:
            return cls.from_toml(p.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, ValueError) as exc:
            raise ValueError(f"{p}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form: every field, pairs as lists."""
        def plain(v: Any) -> Any:
            return [plain(x) for x in v] if isinstance(v, tuple) else v

        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}

    def to_toml(self) -> str:
        """TOML text that ``from_toml`` reads back to an equal object."""
        def value(v: Any) -> str:
            if isinstance(v, list):
                return "[" + ", ".join(value(x) for x in v) + "]"
            if isinstance(v, str):
                return f'"{v}"'
            return repr(v)

        return "".join(f"{k} = {value(v)}\n" for k, v in self.to_dict().items())


#: physical limits of the ranges
_LIMITS: dict[str, tuple[float, float]] = {
    "lane_width": (0.05, 1.0), "white_width": (0.005, 0.2), "yellow_width": (0.005, 0.2),
    "dash_on": (0.005, 2.0), "dash_off": (0.005, 2.0), "dash_phase": (0.0, 1.0),
    "other_white_width": (0.005, 0.2), "corner_radius": (0.05, 5.0),
    "cam_height": (0.01, 2.0), "pitch_deg": (0.5, 80.0), "hfov_deg": (20.0, 160.0),
    "principal_shift": (-0.2, 0.2), "focal_error": (-0.5, 0.5), "road_grey": (0.0, 255.0),
    "road_tint": (-0.9, 0.9), "mottle": (0.0, 100.0), "grain": (0.0, 100.0),
    "specks": (0.0, 0.2), "seams": (0.0, 255.0), "yellow_hue": (0.0, 180.0),
    "yellow_sat": (0.0, 1.0), "yellow_val": (0.0, 1.0), "white_grey": (0.0, 255.0),
    "white_tint": (-0.9, 0.9), "wear_gaps": (0.0, 0.9), "wear_ragged": (0.0, 0.02),
    "wear_fade": (0.0, 1.0), "road_margin": (0.005, 2.0), "surround_value": (0.0, 1.0),
    "blobs": (0.0, 200.0), "wall_grey": (0.0, 255.0), "wall_tint": (-0.9, 0.9),
    "panels": (0.0, 100.0), "max_range": (0.5, 20.0), "gain": (0.01, 10.0),
    "cast": (-0.5, 0.5), "glare_strength": (0.0, 255.0), "glare_size": (0.0, 1.0),
    "blur_sigma": (0.0, 10.0), "noise_sigma": (0.0, 100.0), "jpeg_quality": (1.0, 100.0),
    "exposure_time": (0.0, 0.5),
}

TRAIN = Randomization.preset("train")
HELD_OUT = Randomization.preset("held_out")
NOMINAL = Randomization.preset("nominal")


# ---------------------------------------------------------------------------------- the world
@dataclass(frozen=True, eq=False)
class World:
    """One drawn world: everything needed to render it and to score an estimator in it.

    Attributes
    ----------
    ranges : Randomization
        What it was drawn from.
    geometry : TrackGeometry
    clockwise : bool
        The direction of ``track``.
    track : Track
        ``Track.loop(geometry, clockwise)``: the ground truth (``track.lane_pose``).
    paint, mat : Paint, Mat
        How the tape deviates from the geometry; the painted floor the camera renders.
    spec, reported_spec : CameraSpec
        The true camera and the one the calibration describes.
    calibration, reported : CameraCalibration
        Their calibrations: ``calibration`` renders, ``reported`` is for the estimator.
    look : Look or None
        The drawn appearance; None: the simulator's default texture and wall.
    appearance : Appearance
    room : (float, float, float)
        The room's exposure (stops), white-balance temperature and tint.
    camera : Camera
        The renderer (no effects of its own).
    effects : FrameEffects
        The per-frame effect drawer.
    """

    ranges: Randomization
    geometry: TrackGeometry
    clockwise: bool
    track: Track
    paint: Paint
    mat: Mat
    spec: CameraSpec
    reported_spec: CameraSpec
    calibration: CameraCalibration
    reported: CameraCalibration
    look: Look | None
    appearance: Appearance
    room: tuple[float, float, float]
    camera: Camera
    effects: FrameEffects
    _other: dict[bool, Track] = field(default_factory=dict, repr=False)

    def render(self, x: float, y: float, theta: float, rng: np.random.Generator | None = None,
               motion: tuple[float, float] | None = None) -> NDArray[np.uint8]:
        """The camera frame (H, W, 3) uint8 BGR at world pose (x, y, theta) (m, rad).

        With ``rng`` the frame's effects are drawn from it; without, only the room's
        lighting applies. ``motion`` = (v, omega) (m/s, rad/s) blurs along the motion.
        """
        img = self.camera.render(self.mat, x, y, theta)
        if self.effects.is_identity:
            return img
        return self.effects(img, rng, motion, inplace=True)

    def track_for(self, clockwise: bool) -> Track:
        """The same road driven the other way (same centre line and mat; the truth's right
        lane is then the other painted lane)."""
        if bool(clockwise) == self.clockwise:
            return self.track
        if clockwise not in self._other:
            self._other[bool(clockwise)] = Track.loop(self.geometry, clockwise=bool(clockwise))
        return self._other[bool(clockwise)]

    def to_dict(self) -> dict[str, Any]:
        """Plain data of everything drawn (for the configuration a run writes)."""
        return {
            "ranges": self.ranges.to_dict(),
            "geometry": asdict(self.geometry),
            "clockwise": self.clockwise,
            "paint": asdict(self.paint),
            "camera": self.spec.to_dict(),
            "reported_camera": self.reported_spec.to_dict(),
            "calibration": self.calibration.to_dict(),
            "reported_calibration": self.reported.to_dict(),
            "look": None if self.look is None else self.look.to_dict(),
            "road_margin": self.appearance.road_margin,
            "max_range": self.appearance.max_range,
            "room": list(self.room),
        }


def draw_world(rng: np.random.Generator, ranges: Randomization = TRAIN) -> World:
    """Draw one world from ``ranges`` (see the module docstring).

    Each family draws from its own generator seeded from ``rng``, so a family's draws do not
    depend on the other families' ranges: ``draw_world(default_rng(s), TRAIN.only("camera"))``
    has the camera of ``draw_world(default_rng(s), TRAIN)`` and everything else nominal.
    """
    seeds = [int(s) for s in rng.integers(0, 2**63 - 1, size=5)]
    geometry, paint, clockwise = _draw_geometry(np.random.default_rng(seeds[0]), ranges)
    spec, reported_spec = _draw_camera(np.random.default_rng(seeds[1]), ranges)
    track = Track.loop(geometry, clockwise=clockwise)
    mat = Mat(track, paint)
    look, margin, max_range = _draw_look(np.random.default_rng(seeds[2]), ranges, geometry)
    r_room = np.random.default_rng(seeds[3])
    room = tuple(float(lo + (hi - lo) * r_room.random())
                 for lo, hi in (ranges.room_ev, ranges.room_temp, ranges.room_tint))
    calibration = spec.calibration()
    appearance = (Appearance(exact_paint=True) if look is None
                  else look.appearance(margin, max_range))
    camera = Camera(calibration, appearance, Effects.none(),
                    exact_distortion=not ranges.is_nominal("camera"))
    if look is not None:
        camera.set_texture(mat, build_world_texture(mat, appearance, look))
        columns = max(calibration.width, round(2 * math.pi * spec.focal))
        camera.set_background(background_panorama(look, calibration.height, columns,
                                                  camera.horizon_row))
    effects = FrameEffects(ranges.frame_ranges(), calibration, (room[0], room[1], room[2]),
                           camera.horizon_row, seeds[4] % (2**32))
    return World(ranges, geometry, clockwise, track, paint, mat, spec, reported_spec,
                 calibration, reported_spec.calibration(), look, appearance,
                 (room[0], room[1], room[2]), camera, effects)


def _uniform(rng: np.random.Generator, r: Range) -> float:
    return float(r[0] + (r[1] - r[0]) * rng.random())  # one draw, exact at lo == hi


def _draw_geometry(rng: np.random.Generator, r: Randomization
                   ) -> tuple[TrackGeometry, Paint, bool]:
    u = [_uniform(rng, getattr(r, n)) for n in (
        "lane_width", "white_width", "yellow_width", "dash_on", "dash_off", "dash_phase",
        "yellow_offset", "other_lane_offset", "other_white_width", "corner_radius")]
    lw, ww, yw, on, off, phase, yo, olo, oww, R = u
    disc = bool(rng.random() < r.inner_disc_prob)
    cw = bool(rng.random() < r.clockwise_prob)
    # the road must fit inside its corners (both white lines, 1.5 cm to spare)
    R = max(R, 0.5 * yw + lw + max(ww, olo + oww) + 0.015)
    return (TrackGeometry(lw, ww, yw, on, off, R),
            Paint(yo, olo, oww if oww != ww else None, min(phase, 0.999999), disc), cw)


def _draw_camera(rng: np.random.Generator, r: Randomization) -> tuple[CameraSpec, CameraSpec]:
    W, H = r.frame_sizes[int(rng.integers(len(r.frame_sizes)))]
    names = ("cam_height", "pitch_deg", "hfov_deg", "k1", "k2", "tangential", "tangential",
             "principal_shift", "principal_shift", "cam_x_offset", "yaw_deg", "roll_deg",
             "height_error", "pitch_error_deg", "focal_error", "yaw_error_deg",
             "roll_error_deg", "k1_error")
    (h, pitch, hfov, k1, k2, p1, p2, sx, sy, xo, yaw, roll,
     dh, dp, df, dy, dr, dk) = (_uniform(rng, getattr(r, n)) for n in names)
    spec = rep = CameraSpec()
    for _ in range(40):  # weaken the lens until its model is invertible over the image
        dist = (k1, k2, p1, p2, 0.0)
        f = focal_for_fov(hfov, W, dist)
        if f is not None:
            spec = CameraSpec(W, H, round(f, 6), 0.5 * W + sx * W, 0.5 * H + sy * H, dist, h,
                              pitch, yaw, roll, xo)
            rep = spec.with_errors(dh, dp, 1.0 + df, dy, dr, dk)
            if lens_covers_image(spec) and lens_covers_image(rep):
                break
        k1, k2 = 0.85 * k1, 0.85 * k2
    return spec, rep


def _draw_look(rng: np.random.Generator, r: Randomization, g: TrackGeometry
               ) -> tuple[Look | None, float, float]:
    if r.is_nominal("texture"):
        app = Appearance()
        return None, app.road_margin, app.max_range

    def u(name: str) -> float:
        return _uniform(rng, getattr(r, name))

    grey = u("road_grey")
    road = tuple(grey * (1.0 + u("road_tint")) for _ in range(3))
    mottle, grain, specks = u("mottle"), u("grain"), u("specks")
    seams = u("seams") * (1.0 if rng.random() < 0.5 else -1.0)
    yellow = hsv_to_bgr(u("yellow_hue"), u("yellow_sat"), u("yellow_val"))
    wg, wt = u("white_grey"), u("white_tint")
    white = (min(wg * (1 + wt), 255.0), wg, min(wg * (1 - wt), 255.0))  # t > 0: bluish
    gaps, ragged, fade, margin = u("wear_gaps"), u("wear_ragged"), u("wear_fade"), u("road_margin")
    kind = r.surroundings[int(rng.integers(len(r.surroundings)))]
    hue_u, sat_u, value = rng.random(), rng.random(), u("surround_value")
    hue, sat = {"floor": ((10, 25), (0.0, 0.35)), "wood": ((8, 18), (0.45, 0.75)),
                "grass": ((33, 50), (0.35, 0.8)), "carpet": ((0, 180), (0.1, 0.6))}[kind]
    surround = hsv_to_bgr(hue[0] + (hue[1] - hue[0]) * hue_u,
                          sat[0] + (sat[1] - sat[0]) * sat_u, value)
    blobs = round(u("blobs"))
    background = r.backgrounds[int(rng.integers(len(r.backgrounds)))]
    ag, at = u("wall_grey"), u("wall_tint")
    base = np.array([ag * (1 + at), ag, ag * (1 - at)])
    k_top, k_bottom = rng.uniform(0.8, 1.25), rng.uniform(0.7, 1.0)
    sky_hue, sky_sat, sky_val = rng.uniform(100, 115), rng.uniform(0.3, 0.7), rng.uniform(0.6, 0.95)
    if background == "wall":
        top, bottom = base * k_top, base * k_bottom
    else:
        top = np.asarray(hsv_to_bgr(sky_hue, sky_sat, sky_val))
        bottom = 0.5 * (top + 255.0 * sky_val)
    panels = round(u("panels"))
    max_range = u("max_range")
    seed = int(rng.integers(0, 2**62))
    half = 0.5 * g.yellow_width + g.lane_width + g.white_width
    look = Look(
        road=(road[0], road[1], road[2]), mottle=mottle, grain=grain, specks=specks,
        seams=seams, tile=2.0 * g.corner_radius,
        seam_origin=(half + g.corner_radius, half + g.corner_radius), white=white,
        yellow=yellow, wear_gaps=gaps, wear_ragged=ragged, wear_fade=fade, surroundings=kind,
        surround=surround, blobs=blobs, background=background,
        wall_top=_colour(top), wall_bottom=_colour(bottom), panels=panels, seed=seed)
    return look, margin, max_range


def _colour(c: Any) -> tuple[float, float, float]:
    b, g, r = (float(np.clip(v, 0.0, 255.0)) for v in c)
    return (b, g, r)
