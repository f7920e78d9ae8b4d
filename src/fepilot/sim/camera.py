"""The onboard camera: a 640 x 480 BGR view of the track from the simulated robot.

The floor (road surface, white outer lines, yellow dashed centre line, the ground beyond the
road) is rasterized once per track into a top-down texture. Every image pixel's ray is
intersected with the floor once per camera (through the calibration's distortion and
image -> ground homography), which gives its ground point in the robot frame; a frame is then
one affine map of those points to texture coordinates and one ``cv2.remap`` (the near rows,
where the texture is magnified at least 2x, from a half-resolution grid upsampled bilinearly:
``Appearance.half_res_near``). Pixels whose ray misses the floor, or meets it beyond
``max_range``, show the background (a wall: a vertical gradient, or any panorama that turns
with the robot). Lighting (gain, colour cast, offset), blur and sensor noise are applied
afterwards. ``fepilot.sim.randomize`` builds randomized worlds on this renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.rover.camera import CameraCalibration

Range = tuple[float, float]
BGR = tuple[int, int, int]


class _MarkingLike(Protocol):
    color: str
    polygon: Any


class TrackLike(Protocol):
    """What the camera needs of a track (``fepilot.sim.track.Track`` provides it)."""

    def markings(self) -> list[Any]: ...
    def bounds(self) -> tuple[float, float, float, float]: ...


def _check_bgr(name: str, value: BGR) -> None:
    if len(value) != 3 or not all(isinstance(c, int) and 0 <= c <= 255 for c in value):
        raise ValueError(f"Appearance.{name} must be three integers in [0, 255], got {value!r}")


@dataclass(frozen=True)
class Appearance:
    """Colours (BGR) and texture settings of the rendered world.

    Attributes
    ----------
    road, floor, white, yellow, wall_top, wall_bottom : (int, int, int)
        Colours of the road surface, the ground beyond the road, the two paints and the
        background (a vertical gradient from the image top to the horizon).
    texture_res : float
        Ground size of one texture pixel, m.
    road_margin : float
        The road surface extends this far from the nearest marking, m (covers the lanes).
    mottle : float
        Amplitude of the smooth random texture of road and floor, grey levels.
    max_range : float
        Floor points farther than this from the robot show the background, m.
    margin : float
        Extra floor around the track's bounds inside the texture, m.
    seed : int
        Seed of the texture's mottling and of the sensor-noise bank.
    half_res_near : bool
        Render the near rows, where one texel covers at least 2 x 2 pixels, at half
        resolution and upsample them bilinearly (a quarter fewer remapped pixels for the default
        camera; the picture differs only inside the anti-aliased paint edges).
    exact_paint : bool
        Rasterize the paint by its exact area coverage (4 x 4 supersampling). The default,
        OpenCV's anti-aliased polygon fill, widens every painted polygon by about 0.7 texel
        on each side (a line 2.8 mm wider than its geometry at 2 mm texels).
    """

    road: BGR = (46, 44, 42)
    floor: BGR = (125, 100, 72)
    white: BGR = (226, 228, 230)
    yellow: BGR = (30, 196, 238)
    wall_top: BGR = (168, 160, 150)
    wall_bottom: BGR = (120, 112, 104)
    texture_res: float = 0.002
    road_margin: float = 0.12
    mottle: float = 5.0
    max_range: float = 3.0
    margin: float = 0.6
    seed: int = 0
    half_res_near: bool = True
    exact_paint: bool = False

    def __post_init__(self) -> None:
        for name in ("half_res_near", "exact_paint"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Appearance.{name} must be a bool, got {getattr(self, name)!r}")
        for name in ("road", "floor", "white", "yellow", "wall_top", "wall_bottom"):
            _check_bgr(name, getattr(self, name))
        for name in ("texture_res", "road_margin", "max_range", "margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Appearance.{name} must be positive, got {v!r}")
        if not (math.isfinite(self.mottle) and self.mottle >= 0):
            raise ValueError(f"Appearance.mottle must be >= 0, got {self.mottle!r}")


@dataclass(frozen=True)
class Effects:
    """Ranges (lo, hi) of the per-frame image effects, drawn uniformly when an rng is given.

    Without an rng a frame uses each range's midpoint and no noise.

    Attributes
    ----------
    gain : (float, float)
        Overall brightness factor.
    cast : float
        Maximal relative per-channel gain deviation (colour temperature), e.g. 0.08.
    bias : (float, float)
        Additive offset, grey levels.
    blur_sigma : (float, float)
        Gaussian blur standard deviation, pixels (below 0.1: no blur).
    noise_sigma : (float, float)
        Additive Gaussian sensor noise standard deviation, grey levels.
    """

    gain: Range = (0.6, 1.4)
    cast: float = 0.08
    bias: Range = (-12.0, 12.0)
    blur_sigma: Range = (0.0, 1.2)
    noise_sigma: Range = (0.0, 6.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "cast":
                if not (math.isfinite(v) and 0 <= v < 0.5):
                    raise ValueError(f"Effects.cast must be in [0, 0.5), got {v!r}")
                continue
            if len(v) != 2 or not all(map(math.isfinite, v)) or v[0] > v[1]:
                raise ValueError(f"Effects.{f.name} must be a (lo, hi) pair with lo <= hi")
        if self.gain[0] <= 0 or self.blur_sigma[0] < 0 or self.noise_sigma[0] < 0:
            raise ValueError("Effects: gain must be > 0, blur and noise >= 0")

    @classmethod
    def none(cls) -> Effects:
        """No lighting change, blur or noise."""
        return cls((1.0, 1.0), 0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Effects:
        """Build from a mapping; an unknown key is an error that names it."""
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ValueError(f"unknown Effects key {key!r}")
        values: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                  for k, v in data.items()}
        return cls(**values)


@dataclass
class Texture:
    """A top-down BGR floor image: row 0 at world y = ``y1``, column 0 at world x = ``x0``,
    ``Appearance.texture_res`` metres per pixel, y up (rows go down)."""

    image: NDArray[np.uint8]
    x0: float
    y1: float
    #: the same texture transposed (rows <-> columns), for views along the x axis: remap
    #: reads an image row of texels along a texture row then, which is what caches like
    image_t: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        if self.image_t is None:
            self.image_t = np.ascontiguousarray(self.image.transpose(1, 0, 2))


class Camera:
    """The simulated onboard camera.

    Parameters
    ----------
    calibration : CameraCalibration, optional
        Intrinsics, distortion and image -> ground homography; the image size is its size.
        Default: ``CameraCalibration.default()`` (640 x 480, Duckiebot-like).
    appearance : Appearance, optional
    effects : Effects, optional
        Lighting / blur / noise ranges (default ``Effects()``).
    background : ndarray (H, P, 3) uint8, optional
        What the pixels that do not see the floor show, instead of the wall gradient: a
        panorama of P >= W columns over 360 degrees of heading (P = W: fixed in the image),
        read from column ``round(-theta P / 2 pi) mod P`` on (so it turns with the robot).
    exact_distortion : bool
        Invert the lens model exactly (``CameraCalibration.rectify(exact=True)``) when
        casting the rays; needed for strong wide-angle distortion. Default: OpenCV's
        iterative inverse, as before.
    """

    NOISE_BANK = 4
    NOISE_SCALE = 32.0

    def __init__(
        self,
        calibration: CameraCalibration | None = None,
        appearance: Appearance | None = None,
        effects: Effects | None = None,
        *,
        background: NDArray[np.uint8] | None = None,
        exact_distortion: bool = False,
    ) -> None:
        self.calibration = calibration or CameraCalibration.default()
        self.exact_distortion = bool(exact_distortion)
        self.appearance = appearance or Appearance()
        self.effects = effects if effects is not None else Effects()
        cal, app = self.calibration, self.appearance
        W, H = cal.width, cal.height
        self.shape = (H, W, 3)
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        g, ok = cal.image_to_ground(np.column_stack([uu.ravel(), vv.ravel()]),
                                    self.exact_distortion)
        ok &= np.hypot(g[:, 0], g[:, 1]) <= app.max_range
        ok = ok.reshape(H, W)
        rows = np.flatnonzero(ok.any(axis=1))
        self._r0 = int(rows[0]) if len(rows) else H
        g = g.reshape(H, W, 2)[self._r0 :]
        ok_b = ok[self._r0 :]
        near = self._near_grid(g, ok_b) if app.half_res_near else None
        #: block rows [0, rs) are rendered at full resolution, [rs, end) from the half grid
        self._rs = near[0] if near is not None else len(ok_b)
        self._near = near
        gf = g[: self._rs]
        self._gx = np.ascontiguousarray(np.where(ok_b[: self._rs], gf[..., 0], 0.0), np.float32)
        self._gy = np.ascontiguousarray(np.where(ok_b[: self._rs], gf[..., 1], 0.0), np.float32)
        t = np.clip(np.arange(H) / max(self._r0, 1), 0.0, 1.0)[:, None, None]
        top, bot = np.array(app.wall_top, float), np.array(app.wall_bottom, float)
        wall = top + (bot - top) * t  # vertical gradient down to the horizon
        self._wall = np.ascontiguousarray(np.broadcast_to(wall, (H, W, 3)).astype(np.uint8))
        # background pixels of the full-resolution rows, as a cv2.copyTo mask
        self._sky_mask = np.where(ok_b[: self._rs], 0, 255).astype(np.uint8)
        self._wall_block = np.ascontiguousarray(self._wall[self._r0 : self._r0 + self._rs])
        self._pano: NDArray[np.uint8] | None = None
        if background is not None:
            self.set_background(background)
        rng = np.random.default_rng(app.seed)
        # unit-variance noise as uint8 (128 + 32 z, |z| <= 4), cropped at random offsets per
        # frame: adding two uint8 images is OpenCV's fast path
        z = rng.standard_normal((self.NOISE_BANK, H + 16, W + 16, 3))
        self._noise = np.clip(np.rint(128.0 + self.NOISE_SCALE * z), 0, 255).astype(np.uint8)
        self._texture: tuple[Any, Texture] | None = None
        self._levels = np.arange(256, dtype=np.float64)[:, None]  # grey levels, (256, 1)

    @property
    def horizon_row(self) -> int:
        """The first image row with a pixel that sees the floor within ``max_range``."""
        return self._r0

    def set_background(self, background: NDArray[np.uint8] | None) -> None:
        """Show ``background`` (see the class docstring) where no floor is seen; None: the
        appearance's wall gradient."""
        if background is None:
            self._pano = None
            return
        H, W = self.shape[:2]
        bg = np.asarray(background)
        if bg.dtype != np.uint8 or bg.ndim != 3 or bg.shape[0] != H or bg.shape[2] != 3 \
                or bg.shape[1] < W:
            raise ValueError(f"Camera background must be a ({H}, P >= {W}, 3) uint8 image, "
                             f"got {bg.dtype} {bg.shape}")
        # the panorama plus its first W columns again, so that any window is one slice
        self._pano = np.ascontiguousarray(np.concatenate([bg, bg[:, :W]], axis=1))

    def _near_grid(self, g: NDArray[np.float64], ok: NDArray[np.bool_]
                   ) -> tuple[int, NDArray[np.float32], NDArray[np.float32]] | None:
        """The near part of the block (floor points g (h, W, 2), validity ok (h, W)): its first
        row rs, where from there down one pixel covers at most half a texel in both
        directions, and the floor points (x, y) of a half-resolution grid over it (one sample
        per 2 x 2 pixels, padded by one sample on every side). None when too small."""
        res = self.appearance.texture_res
        h, W = ok.shape
        lat = np.hypot(*np.moveaxis(np.diff(g, axis=1), -1, 0)).max(axis=1)  # per row
        lon = np.hypot(*np.moveaxis(np.diff(g, axis=0), -1, 0)).max(axis=1)
        fine = (lat <= 0.5 * res) & (np.append(lon, lon[-1:]) <= 0.5 * res) & ok.all(axis=1)
        coarse = np.flatnonzero(~fine)
        rs = int(coarse[-1]) + 1 if len(coarse) else 0
        if h - rs < 8:
            return None
        nh, nw = (h - rs + 1) // 2 + 2, (W + 1) // 2 + 2
        # sample j covers pixels base + 2j, base + 2j + 1: its centre is at base + 2j + 0.5
        uu, vv = np.meshgrid(2.0 * np.arange(nw) - 1.5,
                             2.0 * np.arange(nh) + (self._r0 + rs - 1.5))
        gh, okh = self.calibration.image_to_ground(np.column_stack([uu.ravel(), vv.ravel()]),
                                                   self.exact_distortion)
        if not okh.all():
            return None
        gh = gh.reshape(nh, nw, 2).astype(np.float32)
        return rs, np.ascontiguousarray(gh[..., 0]), np.ascontiguousarray(gh[..., 1])

    # ------------------------------------------------------------------ texture
    def texture(self, track: TrackLike) -> Texture:
        """The top-down texture of ``track`` (built on first use, then cached)."""
        if self._texture is not None and self._texture[0] is track:
            return self._texture[1]
        tex = build_texture(track, self.appearance)
        self._texture = (track, tex)
        return tex

    def set_texture(self, track: TrackLike, texture: Texture) -> None:
        """Render ``track`` (this very object) with ``texture`` instead of ``build_texture``'s;
        its resolution must be ``appearance.texture_res``."""
        self._texture = (track, texture)

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        track: TrackLike,
        x: float,
        y: float,
        theta: float,
        rng: np.random.Generator | None = None,
        others: Any = None,
    ) -> NDArray[np.uint8]:
        """Render the onboard view at robot pose (x, y, theta) (world m, rad).

        ``others`` (K, 3): the world poses of other robots, drawn as boxes of a Duckiebot's
        footprint and height (:meth:`draw_robots`).

        Returns
        -------
        ndarray (H, W, 3) uint8, BGR
            With ``rng``, lighting, blur and noise are drawn from ``effects``; without, the
            midpoints of its ranges are used and no noise is added.
        """
        if not all(math.isfinite(v) for v in (x, y, theta)):
            raise ValueError("Camera.render: the pose must be finite")
        tex = self.texture(track)
        res = self.appearance.texture_res
        c, s = math.cos(theta), math.sin(theta)
        # world = R(theta) p_robot + (x, y); texture column/row of a world point (pixel centres)
        ax, bx, cx = c / res, -s / res, (x - tex.x0) / res - 0.5
        ay, by, cy = -s / res, -c / res, (tex.y1 - y) / res - 0.5
        out = np.empty(self.shape, np.uint8)
        if self._pano is None:
            wall, wall_block = self._wall, self._wall_block
        else:  # the panorama's window at this heading
            P = self._pano.shape[1] - self.shape[1]
            off = round(-theta * P / (2.0 * math.pi)) % P
            wall = self._pano[:, off : off + self.shape[1]]
            wall_block = wall[self._r0 : self._r0 + self._rs]
        out[: self._r0] = wall[: self._r0]
        fl = self.appearance.floor
        border = (fl[0], fl[1], fl[2])
        block = out[self._r0 :]
        # an image row is a lateral line on the floor: when the robot looks along x, that line
        # runs down a texture column, so the transposed texture is read instead (same result)
        along_x = abs(c) > abs(s) and tex.image_t is not None
        src = tex.image_t if along_x else tex.image
        assert src is not None

        def lookup(gx: Any, gy: Any, dst: Any = None) -> Any:
            mx = cv2.addWeighted(gx, ax, gy, bx, cx)
            my = cv2.addWeighted(gx, ay, gy, by, cy)
            m1, m2 = (my, mx) if along_x else (mx, my)
            return cv2.remap(src, m1, m2, cv2.INTER_LINEAR, dst=dst,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=border)

        far = block[: self._rs]
        lookup(self._gx, self._gy, far)
        cv2.copyTo(wall_block, self._sky_mask, far)
        if self._near is not None:
            half = lookup(self._near[1], self._near[2])
            up = cv2.resize(half, (2 * half.shape[1], 2 * half.shape[0]),
                            interpolation=cv2.INTER_LINEAR)
            near = block[self._rs :]
            near[...] = up[2 : 2 + near.shape[0], 2 : 2 + near.shape[1]]  # drop the padding
        if others is not None and len(others):
            self.draw_robots(out, (x, y, theta), others)
        return self._effects(out, rng)

    #: A Duckiebot as the camera sees it: footprint (m), height (m), body and top colours (BGR).
    ROBOT_BOX = (0.18, 0.13, 0.10)
    ROBOT_SIDE, ROBOT_TOP = (38, 38, 42), (70, 70, 78)

    def draw_robots(self, img: NDArray[np.uint8], pose: tuple[float, float, float],
                    others: Any) -> NDArray[np.uint8]:
        """Draw other robots (K, 3 world poses) into ``img`` seen from ``pose``: boxes of a
        Duckiebot's footprint and height, their visible faces filled far to near; a box with a
        corner behind the camera is not drawn."""
        o = np.asarray(others, dtype=np.float64).reshape(-1, 3)
        L, W, Hb = self.ROBOT_BOX
        base = np.array([[L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2]])
        c0, s0 = math.cos(pose[2]), math.sin(pose[2])
        ci, si = np.cos(o[:, 2]), np.sin(o[:, 2])
        wx = o[:, None, 0] + ci[:, None] * base[:, 0] - si[:, None] * base[:, 1]  # (K, 4)
        wy = o[:, None, 1] + si[:, None] * base[:, 0] + ci[:, None] * base[:, 1]
        dx, dy = wx - pose[0], wy - pose[1]  # into the camera robot's frame
        rx, ry = c0 * dx + s0 * dy, -s0 * dx + c0 * dy
        K = len(o)
        pts = np.concatenate([np.stack([rx, ry, np.zeros_like(rx)], -1),
                              np.stack([rx, ry, np.full_like(rx, Hb)], -1)], axis=1)  # (K, 8, 3)
        uv, depth = self.calibration.project(pts.reshape(-1, 3))
        uv, depth = uv.reshape(K, 8, 2), depth.reshape(K, 8)
        faces = [(0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7), (4, 5, 6, 7)]
        order = np.argsort(-depth.mean(axis=1))  # the farthest first
        for k in order:  # a few robots in view
            if (np.any(depth[k] < 0.02) or np.hypot(rx[k].mean(), ry[k].mean()) > 4.0
                    or not np.all(np.abs(uv[k]) < 1e5)):  # behind, far, or off any image
                continue
            polys = sorted(faces, key=lambda f: -float(depth[k, list(f)].mean()))
            for f in polys:
                color = self.ROBOT_TOP if f == faces[-1] else self.ROBOT_SIDE
                cv2.fillConvexPoly(img, np.round(uv[k, list(f)] * 16).astype(np.int32), color,
                                   cv2.LINE_AA, 4)
        return img

    def _effects(self, img: Any, rng: np.random.Generator | None) -> NDArray[np.uint8]:
        """Blur, lighting and noise of a frame ``img`` that this camera rendered (changed in
        place)."""
        e = self.effects

        def draw(r: Range) -> float:
            return float(rng.uniform(r[0], r[1])) if rng is not None else 0.5 * (r[0] + r[1])

        gain, bias, blur = draw(e.gain), draw(e.bias), draw(e.blur_sigma)
        cast = rng.uniform(-e.cast, e.cast, 3) if rng is not None else np.zeros(3)
        g = gain * (1.0 + cast)
        if blur >= 0.1:  # on the floor rows; the background above is smooth (or far)
            img = blur_below(img, blur, self._r0)
        if np.any(np.abs(g - 1.0) > 1e-6) or abs(bias) > 1e-6:
            # per-channel gain and offset, out = g_c in + bias, as one lookup table (256, 1, 3)
            # (it commutes with the blur up to rounding)
            lut = np.clip(np.rint(self._levels * g[None, :] + bias), 0, 255).astype(np.uint8)
            img = cv2.LUT(img, lut.reshape(256, 1, 3), dst=img)
        if rng is not None and e.noise_sigma[1] > 0:
            sigma = float(rng.uniform(*e.noise_sigma))
            if sigma > 0.05:
                k = int(rng.integers(self.NOISE_BANK))
                oy, ox = (int(v) for v in rng.integers(0, 16, 2))
                H, W = img.shape[:2]
                noise = self._noise[k, oy : oy + H, ox : ox + W]
                a = sigma / self.NOISE_SCALE  # img + sigma z
                img = cv2.addWeighted(img, 1.0, noise, a, -128.0 * a, dst=img)
        return np.asarray(img, np.uint8)


