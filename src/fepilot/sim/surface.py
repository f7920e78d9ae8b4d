"""Randomized floor textures and backgrounds: the mat, its worn tape, the room around it.

``build_world_texture(mat, appearance, look)`` rasterizes a ``Mat`` like
``fepilot.sim.camera.build_texture`` (same frame and resolution, exact paint coverage) but
with a drawn ``Look``: multi-scale noise, grain, specks and tile seams on the road surface,
tape of any white/yellow with ragged edges, gaps and faded patches, and surroundings of grass,
floor, wood or carpet with optional blobs (things lying about). ``background_panorama`` is the
360-degree wall or sky the camera shows above the floor (``Camera.set_background``).

Everything is drawn once per world from ``Look.seed``; nothing here runs per frame.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.sim.camera import Appearance, Texture, TrackLike, paint_mask, texture_frame

F32 = NDArray[np.float32]
Colour = tuple[float, float, float]  # BGR, 0..255

SURROUNDINGS = ("grass", "floor", "wood", "carpet")
BACKGROUNDS = ("wall", "sky")


@dataclass(frozen=True)
class Look:
    """The drawn appearance of one world (colours BGR in 0..255; lengths in metres).

    Attributes
    ----------
    road : (float, float, float)
        Mean colour of the road surface (the mat).
    mottle, grain : float
        Amplitude of the road's multi-scale noise (0.15 m, 4 cm and 1 cm) and of its
        per-texel grain, grey levels.
    specks : float
        Fraction of road texels with a light or dark speck.
    seams : float
        Contrast of the tile seams (signed: lighter or darker), grey levels; 0: none.
    tile : float
        Pitch of the seam grid (Duckietown tiles), m.
    seam_origin : (float, float)
        World point of one seam crossing, m.
    white, yellow : (float, float, float)
        Tape colours.
    wear_gaps : float
        Fraction of the tape missing in small holes.
    wear_ragged : float
        Amplitude of the ragged tape edges, m.
    wear_fade : float
        Strongest fading of the tape (0: none, 1: gone) in patches of a few centimetres.
    surroundings : str
        One of ``SURROUNDINGS``: what lies beyond the road.
    surround : (float, float, float)
        Its mean colour.
    blobs : int
        Number of blobs (things lying about) off the road.
    background : str
        One of ``BACKGROUNDS``.
    wall_top, wall_bottom : (float, float, float)
        Background colours at the image top and at the horizon.
    panels : int
        Number of panels (doors, windows, posters; clouds on a sky) in the background.
    seed : int
        Seed of the texture's noise.
    """

    road: Colour = (46.0, 44.0, 42.0)
    mottle: float = 5.0
    grain: float = 0.0
    specks: float = 0.0
    seams: float = 0.0
    tile: float = 0.6
    seam_origin: tuple[float, float] = (0.0, 0.0)
    white: Colour = (226.0, 228.0, 230.0)
    yellow: Colour = (30.0, 196.0, 238.0)
    wear_gaps: float = 0.0
    wear_ragged: float = 0.0
    wear_fade: float = 0.0
    surroundings: str = "floor"
    surround: Colour = (125.0, 100.0, 72.0)
    blobs: int = 0
    background: str = "wall"
    wall_top: Colour = (168.0, 160.0, 150.0)
    wall_bottom: Colour = (120.0, 112.0, 104.0)
    panels: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.surroundings not in SURROUNDINGS:
            raise ValueError(f"Look.surroundings must be one of {SURROUNDINGS}")
        if self.background not in BACKGROUNDS:
            raise ValueError(f"Look.background must be one of {BACKGROUNDS}")

    def appearance(self, road_margin: float, max_range: float) -> Appearance:
        """The camera's ``Appearance`` for this look (colours rounded; 1 m of texture margin)."""
        def bgr(c: Colour) -> tuple[int, int, int]:
            b, g, r = (int(np.clip(round(v), 0, 255)) for v in c)
            return (b, g, r)

        return Appearance(road=bgr(self.road), floor=bgr(self.surround), white=bgr(self.white),
                          yellow=bgr(self.yellow), wall_top=bgr(self.wall_top),
                          wall_bottom=bgr(self.wall_bottom), road_margin=road_margin,
                          mottle=self.mottle, max_range=max_range, margin=1.0,
                          seed=self.seed % (2**31), exact_paint=True)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for logs)."""
        return asdict(self)


def hsv_to_bgr(h: float, s: float, v: float) -> Colour:
    """OpenCV hue (0..180), saturation and value (0..1) -> BGR floats (0..255)."""
    px = np.array([[[h, s, v]]], np.float32) * np.array([2.0, 1.0, 1.0], np.float32)
    b, g, r = (float(c) * 255.0 for c in cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0])
    return (b, g, r)


# ---------------------------------------------------------------------------------- noise
def smooth_noise(rng: np.random.Generator, h: int, w: int, scale: float) -> F32:
    """A smooth random field (h, w) with unit standard deviation, features ``scale`` px."""
    scale = max(float(scale), 1.0)
    sh, sw = math.ceil(h / scale) + 3, math.ceil(w / scale) + 3
    small = rng.random((sh, sw), dtype=np.float32) - np.float32(0.5)  # uniform: fast
    big = cv2.resize(small, (round(sw * scale), round(sh * scale)),
                     interpolation=cv2.INTER_CUBIC if scale > 1.5 else cv2.INTER_NEAREST)
    oy, ox = (big.shape[0] - h) // 2, (big.shape[1] - w) // 2
    out = np.ascontiguousarray(big[oy : oy + h, ox : ox + w])
    sd = float(out[:: max(h // 200, 1), :: max(w // 200, 1)].std())
    return np.asarray(out / max(sd, 1e-6), np.float32)


# ---------------------------------------------------------------------------------- texture
def build_world_texture(mat: TrackLike, app: Appearance, look: Look) -> Texture:
    """Rasterize ``mat`` with ``look`` into a top-down texture (the frame of ``build_texture``:
    ``app.texture_res`` per pixel, ``app.margin`` around the bounds, row 0 at the top)."""
    rng = np.random.default_rng(look.seed)
    x0, y1, w, h = texture_frame(mat, app)
    res = app.texture_res
    marks = mat.markings()
    paint = {color: paint_mask([m.polygon for m in marks if m.color == color], x0, y1, w, h,
                               res, exact=True) for color in ("white", "yellow")}
    road_polygons = getattr(mat, "road_polygons", None)
    if road_polygons is not None:  # a band along the road (a Mat)
        mask = paint_mask(road_polygons(app.road_margin), x0, y1, w, h, res, exact=True)
        road = np.asarray(cv2.GaussianBlur(mask.astype(np.float32) / 255.0, (0, 0), 1.0),
                          np.float32)
    else:  # as build_texture: everything within road_margin of paint
        painted = cv2.max(paint["white"], paint["yellow"])
        dist = cv2.distanceTransform(np.where(painted > 0, 0, 255).astype(np.uint8),
                                     cv2.DIST_L2, 5)
        road = np.clip((app.road_margin / res - dist) * 0.5 + 0.5, 0, 1).astype(np.float32)
    alpha = _wear({c: m.astype(np.float32) / 255.0 for c, m in paint.items()}, rng, look, res)
    img = _surroundings(rng, h, w, look, res)
    _blobs(img, rng, road, look, res)
    img = _blend(img, _road(rng, h, w, look, res, (x0, y1)), road)
    tape = 1.0 + 0.01 * look.mottle * smooth_noise(rng, h, w, 0.02 / res)
    for color, value in (("white", look.white), ("yellow", look.yellow)):
        paint_img = np.asarray(cv2.merge([tape * np.float32(c) for c in value]), np.float32)
        img = _blend(img, paint_img, alpha[color])
    return Texture(np.clip(img + 0.5, 0, 255).astype(np.uint8), x0, y1)


def _blend(under: F32, over: F32, alpha: F32) -> F32:
    """under (1 - alpha) + over alpha, per pixel (h, w, 3) with alpha (h, w) in [0, 1]."""
    return np.asarray(cv2.blendLinear(under, over, np.float32(1.0) - alpha, alpha), np.float32)


def _wear(alpha: dict[str, F32], rng: np.random.Generator, look: Look, res: float
          ) -> dict[str, F32]:
    """Ragged edges, holes and faded patches of the tape masks (alpha in [0, 1])."""
    h, w = alpha["white"].shape
    if look.wear_ragged > 0:
        rag = look.wear_ragged / res  # px
        sigma = max(1.0, 1.5 * rag)
        slope = 1.0 / (sigma * math.sqrt(2.0 * math.pi))  # of a blurred step at its edge
        n = smooth_noise(rng, h, w, max(1.5, 2.0 * rag))
        for c in alpha:
            soft = cv2.GaussianBlur(alpha[c], (0, 0), sigma)
            # the edge moves by rag * n px: signed distance from the edge, shifted, 1 px ramp
            # (only near an edge: far from one the blurred step is flat)
            moved = np.clip(0.5 + (soft - 0.5) / slope + rag * n, 0, 1)
            alpha[c] = np.where(soft < 0.02, 0.0, np.where(soft > 0.98, 1.0, moved)
                                ).astype(np.float32)
    keep = np.ones((h, w), np.float32)
    if look.wear_gaps > 0:
        n = smooth_noise(rng, h, w, 0.008 / res)
        t = float(np.quantile(n[::7, ::7], 1.0 - look.wear_gaps))
        keep *= 1.0 - np.clip((n - t) * 3.0, 0, 1)
    if look.wear_fade > 0:
        n = smooth_noise(rng, h, w, 0.05 / res)
        keep *= 1.0 - look.wear_fade * np.clip(0.5 + 0.5 * n, 0, 1)
    if look.wear_gaps > 0 or look.wear_fade > 0:
        alpha = {c: a * keep for c, a in alpha.items()}
    return alpha


def _road(rng: np.random.Generator, h: int, w: int, look: Look, res: float,
          origin: tuple[float, float]) -> F32:
    """The mat: base colour, multi-scale noise, chroma, grain, specks, tile seams."""
    lum = np.zeros((h, w), np.float32)
    for scale, amp in ((0.15, 0.75), (0.04, 0.5), (0.01, 0.3)):
        lum += (look.mottle * amp) * smooth_noise(rng, h, w, scale / res)
    if look.grain > 0:
        lum += (look.grain * math.sqrt(12.0)) * (rng.random((h, w), dtype=np.float32) - 0.5)
    n_specks = int(look.specks * h * w)
    if n_specks:
        idx = rng.integers(0, h * w, n_specks)
        light = rng.random(n_specks) < 0.7
        lum.ravel()[idx] += np.where(light, rng.uniform(30, 90, n_specks),
                                     -rng.uniform(10, 30, n_specks)).astype(np.float32)
    if look.seams != 0:
        lum += look.seams * _seam_mask(h, w, look, res, origin)
    chans = []
    for c in range(3):
        chroma = (0.25 * look.mottle) * smooth_noise(rng, h // 8 + 1, w // 8 + 1, 0.2 / res / 8)
        chans.append(lum + (cv2.resize(chroma, (w, h)) + np.float32(look.road[c])))
    return np.asarray(cv2.merge(chans), np.float32)


def _seam_mask(h: int, w: int, look: Look, res: float, origin: tuple[float, float]) -> F32:
    """Interlocking tile seams (a square wave of teeth along each grid line), in [0, 1]."""
    x0, y1 = origin
    ox, oy = look.seam_origin
    tile, tooth, amp = look.tile / res, look.tile / res / 5.0, 0.012 / res  # px
    lines = []
    for vertical in (True, False):
        n_along, n_across = (h, w) if vertical else (w, h)
        p0 = (ox - x0) / res if vertical else (y1 - oy) / res  # a seam's column or row
        j = np.arange(math.ceil(n_along / tooth) + 2)
        along = np.repeat((j - 1) * tooth, 2)
        along[1::2] += tooth  # each tooth: two points at the same lateral offset
        lat = np.repeat(np.where(j % 2 == 0, amp, -amp), 2)
        for pos in np.arange(p0 - math.floor(p0 / tile) * tile, n_across, tile):
            pts = np.column_stack([pos + lat, along] if vertical else [along, pos + lat])
            lines.append(np.round(pts * 16).astype(np.int32))
    mask = np.zeros((h, w), np.uint8)
    cv2.polylines(mask, lines, False, (255,), 1, cv2.LINE_AA, shift=4)
    return np.asarray(mask, np.float32) / 255.0


def _surroundings(rng: np.random.Generator, h: int, w: int, look: Look, res: float) -> F32:
    """Grass, floor, wood or carpet beyond the road."""
    kind = look.surroundings
    lum = np.zeros((h, w), np.float32)
    base = np.asarray(look.surround, np.float32)
    if kind == "floor":
        lum += 8.0 * smooth_noise(rng, h, w, 0.3 / res) + 3.0 * smooth_noise(rng, h, w, 2.0)
    elif kind == "carpet":
        lum += 6.0 * smooth_noise(rng, h, w, 0.2 / res) + 12.0 * smooth_noise(rng, h, w, 1.0)
    elif kind == "grass":
        lum += (18.0 * smooth_noise(rng, h, w, 0.15 / res) + 12.0 * smooth_noise(rng, h, w, 4.0)
                + 20.0 * smooth_noise(rng, h, w, 1.0))
    else:  # wood: planks along x or y, each its own tone, grain streaks along the plank
        along_x = bool(rng.random() < 0.5)
        plank = float(rng.uniform(0.08, 0.2)) / res
        n_across = h if along_x else w
        idx = (np.arange(n_across) / plank).astype(int)
        tone = rng.normal(0.0, 12.0, idx.max() + 1).astype(np.float32)[idx]
        gap = np.where((np.arange(n_across) % plank) < 1.0, -35.0, 0.0).astype(np.float32)
        prof = (tone + gap)[:, None] if along_x else (tone + gap)[None, :]
        streak_small = 3.4 * (rng.random((max(h // 2, 2), max(w // 60, 2)) if along_x
                                         else (max(h // 60, 2), max(w // 2, 2))) - 0.5)
        streaks = cv2.resize(streak_small.astype(np.float32), (w, h),
                             interpolation=cv2.INTER_LINEAR)
        lum += prof + 8.0 * streaks + 4.0 * smooth_noise(rng, h, w, 0.3 / res)
    tint = 0.06 * smooth_noise(rng, h // 8 + 1, w // 8 + 1, 0.5 / res / 8)
    tint_full = cv2.resize(tint, (w, h)) if kind in ("grass", "carpet") else None
    chans = []
    for c in range(3):
        ch = lum + base[c]
        if tint_full is not None:
            ch *= 1.0 + (tint_full if c == 1 else -tint_full)
        chans.append(ch)
    return np.asarray(cv2.merge(chans), np.float32)


def _blobs(img: F32, rng: np.random.Generator, road: F32, look: Look, res: float) -> None:
    """Draw ``look.blobs`` filled ellipses of random colours off the road, in place."""
    h, w = road.shape
    for _ in range(look.blobs):
        for _ in range(20):  # a centre off the road
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            if road[cy, cx] < 0.01:
                break
        axes = (round(float(rng.uniform(0.02, 0.12)) / res),
                round(float(rng.uniform(0.02, 0.12)) / res))
        colour = hsv_to_bgr(float(rng.uniform(0, 180)), float(rng.uniform(0.2, 1.0)),
                            float(rng.uniform(0.2, 1.0)))
        cv2.ellipse(img, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, colour, -1,
                    cv2.LINE_AA)


# ---------------------------------------------------------------------------------- background
def background_panorama(look: Look, height: int, columns: int, horizon_row: int
                        ) -> NDArray[np.uint8]:
    """The 360-degree background (height, columns, 3): a wall (gradient, panels, a skirting
    board at the horizon) or a sky (gradient, clouds); ``horizon_row`` is the first image row
    that sees the floor."""
    rng = np.random.default_rng(look.seed + 1)
    H, P = int(height), int(columns)
    r0 = max(int(horizon_row), 1)
    t = np.clip(np.arange(H) / r0, 0.0, 1.0)[:, None, None]
    top, bot = np.asarray(look.wall_top, np.float32), np.asarray(look.wall_bottom, np.float32)
    img = np.broadcast_to(top + (bot - top) * t, (H, P, 3)).astype(np.float32)
    img = img + 5.0 * smooth_noise(rng, H, P, H / 6)[..., None]
    if look.background == "wall":
        for _ in range(look.panels):
            pw = int(rng.uniform(0.02, 0.15) * P)
            c0 = int(rng.integers(0, P))
            top_row = int(rng.uniform(0.0, 0.7) * r0)
            bottom_row = r0 if rng.random() < 0.5 else int(rng.uniform(top_row, r0))
            colour = np.asarray(hsv_to_bgr(float(rng.uniform(0, 180)), float(rng.uniform(0, 0.6)),
                                           float(rng.uniform(0.15, 0.95))), np.float32)
            cols = np.arange(c0, c0 + pw) % P
            img[top_row:bottom_row, cols] = colour
        board = max(2, H // 60)
        colour = np.asarray(look.wall_bottom, np.float32) * float(rng.uniform(0.3, 1.5))
        img[max(r0 - board, 0) : r0] = np.clip(colour, 0, 255)
    else:
        clouds = smooth_noise(rng, H, P, H / 4)
        cover = np.clip(clouds - 1.2 + 0.15 * look.panels, 0, 1)[..., None]
        img = img + (np.float32(235.0) - img) * cover
    img = np.asarray(cv2.GaussianBlur(img, (0, 0), 1.0), np.float32)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
