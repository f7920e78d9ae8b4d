"""From floor radiance to a camera's JPEG frame: optics, sensor, image processing.

Order, as in a camera: optics (specular glare of the lamps on the floor, veiling glare,
defocus, motion blur along the image motion, vignetting), sensor (exposure with a slowly
hunting auto-exposure, shot + read noise, colour noise at low resolution), processing (white
balance, saturation, gamma, 8 bits, JPEG).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .lens import CameraModel
from .texture import RADIANCE_SCALE, Lamp

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


@dataclass(frozen=True)
class Photometry:
    """Photometric and processing parameters of one camera.

    Attributes
    ----------
    exposure : float
        Gain from radiance to sensor signal (1 puts a lamp-lit white tape near full scale).
    auto_exposure : float
        Strength of the auto-exposure in [0, 1]: the gain is multiplied by
        ``(ae_target / mean signal) ** auto_exposure``, followed with a lag of ``ae_lag`` s
        (a dark view is brightened, so the white tape may clip).
    ae_target : float
        Mean signal the auto-exposure aims at (linear).
    ae_lag : float
        Time constant of the auto-exposure, s.
    exposure_wobble, exposure_period : float
        Relative amplitude and period (s) of auto-exposure hunting.
    white_balance : (float, float, float)
        R, G, B gains of the (imperfect) white balance.
    saturation : float
        Colour saturation of the processing (1 unchanged).
    vignetting : float
        Relative light loss at the image corners.
    glare : float
        Peak of a lamp's specular reflection on the floor, in full-scale units.
    glare_size : float
        Size of the reflections, relative to nominal.
    veil : float
        Veiling glare: fraction of the mean frame brightness added everywhere.
    exposure_time : float
        Shutter time, s (motion blur).
    defocus : float
        Gaussian blur sigma, px.
    read_noise : float
        Sensor noise sigma at black, full-scale units.
    shot_noise : float
        Signal-dependent noise: variance ``shot_noise * signal`` (full-scale units).
    chroma_noise : float
        Colour noise relative to the luminance noise (at half resolution).
    gamma : float
        Display gamma of the processing.
    jpeg_quality : int
        Quality of the frame's JPEG compression (the video adds its own).
    """

    exposure: float = 1.0
    auto_exposure: float = 0.5
    ae_target: float = 0.12
    ae_lag: float = 0.3
    exposure_wobble: float = 0.04
    exposure_period: float = 5.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    saturation: float = 1.0
    vignetting: float = 0.3
    glare: float = 0.35
    glare_size: float = 1.0
    veil: float = 0.01
    exposure_time: float = 0.012
    defocus: float = 0.5
    read_noise: float = 0.004
    shot_noise: float = 0.003
    chroma_noise: float = 0.5
    gamma: float = 2.2
    jpeg_quality: int = 80

    def __post_init__(self) -> None:
        for name in ("exposure", "exposure_period", "gamma", "glare_size", "ae_target", "ae_lag"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Photometry.{name} must be positive")
        for name in ("exposure_wobble", "saturation", "vignetting", "glare", "veil",
                     "exposure_time", "defocus", "read_noise", "shot_noise", "chroma_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Photometry.{name} must be non-negative")
        if not 0 <= self.auto_exposure <= 1:
            raise ValueError("Photometry.auto_exposure must be in [0, 1]")
        if not 10 <= self.jpeg_quality <= 100:
            raise ValueError("Photometry.jpeg_quality must be in [10, 100]")


class Imaging:
    """Applies ``Photometry`` to rendered radiance frames of one camera.

    Parameters
    ----------
    camera : CameraModel
        The true camera (for the image motion and the glare positions).
    photo : Photometry
    lamps : tuple of Lamp
        The lamps whose reflections the floor shows.
    rng : numpy.random.Generator
        Noise and the auto-exposure phase.
    """

    def __init__(self, camera: CameraModel, photo: Photometry, lamps: tuple[Lamp, ...],
                 rng: np.random.Generator) -> None:
        self.camera, self.photo, self.lamps, self.rng = camera, photo, lamps, rng
        lens = camera.lens
        W, H = lens.width, lens.height
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - lens.cx) ** 2 + (yy - lens.cy) ** 2) / (0.25 * (W * W + H * H))
        vig = np.clip(1.0 - photo.vignetting * r2 ** 1.5, 0.05, 1.0)
        wb = np.asarray(photo.white_balance[::-1], np.float32)  # B, G, R
        self.gain_map = (vig[..., None] * wb).astype(np.float32)
        self.phase = rng.uniform(0, 2 * math.pi)
        self._ae: tuple[float, float] | None = None  # (time, auto-exposure factor)
        # image motion (px) per metre forward and per radian of turn, at a floor point ahead
        g0 = np.array([[camera.mount.x + 0.25, 0.0]])
        p0, _ = camera.ground_to_pixel(g0)
        p1, _ = camera.ground_to_pixel(g0 - [[0.01, 0.0]])
        c, s = math.cos(-0.01), math.sin(-0.01)
        p2, _ = camera.ground_to_pixel(g0 @ np.array([[c, s], [-s, c]]))
        self.flow_v = (p1 - p0)[0] / 0.01
        self.flow_w = (p2 - p0)[0] / 0.01
        sig = photo.glare_size * 0.035 * lens.fx
        self._sprite_sigma = (sig, 2.2 * sig)

    def exposure_at(self, t: float) -> float:
        p = self.photo
        return p.exposure * (1 + p.exposure_wobble * math.sin(2 * math.pi * t / p.exposure_period
                                                              + self.phase))

    def glare_points(self, x: float, y: float, theta: float) -> list[tuple[float, float, float]]:
        """Image positions (u, v) and strengths of the lamps' mirror reflections on the floor."""
        C = self.camera.mount.centre
        c, s = math.cos(theta), math.sin(theta)
        out = []
        for lp in self.lamps:
            dx, dy = lp.x - x, lp.y - y
            lx, ly = c * dx + s * dy, -s * dx + c * dy  # lamp in the robot frame
            f = C[2] / (C[2] + lp.height)  # where the ray to the lamp's mirror image meets z=0
            px, py = C[0] + (lx - C[0]) * f, C[1] + (ly - C[1]) * f
            uv, ok = self.camera.ground_to_pixel(np.array([[px, py]]))
            if ok[0]:
                out.append((float(uv[0, 0]), float(uv[0, 1]), lp.power))
        return out

    def apply(self, radiance: NDArray[np.uint16], pose: tuple[float, float, float],
              v: float, omega: float, t: float) -> U8:
        """One BGR uint8 frame from rendered radiance at robot pose ``pose`` moving at
        (v, omega) at time t."""
        p = self.photo
        img = radiance.astype(np.float32) * np.float32(1.0 / RADIANCE_SCALE)
        for u, vv, power in self.glare_points(*pose):
            self._add_glare(img, u, vv, p.glare * power)
        if p.veil > 0:
            img += np.float32(p.veil * float(img.mean()))
        img = self._blur(img, v, omega)
        img *= self.gain_map
        img *= np.float32(self.exposure_at(t) * self._auto_exposure(img, t))
        self._noise(img)
        if p.saturation != 1.0:
            luma = cv2.transform(img, np.array([[0.114, 0.587, 0.299]], np.float32))
            img = cv2.addWeighted(img, p.saturation, cv2.merge([luma] * 3), 1 - p.saturation, 0)
        np.clip(img, 0.0, 1.0, out=img)
        cv2.pow(img, 1.0 / p.gamma, dst=img)
        out = cv2.convertScaleAbs(img, alpha=255.0)
        ok, enc = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(p.jpeg_quality)])
        return cv2.imdecode(enc, cv2.IMREAD_COLOR) if ok else out

    def _auto_exposure(self, img: F32, t: float) -> float:
        """The auto-exposure factor at time t, from the mean of the frame about to be taken."""
        p = self.photo
        if p.auto_exposure == 0:
            return 1.0
        mean = max(1e-4, float(img[::8, ::8].mean()) * self.exposure_at(t))
        want = (p.ae_target / mean) ** p.auto_exposure
        if self._ae is None:
            f = want
        else:
            t0, f0 = self._ae
            f = f0 + (want - f0) * (1 - math.exp(-max(0.0, t - t0) / p.ae_lag))
        self._ae = (t, f)
        return f

    def _add_glare(self, img: F32, u: float, v: float, amp: float) -> None:
        su, sv = self._sprite_sigma
        H, W = img.shape[:2]
        u0, u1 = max(0, int(u - 3 * su)), min(W, int(u + 3 * su) + 1)
        v0, v1 = max(0, int(v - 3 * sv)), min(H, int(v + 3 * sv) + 1)
        if u0 >= u1 or v0 >= v1:
            return
        gu = np.exp(-0.5 * ((np.arange(u0, u1, dtype=np.float32) - u) / su) ** 2)
        gv = np.exp(-0.5 * ((np.arange(v0, v1, dtype=np.float32) - v) / sv) ** 2)
        blob = (amp * gv[:, None] * gu[None, :]).astype(np.float32)
        img[v0:v1, u0:u1] += blob[..., None] * np.array([1.0, 0.98, 0.95], np.float32)

    def _blur(self, img: F32, v: float, omega: float) -> F32:
        p = self.photo
        flow = p.exposure_time * (v * self.flow_v + omega * self.flow_w)  # px during exposure
        length = float(np.hypot(*flow))
        if length < 0.75 and p.defocus < 0.3:
            return img
        r = int(min(12, math.ceil(0.5 * length + 2.5 * p.defocus + 1)))
        k = np.zeros((2 * r + 1, 2 * r + 1), np.float32)
        n = max(2, math.ceil(length * 2))
        for a in np.linspace(-0.5, 0.5, n):
            cx, cy = r + a * flow[0], r + a * flow[1]
            x0, y0 = math.floor(cx), math.floor(cy)
            fx, fy = cx - x0, cy - y0
            for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                              (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
                if 0 <= x0 + dx <= 2 * r and 0 <= y0 + dy <= 2 * r:
                    k[y0 + dy, x0 + dx] += w
        if p.defocus >= 0.3:
            k = cv2.GaussianBlur(k, (0, 0), p.defocus)
        k /= k.sum()
        return cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REFLECT)

    def _noise(self, img: F32) -> None:
        p = self.photo
        H, W = img.shape[:2]
        sigma = cv2.sqrt(np.maximum(img, 0) * np.float32(p.shot_noise)
                         + np.float32(p.read_noise ** 2))
        n = self._normal((H, W))
        noise = cv2.merge([n, n, n])
        if p.chroma_noise > 0:
            c = self._normal((H // 2, W // 2, 3))
            noise += np.float32(p.chroma_noise) * cv2.resize(c, (W, H),
                                                             interpolation=cv2.INTER_LINEAR)
        img += sigma * noise

    def _normal(self, shape: tuple[int, ...]) -> F32:
        """Standard normal draws from OpenCV's generator (fast), seeded from ``rng`` per call."""
        out = np.empty(shape, np.float32)
        cv2.setRNGSeed(int(self.rng.integers(2 ** 31)))
        cv2.randn(out.reshape(shape[0], -1), 0.0, 1.0)  # one channel: all entries drawn
        return out