def blur_below(img: NDArray[np.uint8], sigma: float, top: int) -> NDArray[np.uint8]:
    """Gaussian (defocus) blur of the rows from ``top`` down (the floor), kernel truncated at
    2.5 sigma; the rows above (the smooth background) are copied. A new array."""
    k = 2 * math.ceil(2.5 * sigma) + 1
    lo = max(top - k, 0)  # the rows just above are read as the kernel's support
    out = np.empty_like(img)
    out[:top] = img[:top]
    out[top:] = cv2.GaussianBlur(img[lo:], (k, k), sigma)[top - lo :]
    return out


def paint_mask(polygons: list[Any], x0: float, y1: float, w: int, h: int, res: float,
               exact: bool = False) -> NDArray[np.uint8]:
    """Coverage (h, w) uint8 (255 = fully painted) of convex ground polygons (world metres)
    on the texture grid of ``build_texture`` (texel (0, 0) centred at (x0 + res/2, y1 - res/2)).

    ``exact``: fill a 4 x 4 supersampled grid without anti-aliasing and average it. OpenCV's
    plain fill takes the samples from the rounded first to the rounded last vertex position,
    one sample too many per row and column; the polygon is moved up-left by half a sample and
    the mask eroded by 2 x 2 (which drops the first sample of each run), so that the coverage
    is unbiased (about 0.1 texel rms per edge). Else OpenCV's anti-aliased fill (about 0.7
    texel per side too wide).
    """
    shift, ss = 4, (4 if exact else 1)
    off = 1.0 if exact else 0.5  # pixel centres at integers; exact: half a sample more

    def poly_px(polygon: Any) -> NDArray[np.int32]:
        p = np.asarray(polygon, dtype=np.float64)
        px = np.column_stack([(p[:, 0] - x0) / res, (y1 - p[:, 1]) / res]) * ss - off
        return np.round(px * (1 << shift)).astype(np.int32)

    mask = np.zeros((h * ss, w * ss), np.uint8)
    if exact:  # one convex polygon at a time: their union, even where they overlap
        for q in polygons:
            cv2.fillConvexPoly(mask, poly_px(q), (255,), lineType=cv2.LINE_8, shift=shift)
    elif polygons:  # one call (even-odd over overlapping polygons; the markings do not overlap)
        cv2.fillPoly(mask, [poly_px(q) for q in polygons], (255,), lineType=cv2.LINE_AA,
                     shift=shift)
    if exact:
        eroded = cv2.erode(mask, np.ones((2, 2), np.uint8))
        return np.asarray(cv2.resize(eroded, (w, h), interpolation=cv2.INTER_AREA), np.uint8)
    return mask


