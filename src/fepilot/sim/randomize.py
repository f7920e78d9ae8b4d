"""Domain randomization of the simulated world: what varies between Duckietown mats, cameras and
rooms (per episode, a "world") and between camera frames.

``Randomization`` (``fepilot.sim.ranges``, re-exported here) holds the ranges, one field per
quantity, each in one family:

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
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.rover.camera import CameraCalibration
from fepilot.sim.camera import Appearance, Camera, Effects
from fepilot.sim.frame_effects import FrameEffects
from fepilot.sim.lens import CameraSpec, focal_for_fov, lens_covers_image
from fepilot.sim.paint import Mat, Paint
from fepilot.sim.ranges import (
    FAMILIES,
    HELD_OUT,
    HELD_OUT_SEEDS,
    NOMINAL,
    TRAIN,
    Randomization,
    Range,
)
from fepilot.sim.surface import Look, background_panorama, build_world_texture, hsv_to_bgr
from fepilot.sim.track import Track, TrackGeometry

__all__ = ["FAMILIES", "HELD_OUT", "HELD_OUT_SEEDS", "NOMINAL", "TRAIN", "Randomization", "World",
           "WorldCamera", "draw_world"]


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

    def as_camera(self) -> WorldCamera:
        """This world as a ``Camera``-like sensor for ``LaneFollowingEnv(camera=...)`` or
        ``fepilot.experiments.vision.VisionSensor``: ``render(track, x, y, theta, rng)``
        renders this world (the track argument is not used: pass ``world.track``), and its
        ``calibration`` is the *reported* one, which those give the estimator by default."""
        return WorldCamera(self)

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


class WorldCamera:
    """A world seen through the ``Camera.render(track, x, y, theta, rng)`` interface (see
    ``World.as_camera``)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.calibration = world.reported

    def render(self, track: Any, x: float, y: float, theta: float,
               rng: np.random.Generator | None = None) -> NDArray[np.uint8]:
        """``world.render(x, y, theta, rng)``."""
        return self.world.render(x, y, theta, rng)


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
