"""Procedural, photo-like materials of the tile world, rasterized into a floor texture.

All colours are linear RGB radiance, stored as ``uint16`` with ``RADIANCE_SCALE`` codes per
unit (headroom for bright lamps and windows), channels in OpenCV's B, G, R order. Noise is
band-limited value noise: a coarse grid of normal draws per octave, upsampled by bicubic
interpolation, so a texture can be built in row chunks without seams.

What is drawn: the floor (wood, concrete, carpet, green mat or black mat) with the tile grid
on it (black rubber mats with puzzle seams under the road, off-road tiles around it), the
road paint (solid white lines, dashed yellow centre line: ragged edges, wear, torn gaps,
mottled colour), flat clutter (duckies, cones, boxes) off the road, and the floor's lighting
(ceiling lamps with inverse-cube falloff, coloured, a gradient, soft shadows), baked in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .world import World

F32 = NDArray[np.float32]
Sampler = Callable[[str], F32]  # noise field name -> its values on the current chunk
RADIANCE_SCALE = 16384.0  # uint16 codes per unit of linear radiance (max 4.0)

FLOORS = ("wood", "concrete", "carpet", "grass", "mat")
OFFROAD_TILES = ("none", "grass", "mat")


def srgb_to_linear(c: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """sRGB code values in [0, 1] -> linear intensity."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def rgb_linear(rgb255: tuple[float, float, float]) -> NDArray[np.float32]:
    """An sRGB colour (0..255, R, G, B) as linear B, G, R."""
    return srgb_to_linear(np.asarray(rgb255[::-1], dtype=np.float64) / 255.0).astype(np.float32)


def hsv_rgb255(h_deg: float, s: float, v: float) -> tuple[float, float, float]:
    """HSV (hue in degrees, s and v in [0, 1]) -> sRGB (0..255, R, G, B)."""
    h = (h_deg % 360.0) / 60.0
    c = v * s
    x = c * (1 - abs(h % 2 - 1))
    r, g, b = [(c, x, 0), (x, c, 0), (0, c, x), (0, x, c), (x, 0, c), (c, 0, x)][int(h) % 6]
    m = v - c
    return (255 * (r + m), 255 * (g + m), 255 * (b + m))