def texture_frame(track: TrackLike, app: Appearance) -> tuple[float, float, int, int]:
    """The texture grid over a track's bounds plus ``app.margin``: world x of column 0's left
    edge, world y of row 0's top edge, width and height in texels (``app.texture_res`` each).
    """
    xmin, ymin, xmax, ymax = track.bounds()
    res = app.texture_res
    x0, y0 = xmin - app.margin, ymin - app.margin
    x1, y1 = xmax + app.margin, ymax + app.margin
    w, h = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    if w * h > 60_000_000:
        raise ValueError(f"track texture of {w}x{h} pixels is too large; raise texture_res")
    return x0, y1, w, h


def build_texture(track: TrackLike, app: Appearance) -> Texture:
    """Rasterize a track's markings into a top-down BGR texture (row 0 at the top, y up)."""
    x0, y1, w, h = texture_frame(track, app)
    res = app.texture_res
    rng = np.random.default_rng(app.seed)

    def mottled(color: BGR) -> NDArray[np.float32]:
        small = rng.standard_normal((max(h // 40, 2), max(w // 40, 2))).astype(np.float32)
        field = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) * app.mottle
        return np.asarray(color, np.float32)[None, None, :] + field[..., None]

    marks = track.markings()
    paint = {color: paint_mask([m.polygon for m in marks if m.color == color], x0, y1, w, h,
                               res, app.exact_paint) for color in ("white", "yellow")}
    painted = cv2.max(paint["white"], paint["yellow"])
    dist = cv2.distanceTransform(np.where(painted > 0, 0, 255).astype(np.uint8), cv2.DIST_L2, 5)
    road = np.clip((app.road_margin / res - dist) * 0.5 + 0.5, 0, 1)[..., None]  # soft edge
    img = mottled(app.floor) * (1 - road) + mottled(app.road) * road
    for color, value in (("white", app.white), ("yellow", app.yellow)):
        a = paint[color].astype(np.float32)[..., None] / 255.0
        img = img * (1 - a) + np.asarray(value, np.float32) * a
    return Texture(np.clip(img + 0.5, 0, 255).astype(np.uint8), x0, y1)


_Texture = Texture  # the former private name
