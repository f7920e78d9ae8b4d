"""Per-frame image effects of a randomized world: what changes from one camera frame to the next.

In the order a camera produces them: a glare (a bright specular blob on the floor), motion
blur along the motion (yaw: horizontal, uniform; forward speed: vertical, growing towards the
image bottom with the floor's magnification), defocus blur (Gaussian), the exposure and white
balance of the room and of the frame together with the gain / colour cast / offset of
``fepilot.sim.camera.Effects`` (one 3-channel look-up table), sensor noise (a seeded bank of
noise frames, as ``Camera``) and JPEG compression.

The drawn values of a frame are a ``FrameDraw`` (``FrameEffects.draw``), applied by
``FrameEffects.apply``; ``FrameEffects(...)(img, rng, motion)`` does both.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.rover.camera import CameraCalibration
from fepilot.sim.camera import blur_below

Range = tuple[float, float]
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class FrameRanges:
    """Ranges (lo, hi) of the per-frame effects, drawn uniformly per frame.

    Attributes
    ----------
    exposure_ev : (float, float)
        Exposure change of the frame, stops (applied in linear light, gamma 2.2).
    wb_jitter : (float, float)
        White-balance change of the frame: red gain 1 + t, blue gain 1 - t.
    gain, cast, bias : (float, float)
        ``Effects``' brightness factor, per-channel relative gain deviation, additive offset
        (grey levels), on the display values.
    glare_prob : float
        Probability that a frame has a glare.
    glare_strength : (float, float)
        Peak brightness added by the glare, grey levels.
    glare_size : (float, float)
        Its horizontal standard deviation, a fraction of the image width (vertical: 0.6 to
        2 times that).
    blur_sigma : (float, float)
        Defocus (Gaussian) blur, pixels; below 0.1 none.
    noise_sigma : (float, float)
        Sensor noise standard deviation, grey levels.
    jpeg_quality : (float, float)
        JPEG quality; 100 or more: no compression.
    exposure_time : (float, float)
        Shutter time for the motion blur, s.
    """

    exposure_ev: Range = (0.0, 0.0)
    wb_jitter: Range = (0.0, 0.0)
    gain: Range = (1.0, 1.0)
    cast: Range = (0.0, 0.0)
    bias: Range = (0.0, 0.0)
    glare_prob: float = 0.0
    glare_strength: Range = (0.0, 0.0)
    glare_size: Range = (0.0, 0.0)
    blur_sigma: Range = (0.0, 0.0)
    noise_sigma: Range = (0.0, 0.0)
    jpeg_quality: Range = (100.0, 100.0)
    exposure_time: Range = (0.0, 0.0)


@dataclass(frozen=True)
class FrameDraw:
    """The effects of one frame (see ``FrameRanges`` for the meaning and units)."""

    exposure_ev: float = 0.0
    wb_jitter: float = 0.0
    gain: float = 1.0
    cast: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias: float = 0.0
    #: (u, v, sigma_u, sigma_v, strength, (b, g, r) factors), or None
    glare: tuple[float, float, float, float, float, tuple[float, float, float]] | None = None
    blur_sigma: float = 0.0
    noise_sigma: float = 0.0
    noise_pick: tuple[int, int, int] = (0, 0, 0)
    jpeg_quality: int = 100
    exposure_time: float = 0.0


class FrameEffects:
    """Draws and applies the per-frame effects of one world.

    Parameters
    ----------
    ranges : FrameRanges
    calibration : CameraCalibration
        The true camera (image size; the motion blur's pixels per radian and per metre).
    room : (float, float, float)
        The world's lighting, applied to every frame: exposure (stops), white-balance
        temperature t (red 1 + t, blue 1 - t) and tint g (green 1 + g).
    horizon_row : int
        First image row that sees the floor (glares lie below it).
    seed : int
        Seed of the noise bank.
    """

    NOISE_BANK = 4
    NOISE_SCALE = 32.0

    def __init__(self, ranges: FrameRanges, calibration: CameraCalibration,
                 room: tuple[float, float, float] = (0.0, 0.0, 0.0), horizon_row: int = 0,
                 seed: int = 0) -> None:
        self.ranges = ranges
        self.room = tuple(float(v) for v in room)
        self.shape = (calibration.height, calibration.width, 3)
        self.horizon_row = int(min(max(horizon_row, 0), calibration.height - 1))
        self._floor_top = self.horizon_row
        self._jpeg_top = (self.horizon_row // 16) * 16
        self._fx = float(calibration.K[0, 0])
        self._px_per_m = _forward_flow(calibration)  # (H,) vertical px per metre driven
        H, W = calibration.height, calibration.width
        self._noise: NDArray[np.uint8] | None = None
        if ranges.noise_sigma[1] > 0:
            z = np.random.default_rng(seed).standard_normal((self.NOISE_BANK, H + 16, W + 16, 3))
            self._noise = np.clip(np.rint(128.0 + self.NOISE_SCALE * z), 0, 255).astype(np.uint8)
        self._levels = (np.arange(256, dtype=np.float64) / 255.0)[:, None] ** 2.2  # linear
        nothing = FrameRanges()
        per_frame = all(getattr(ranges, f.name) == getattr(nothing, f.name)
                        for f in fields(ranges)
                        if f.name not in ("glare_strength", "glare_size", "exposure_time"))
        #: whether no frame is ever changed (nominal lighting and effects)
        self.is_identity = per_frame and self.room == (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ drawing
    def draw(self, rng: np.random.Generator) -> FrameDraw:
        """The effects of one frame (always the same number of draws from ``rng``)."""
        r = self.ranges

        def u(rr: Range) -> float:
            return float(rr[0] + (rr[1] - rr[0]) * rng.random())

        ev, wb, gain = u(r.exposure_ev), u(r.wb_jitter), u(r.gain)
        cast = tuple(u(r.cast) for _ in range(3))
        bias = u(r.bias)
        has_glare = bool(rng.random() < r.glare_prob)
        H, W = self.shape[:2]
        gu = float(rng.uniform(0, W))
        gv = float(rng.uniform(self.horizon_row, H))
        su = u(r.glare_size) * W
        sv = su * float(rng.uniform(0.6, 2.0))
        strength = u(r.glare_strength)
        tint = rng.uniform(0.85, 1.0, 3)
        tint[int(rng.integers(3))] = 1.0
        glare = (gu, gv, su, sv, strength, (float(tint[0]), float(tint[1]), float(tint[2])))
        blur, sigma = u(r.blur_sigma), u(r.noise_sigma)
        pick = (int(rng.integers(self.NOISE_BANK)), int(rng.integers(16)), int(rng.integers(16)))
        quality = round(u(r.jpeg_quality))
        t_exp = u(r.exposure_time)
        return FrameDraw(ev, wb, gain, (cast[0], cast[1], cast[2]), bias,
                         glare if has_glare and strength > 0 and su >= 0.5 else None,
                         blur, sigma, pick, quality, t_exp)

    def __call__(self, img: Image, rng: np.random.Generator | None = None,
                 motion: tuple[float, float] | None = None, inplace: bool = False) -> Image:
        """``apply(img, draw(rng), motion, inplace)``; without ``rng`` only the room's
        lighting."""
        return self.apply(img, self.draw(rng) if rng is not None else None, motion, inplace)

    # ------------------------------------------------------------------ applying
    def apply(self, img: Image, fd: FrameDraw | None, motion: tuple[float, float] | None = None,
              inplace: bool = False) -> Image:
        """Apply the frame's effects to a rendered BGR frame.

        ``motion`` is the robot's (v, omega) during the exposure (m/s, rad/s). Returns a new
        array, or ``img`` itself when nothing changes it; with ``inplace`` the glare is added
        to ``img`` itself (saves a copy when the caller owns the frame).
        """
        fd = fd or FrameDraw()
        top = self._floor_top  # rows above only show the background: blurs start here
        if fd.glare is not None:
            img = self._glare(img if inplace else img.copy(), fd.glare)
        if motion is not None and fd.exposure_time > 0:
            img = self._motion_blur(img, motion, fd.exposure_time)
        if fd.blur_sigma >= 0.1:
            img = blur_below(img, fd.blur_sigma, top)
        img = self._lighting(img, fd)
        if self._noise is not None and fd.noise_sigma > 0.05:
            k, oy, ox = fd.noise_pick
            H, W = img.shape[:2]
            a = fd.noise_sigma / self.NOISE_SCALE  # img + sigma z
            img = np.asarray(cv2.addWeighted(img, 1.0, self._noise[k, oy : oy + H, ox : ox + W],
                                             a, -128.0 * a), np.uint8)
        if fd.jpeg_quality < 100:
            # from the horizon's 16-px block row down: the same blocks as a whole-frame JPEG
            j0 = self._jpeg_top
            ok, buf = cv2.imencode(".jpg", img[j0:], [cv2.IMWRITE_JPEG_QUALITY, fd.jpeg_quality])
            if ok:
                out = np.empty_like(img)
                out[:j0] = img[:j0]
                out[j0:] = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                img = out
        return np.asarray(img, np.uint8)

    def lut(self, fd: FrameDraw) -> NDArray[np.uint8] | None:
        """The frame's lighting as a (256, 1, 3) look-up table, None when it is the identity:
        display value -> linear (gamma 2.2) x 2^ev x white balance -> display, then
        x gain (1 + cast_c) + bias."""
        ev_room, temp, tint = self.room
        ev = ev_room + fd.exposure_ev
        t = temp + fd.wb_jitter
        wb = np.array([1.0 - t, 1.0 + tint, 1.0 + t])  # B, G, R
        g = fd.gain * (1.0 + np.asarray(fd.cast))
        if ev == 0.0 and np.all(wb == 1.0) and np.all(g == 1.0) and fd.bias == 0.0:
            return None
        lin = self._levels * (2.0**ev * wb)[None, :]
        out = 255.0 * np.clip(lin, 0.0, 1.0) ** (1 / 2.2) * g[None, :] + fd.bias
        return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(256, 1, 3)

    def _lighting(self, img: Image, fd: FrameDraw) -> Image:
        lut = self.lut(fd)
        return img if lut is None else np.asarray(cv2.LUT(img, lut), np.uint8)

    def _glare(self, img: Image, glare: tuple[float, float, float, float, float,
                                              tuple[float, float, float]]) -> Image:
        u0, v0, su, sv, strength, tint = glare
        H, W = img.shape[:2]
        a, b = max(int(u0 - 3 * su), 0), min(int(u0 + 3 * su) + 1, W)
        c, d = max(int(v0 - 3 * sv), 0), min(int(v0 + 3 * sv) + 1, H)
        if a >= b or c >= d:
            return img
        step = 4  # the blob is smooth: computed on a coarse grid, resized to the ROI
        uu = np.arange(a, b + step, step, dtype=np.float32)
        vv = np.arange(c, d + step, step, dtype=np.float32)
        blob = np.outer(np.exp(-0.5 * ((vv - v0) / sv) ** 2),
                        np.exp(-0.5 * ((uu - u0) / su) ** 2)) * np.float32(strength)
        small = np.clip(blob[..., None] * np.asarray(tint, np.float32), 0, 255).astype(np.uint8)
        big = cv2.resize(small, ((len(uu) - 1) * step, (len(vv) - 1) * step),
                         interpolation=cv2.INTER_LINEAR)
        roi = img[c:d, a:b]
        cv2.add(roi, big[: d - c, : b - a], dst=roi)  # saturating, in place
        return img

    def _motion_blur(self, img: Image, motion: tuple[float, float], t_exp: float) -> Image:
        v, omega = motion
        kx = max(1, round(abs(omega) * t_exp * self._fx))  # yaw: horizontal, uniform
        # forward: vertical, per row, lengths rounded to steps of about sqrt(2) (few bands)
        steps = np.interp(abs(v) * t_exp * self._px_per_m, _LENGTHS, np.arange(len(_LENGTHS)))
        ky = _LENGTHS[np.rint(steps).astype(int)]  # the nearer of the two lengths around
        if kx == 1 and ky.max() == 1:
            return img
        top = self._floor_top  # the background above does not blur (it is smooth)
        ky[:top] = 1
        out = np.empty_like(img)
        out[:top] = img[:top]
        H = img.shape[0]
        starts = top + np.flatnonzero(np.diff(ky[top:], prepend=-1))
        for i, r0 in enumerate(starts):  # bands of rows with one vertical length
            r1 = int(starts[i + 1]) if i + 1 < len(starts) else H
            k = int(ky[r0])
            if kx == 1 and k == 1:
                out[r0:r1] = img[r0:r1]
                continue
            pad = k // 2 + 1
            lo, hi = max(int(r0) - pad, 0), min(r1 + pad, H)
            out[r0:r1] = cv2.blur(img[lo:hi], (kx, k))[r0 - lo : r0 - lo + (r1 - r0)]
        return out


_LENGTHS = np.array([1, 2, 3, 4, 6, 8, 11, 16, 23, 32, 45, 64, 90, 128])  # box lengths, px


def _forward_flow(cal: CameraCalibration) -> NDArray[np.float64]:
    """Per image row, how many pixels a floor point at the principal column moves vertically
    when the robot drives one metre forward (0 above the horizon)."""
    H = cal.height
    cx = float(cal.K[0, 2])
    uv = np.column_stack([np.full(H, cx), np.arange(H, dtype=np.float64)])
    g, ok = cal.image_to_ground(uv, exact=True)
    out = np.zeros(H)
    if ok.any():
        step = 0.001
        moved = cal.ground_to_image(g[ok] - [step, 0.0])  # the floor comes closer
        out[ok] = np.abs(moved[:, 1] - uv[ok, 1]) / step
    return out