class NoiseField:
    """Zero-mean, unit-variance value noise over a texel grid.

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : (int, int)
        Texture size (rows, cols) the field covers.
    period : (float, float)
        Lattice spacing (rows, cols) in texels; (1, 1) is white noise, drawn per sample.
    """

    def __init__(self, rng: np.random.Generator, shape: tuple[int, int],
                 period: tuple[float, float]) -> None:
        self.py, self.px = max(1, round(period[0])), max(1, round(period[1]))
        self._rng = rng
        self._scale = 1.0
        if self.py == 1 and self.px == 1:
            return
        gh, gw = shape[0] // self.py + 8, shape[1] // self.px + 8
        self.grid = rng.standard_normal((gh, gw)).astype(np.float32)
        probe = self.sample(0, min(shape[0], 8 * self.py), 0, min(shape[1], 64 * self.px))
        self._scale = 1.0 / float(np.std(probe))  # interpolation lowers the variance

    def sample(self, r0: int, r1: int, c0: int, c1: int) -> F32:
        """The field on texel rows [r0, r1) and columns [c0, c1)."""
        py, px = self.py, self.px
        if py == 1 and px == 1:
            return self._rng.standard_normal((r1 - r0, c1 - c0), dtype=np.float32)
        g0, h0 = max(0, r0 // py - 2), max(0, c0 // px - 2)
        g1, h1 = -(-r1 // py) + 3, -(-c1 // px) + 3
        sub = self.grid[g0:g1, h0:h1]
        up = cv2.resize(sub, (sub.shape[1] * px, sub.shape[0] * py), interpolation=cv2.INTER_CUBIC)
        # resize puts texel r at grid coordinate (r + 0.5) / py - 0.5, whatever g0 is: no seams
        out = up[r0 - g0 * py: r1 - g0 * py, c0 - h0 * px: c1 - h0 * px]
        return out * np.float32(self._scale) if self._scale != 1.0 else out


def puzzle(t: F32, amp: float, period: float) -> F32:
    """Offset (m) of a mat seam at coordinate ``t`` along it: trapezoidal interlocking teeth."""
    return (amp * np.clip(2.2 * np.sin(t * (2 * math.pi / period)), -1.0, 1.0)).astype(np.float32)


@dataclass(frozen=True)
class Look:
    """Materials of one world (colours sRGB 0..255 as R, G, B).

    Attributes
    ----------
    mat_rgb : colour of the black rubber mats
    mat_grain, mat_mottle : relative spread of per-texel grain and of cm-scale mottling
    mat_specks : fraction of texels that are light specks (rubber granules, dust)
    tile_jitter : relative spread of brightness between tiles
    seam_depth : brightness factor inside a mat seam (0 black, 1 invisible)
    white_rgb : colour of the white tape
    yellow_hsv : hue (deg), saturation, value of the yellow tape
    yellow_hue_spread : hue variation (deg) along the yellow tape
    paint_mottle : relative brightness variation of the tape
    edge_rag : amplitude of ragged tape edges, m
    wear : fraction of the tape scuffed thin in small patches (the mat shows through)
    gaps : fraction of the tape missing in torn gaps of a few cm
    floor : one of ``FLOORS``
    floor_rgb : base colour of the floor
    offroad_tile : one of ``OFFROAD_TILES``: what lies in the map's non-road cells
    border_tiles : rings of off-road tiles around the map
    clutter : number of flat objects (duckies, cones, boxes) off the road
    """

    mat_rgb: tuple[float, float, float] = (40.0, 40.0, 43.0)
    mat_grain: float = 0.10
    mat_mottle: float = 0.07
    mat_specks: float = 0.01
    tile_jitter: float = 0.05
    seam_depth: float = 0.55
    white_rgb: tuple[float, float, float] = (228.0, 232.0, 236.0)
    yellow_hsv: tuple[float, float, float] = (47.0, 0.85, 0.92)
    yellow_hue_spread: float = 3.0
    paint_mottle: float = 0.06
    edge_rag: float = 0.0008
    wear: float = 0.04
    gaps: float = 0.01
    floor: str = "wood"
    floor_rgb: tuple[float, float, float] = (150.0, 112.0, 78.0)
    offroad_tile: str = "grass"
    border_tiles: int = 1
    clutter: int = 4

    def __post_init__(self) -> None:
        if self.floor not in FLOORS:
            raise ValueError(f"Look.floor must be one of {FLOORS}, got {self.floor!r}")
        if self.offroad_tile not in OFFROAD_TILES:
            raise ValueError(f"Look.offroad_tile must be one of {OFFROAD_TILES}")
        for name in ("mat_grain", "mat_mottle", "mat_specks", "tile_jitter", "paint_mottle",
                     "edge_rag", "wear", "gaps", "yellow_hue_spread"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Look.{name} must be non-negative")
        if not 0 <= self.seam_depth <= 1:
            raise ValueError("Look.seam_depth must be in [0, 1]")


@dataclass(frozen=True)
class Lamp:
    """A ceiling lamp: position (m, world), height above the floor (m), irradiance directly
    below it (relative), colour (linear R, G, B gains)."""

    x: float
    y: float
    height: float
    power: float
    rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Shadow:
    """A soft shadow on the floor (of furniture or a person out of view): an ellipse or a
    box centred at (x, y) (m, world) with half-axes ``a``, ``b`` (m) turned by ``angle`` (rad),
    removing ``depth`` of the irradiance inside, with a penumbra ``soft`` (m) wide."""

    x: float
    y: float
    a: float
    b: float
    angle: float
    depth: float
    soft: float
    box: bool = False

    def factor(self, X: F32, Y: F32) -> F32:
        """Irradiance factor (rows, cols) in (1 - depth, 1]."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        qx, qy = c * (X - self.x) + s * (Y - self.y), -s * (X - self.x) + c * (Y - self.y)
        if self.box:
            inside = np.maximum(np.abs(qx) - self.a, np.abs(qy) - self.b)  # m outside the box
        else:
            inside = (np.sqrt((qx / self.a) ** 2 + (qy / self.b) ** 2) - 1) * min(self.a, self.b)
        t = np.clip(0.5 - inside / self.soft, 0.0, 1.0)
        return (1.0 - self.depth * t * t * (3 - 2 * t)).astype(np.float32)


def irradiance(X: F32, Y: F32, lamps: tuple[Lamp, ...], ambient: tuple[float, float, float],
               gradient: tuple[float, float], shadows: tuple[Shadow, ...] = ()) -> F32:
    """Irradiance (rows, cols, 3; B, G, R) of the floor: ambient + lamps (h / r)^3, times a
    linear gradient ``1 + gx X + gy Y`` and the shadows' factors."""
    out = np.empty((*X.shape, 3), np.float32)
    out[:] = np.asarray(ambient[::-1], np.float32)
    for lp in lamps:
        r2 = (X - lp.x) ** 2 + (Y - lp.y) ** 2 + lp.height ** 2
        fall = (lp.power * lp.height ** 3) / (r2 * np.sqrt(r2))  # point source: E ~ cos / r^2
        out += fall[..., None] * np.asarray(lp.rgb[::-1], np.float32)
    g = np.clip(1.0 + gradient[0] * X + gradient[1] * Y, 0.3, 3.0).astype(np.float32)
    for sh in shadows:
        g *= sh.factor(X, Y)
    out *= g[..., None]
    return out


class GroundTexture:
    """The floor of a world as a texture pyramid (level 0: ``res`` m per texel).

    Parameters
    ----------
    world : World
    look : Look
    lamps, ambient, gradient : lighting baked into the floor (see ``irradiance``)
    rng : numpy.random.Generator
    res : float
        Texel size of level 0, m.
    margin : float
        Floor beyond the tile grid on every side, m.
    levels : int
        Number of pyramid levels (each half the size of the previous).
    shadows : tuple of Shadow
    """

    def __init__(self, world: World, look: Look, lamps: tuple[Lamp, ...],
                 ambient: tuple[float, float, float], gradient: tuple[float, float],
                 rng: np.random.Generator, res: float = 0.002, margin: float = 2.0,
                 levels: int = 6, shadows: tuple[Shadow, ...] = ()) -> None:
        self.world, self.look, self.res = world, look, float(res)
        sx, sy = world.size
        self.x0, self.y0 = -margin, -margin
        self.shape = (math.ceil((sy + 2 * margin) / res),
                      math.ceil((sx + 2 * margin) / res))
        self._rng = rng
        self._lighting = (lamps, ambient, gradient, shadows)
        base = self._build()
        self._draw_clutter(base)
        self.levels: list[NDArray[np.uint16]] = [base]
        for _ in range(levels - 1):
            self.levels.append(cv2.pyrDown(self.levels[-1]))

    # ------------------------------------------------------------------ helpers
    def to_texel(self, X: F32 | float, Y: F32 | float) -> tuple[F32, F32]:
        """World (m) -> level-0 texel coordinates (col, row), texel centres at integers."""
        return ((np.asarray(X) - self.x0) / self.res - 0.5,
                (np.asarray(Y) - self.y0) / self.res - 0.5)

    def _cell_kinds(self) -> tuple[NDArray[np.int8], int]:
        """Cell kinds (0 floor, 1 road, 2 off-road tile) on the grid padded by ``pad`` cells."""
        w, lk = self.world, self.look
        pad = lk.border_tiles + 4
        kinds = np.zeros((w.rows + 2 * pad, w.cols + 2 * pad), np.int8)
        if lk.offroad_tile != "none":
            b = lk.border_tiles
            kinds[pad - b: pad + w.rows + b, pad - b: pad + w.cols + b] = 2
        for t in w.tiles:
            kinds[t.cell[0] + pad, t.cell[1] + pad] = 1
        return kinds, pad

    # ------------------------------------------------------------------ materials
    def _build(self) -> NDArray[np.uint16]:
        rng, lk, T, res = self._rng, self.look, self.world.road.tile, self.res
        H, W = self.shape
        cm = 0.01 / res  # texels per cm
        nf = {  # noise fields (periods in texels)
            "grain": NoiseField(rng, self.shape, (1, 1)),
            "fine": NoiseField(rng, self.shape, (2, 2)),
            "mottle": NoiseField(rng, self.shape, (1.5 * cm, 1.5 * cm)),
            "patch": NoiseField(rng, self.shape, (12 * cm, 12 * cm)),
            "rag": NoiseField(rng, self.shape, (0.4 * cm, 0.4 * cm)),
            "wear": NoiseField(rng, self.shape, (0.8 * cm, 0.8 * cm)),
            "gap": NoiseField(rng, self.shape, (4 * cm, 4 * cm)),
            "grain_x": NoiseField(rng, self.shape, (0.3 * cm, 8 * cm)),
            "grain_y": NoiseField(rng, self.shape, (8 * cm, 0.3 * cm)),
        }
        speck = NoiseField(rng, self.shape, (1, 1))
        kinds, pad = self._cell_kinds()
        tile_gain = 1.0 + lk.tile_jitter * rng.standard_normal(kinds.shape).astype(np.float32)
        plank_w, plank_len = rng.uniform(0.09, 0.2), rng.uniform(0.8, 2.0)
        plank_dir = int(rng.integers(2))
        n_planks = int(max(H, W) * res / plank_w) + 4
        plank_gain = (1.0 + 0.12 * rng.standard_normal(n_planks)).astype(np.float32)
        plank_hue = (0.05 * rng.standard_normal(n_planks)).astype(np.float32)
        plank_shift = rng.uniform(0, plank_len, n_planks).astype(np.float32)
        seam_amp, seam_period = 0.006, T / 8
        out = np.empty((H, W, 3), np.uint16)
        xs = (self.x0 + (np.arange(W, dtype=np.float32) + 0.5) * res).astype(np.float32)
        chunk = 256
        for r0 in range(0, H, chunk):
            r1 = min(H, r0 + chunk)
            ys = (self.y0 + (np.arange(r0, r1, dtype=np.float32) + 0.5) * res).astype(np.float32)
            X, Y = np.meshgrid(xs, ys)
            def n(name: str, _r0: int = r0, _r1: int = r1) -> F32:
                return nf[name].sample(_r0, _r1, 0, W)
            # ---- floor
            alb = self._floor(X, Y, n, plank_w, plank_len, plank_dir, plank_gain, plank_hue,
                              plank_shift)
            # ---- tiles (puzzle seams: membership by the wobbled grid lines)
            ux, uy = X - puzzle(Y, seam_amp, seam_period), Y - puzzle(X, seam_amp, seam_period)
            col = np.floor(ux / T).astype(np.int32) + pad
            row = np.floor(uy / T).astype(np.int32) + pad
            inside = (row >= 0) & (row < kinds.shape[0]) & (col >= 0) & (col < kinds.shape[1])
            kind = np.where(inside, kinds[np.clip(row, 0, kinds.shape[0] - 1),
                                          np.clip(col, 0, kinds.shape[1] - 1)], 0)
            gain = tile_gain[np.clip(row, 0, kinds.shape[0] - 1),
                             np.clip(col, 0, kinds.shape[1] - 1)]
            grain, mottle, patch = n("grain"), n("mottle"), n("patch")
            mat = rgb_linear(lk.mat_rgb) * (
                gain * (1 + lk.mat_grain * grain) * (1 + lk.mat_mottle * mottle)
                * (1 + 0.5 * lk.mat_mottle * patch))[..., None]
            sp = speck.sample(r0, r1, 0, W) > _normal_quantile(1 - lk.mat_specks)
            mat[sp] *= 2.5
            if lk.offroad_tile != "none":
                other = mat if lk.offroad_tile == "mat" else self._grass(n, gain)
                is_off = kind == 2
                alb[is_off] = other[is_off]
            is_road = kind == 1
            alb[is_road] = mat[is_road]
            fx, fy = np.mod(ux, T), np.mod(uy, T)
            dseam = np.minimum(np.minimum(fx, T - fx), np.minimum(fy, T - fy))
            seam = np.clip(1.0 - (dseam - 0.0007) / res, 0.0, 1.0) * (kind > 0)
            alb *= (1.0 - (1.0 - lk.seam_depth) * seam)[..., None]
            # ---- paint
            self._paint(alb, X, Y, row - pad, col - pad, is_road, n)
            # ---- lighting
            rad = alb * irradiance(X, Y, *self._lighting)
            out[r0:r1] = np.clip(rad * RADIANCE_SCALE, 0, 65535).astype(np.uint16)
        return out

    def _floor(self, X: F32, Y: F32, n: Sampler, plank_w: float, plank_len: float, plank_dir: int,
               plank_gain: F32, plank_hue: F32, plank_shift: F32) -> F32:
        lk = self.look
        base = rgb_linear(lk.floor_rgb)
        if lk.floor == "wood":
            across, along = (Y, X) if plank_dir == 0 else (X, Y)
            k = np.floor((across - self.y0) / plank_w).astype(np.int32) % len(plank_gain)
            u = np.mod(along + plank_shift[k], plank_len)
            joint = (u < 0.003) | (np.mod(across, plank_w) < 0.002)
            streak = n("grain_x") if plank_dir == 0 else n("grain_y")
            g = (plank_gain[k] * (1 + 0.18 * streak) * (1 + 0.05 * n("fine"))
                 * np.where(joint, 0.45, 1.0))
            alb = base * g[..., None]
            alb[..., 0] *= 1 - plank_hue[k]  # blue down when red up: warmer or cooler planks
            alb[..., 2] *= 1 + plank_hue[k]
            return alb
        if lk.floor == "concrete":
            g = (1 + 0.10 * n("patch")) * (1 + 0.07 * n("mottle")) * (1 + 0.06 * n("grain"))
            return base * g[..., None]
        if lk.floor == "carpet":
            g = (1 + 0.25 * n("grain")) * (1 + 0.10 * n("fine")) * (1 + 0.05 * n("patch"))
            return base * g[..., None]
        if lk.floor == "grass":
            return self._grass(n, 1.0, base)
        mat = rgb_linear(lk.mat_rgb)
        g = (1 + lk.mat_grain * n("grain")) * (1 + lk.mat_mottle * n("mottle"))
        return mat * g[..., None]

    @staticmethod
    def _grass(n: Sampler, gain: F32 | float, base: F32 | None = None) -> F32:
        base = rgb_linear((62.0, 118.0, 52.0)) if base is None else base
        g = np.asarray(gain) * (1 + 0.22 * n("grain")) * (1 + 0.12 * n("mottle"))
        alb = base * g[..., None]
        alb[..., 1] *= 1 + 0.08 * n("patch")
        return alb

    def _paint(self, alb: F32, X: F32, Y: F32, row: NDArray[np.int32], col: NDArray[np.int32],
               is_road: NDArray[np.bool_], n: Sampler) -> None:
        """Blend the tape into ``alb`` for the road texels of this chunk (in place)."""
        lk, rs, res = self.look, self.world.road, self.res
        T = rs.tile
        white = rgb_linear(lk.white_rgb)
        h, s, v = lk.yellow_hsv
        yel_a = rgb_linear(hsv_rgb255(h - lk.yellow_hue_spread, s, v))
        yel_b = rgb_linear(hsv_rgb255(h + lk.yellow_hue_spread, min(1.0, s * 1.05), v))
        rag, wear, gap = n("rag"), n("wear"), n("gap")
        hue_mix = np.clip(0.5 + 0.5 * n("patch"), 0, 1)
        shade = 1 + lk.paint_mottle * n("mottle") + 0.5 * lk.paint_mottle * n("fine")
        scuffed = np.clip((wear - _normal_quantile(1 - lk.wear)) / 0.3, 0, 1)  # thin paint
        keep = ((1 - 0.65 * scuffed)
                * np.clip((_normal_quantile(1 - lk.gaps) - gap) / 0.15, 0, 1))  # torn off
        cw = np.zeros(X.shape, np.float32)
        cy = np.zeros(X.shape, np.float32)
        period = rs.dash_on + rs.dash_off
        for t in self.world.tiles:
            sel = is_road & (row == t.cell[0]) & (col == t.cell[1])
            if not sel.any():
                continue
            ii, jj = np.nonzero(sel)
            lat, a = t.road_coords(X[ii, jj], Y[ii, jj], T)
            edge = lk.edge_rag * rag[ii, jj]
            dist_w = np.abs(np.abs(lat) - rs.white_centre)
            cw[ii, jj] = np.clip((0.5 * rs.white_width + edge - dist_w) / res + 0.5, 0, 1)
            u = np.mod(a - rs.dash_phase, period)
            into = np.where(u <= rs.dash_on, np.minimum(u, rs.dash_on - u),
                            -np.minimum(u - rs.dash_on, period - u))
            c_lat = np.clip((0.5 * rs.yellow_width + edge - np.abs(lat)) / res + 0.5, 0, 1)
            c_end = np.clip((into + 2 * edge) / res + 0.5, 0, 1)
            cy[ii, jj] = c_lat * c_end
        cw *= keep
        cy *= keep
        if not (cw.any() or cy.any()):
            return
        paint_w = white * shade[..., None]
        paint_y = (yel_a * (1 - hue_mix)[..., None] + yel_b * hue_mix[..., None]) * shade[..., None]
        alb *= (1 - cw - cy)[..., None]
        alb += paint_w * cw[..., None] + paint_y * cy[..., None]

    # ------------------------------------------------------------------ clutter
    def _draw_clutter(self, img: NDArray[np.uint16]) -> None:
        """Flat duckies, cones and boxes off the road, drawn with their lamp-lit colours."""
        rng, rs = self._rng, self.world.road
        placed = 0
        tries = 0
        sx, sy = self.world.size
        while placed < self.look.clutter and tries < 500:
            tries += 1
            x, y = rng.uniform(-0.3, sx + 0.3), rng.uniform(-0.3, sy + 0.3)
            if not self._off_road(x, y, rs.white_outer + 0.06):
                continue
            kind = ("duckie", "cone", "box")[int(rng.integers(3))]
            E = irradiance(np.array([[x]], np.float32), np.array([[y]], np.float32),
                           *self._lighting)[0, 0]
            cu, cv = self.to_texel(x, y)
            px = 1.0 / self.res
            shift = 4
            ctr = (round(float(cu) * 2 ** shift), round(float(cv) * 2 ** shift))

            def col(rgb: tuple[float, float, float],
                    _E: NDArray[np.float32] = E) -> tuple[float, ...]:
                return tuple(float(c) for c in np.clip(rgb_linear(rgb) * _E * RADIANCE_SCALE,
                                                        0, 65535))
            if kind == "duckie":
                r = rng.uniform(0.025, 0.04) * px
                ang = rng.uniform(0, 360)
                cv2.ellipse(img, ctr, (int(r * 1.3 * 16), int(r * 16)), ang, 0, 360,
                            col((235, 200, 30)), -1, cv2.LINE_AA, shift)
                bx = (ctr[0] + int(1.2 * r * 16 * math.cos(math.radians(ang))),
                      ctr[1] + int(1.2 * r * 16 * math.sin(math.radians(ang))))
                cv2.circle(img, bx, int(0.35 * r * 16), col((230, 110, 20)), -1, cv2.LINE_AA,
                           shift)
            elif kind == "cone":
                r = rng.uniform(0.03, 0.05) * px
                cv2.circle(img, ctr, int(r * 16), col((240, 90, 20)), -1, cv2.LINE_AA, shift)
                cv2.circle(img, ctr, int(0.55 * r * 16), col((240, 240, 240)), -1, cv2.LINE_AA,
                           shift)
                cv2.circle(img, ctr, int(0.3 * r * 16), col((240, 90, 20)), -1, cv2.LINE_AA,
                           shift)
            else:
                a, b = rng.uniform(0.05, 0.12, 2) * px
                ang = rng.uniform(0, 180)
                box = cv2.boxPoints(((float(cu), float(cv)), (float(a), float(b)), float(ang)))
                cv2.fillPoly(img, [np.round(box * 2 ** shift).astype(np.int32)],
                             col((150, 110, 70)), cv2.LINE_AA, shift)
            placed += 1

    def _off_road(self, x: float, y: float, clearance: float) -> bool:
        """Whether (x, y) is at least ``clearance`` from the yellow line of every road tile."""
        T = self.world.road.tile
        for t in self.world.tiles:
            r, c = t.cell
            if not (c * T - 0.3 <= x <= (c + 1) * T + 0.3
                    and r * T - 0.3 <= y <= (r + 1) * T + 0.3):
                continue
            lat, a = t.road_coords(np.array([x]), np.array([y]), T)
            length = T if t.turn == 0 else 0.25 * math.pi * T
            if abs(lat[0]) < clearance and -0.1 <= a[0] <= length + 0.1:
                return False
        return True


def _normal_quantile(p: float) -> float:
    """Quantile of the standard normal (Acklam's rational approximation, |err| < 1e-8)."""
    p = min(max(p, 1e-9), 1 - 1e-9)
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)
    if p < 0.02425:
        q = math.sqrt(-2 * math.log(p))
        return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / \
               ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1)
    if p > 1 - 0.02425:
        return -_normal_quantile(1 - p)
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / \
           (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1)
