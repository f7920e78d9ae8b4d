"""The ranges of randomized worlds: ``Randomization`` and its presets ``TRAIN``, ``HELD_OUT``
and ``NOMINAL`` (see ``fepilot.sim.randomize``, which draws worlds from them, and
docs/simulator.md, "Randomized worlds", for every field).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from fepilot.core.config import check_keys
from fepilot.sim.frame_effects import FrameRanges
from fepilot.sim.lens import CameraSpec
from fepilot.sim.surface import BACKGROUNDS, SURROUNDINGS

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
