"""Rendering: per-pixel rays of the own lens, cast to the floor, texture looked up per frame.

Once per camera, every sample (``ss x ss`` per pixel) gets its ray through the lens and the
mount; a ray that meets the floor closer than the wall gets its floor point in the robot frame
and a pyramid level (the texture level whose texel matches the sample's footprint on the
floor, from the spacing of neighbouring samples); the others get the wall's azimuth and
elevation. Per frame, each level's floor points are moved by the robot's pose (one affine
``cv2.transform``) and looked up with bilinear ``cv2.remap`` in that level, the wall is looked
up in the panorama at azimuth + heading, and the samples are averaged to pixels
(``cv2.INTER_AREA``). The result is linear radiance (uint16, ``texture.RADIANCE_SCALE``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .background import Panorama
from .lens import CameraModel
from .texture import GroundTexture

U16 = NDArray[np.uint16]


@dataclass
class _Band:
    r0: int
    r1: int
    mask: NDArray[np.uint8] | None  # (r1 - r0, W), None when every sample of the rows is in
    data: NDArray[np.float32]  # floor points (r1 - r0, W, 2), or wall (column, row)


class _Layer:
    """Samples of image rows [r0, r1) at ``ss x ss`` per pixel: floor bands per level, wall."""

    def __init__(self, camera: CameraModel, ground: GroundTexture, panorama: Panorama,
                 r0: int, r1: int, ss: int, lod_bias: float) -> None:
        self.r0, self.r1, self.ss = r0, r1, ss
        W, H = camera.lens.width * ss, (r1 - r0) * ss
        u = (np.arange(W) + 0.5) / ss - 0.5
        v = r0 + (np.arange(H) + 0.5) / ss - 0.5
        uu, vv = np.meshgrid(u, v)
        rays = camera.pixel_rays(np.column_stack([uu.ravel(), vv.ravel()])).reshape(H, W, 3)
        G, floor, lv = _floor_samples(camera, ground, panorama, rays, lod_bias)
        self.floor_bands: list[tuple[int, _Band]] = []
        for level in range(len(ground.levels)):
            band = _band(floor & (lv == level), G)
            if band is not None:
                self.floor_bands.append((level, band))
        self.wall = _band(~floor, np.zeros((H, W, 2), np.float32))
        if self.wall is not None:  # the wall is smooth: looked up once per pixel, then enlarged
            b = self.wall
            pr0, pr1 = r0 + b.r0 // ss, r0 + -(-b.r1 // ss)
            uu, vv = np.meshgrid(np.arange(camera.lens.width, dtype=np.float64),
                                 np.arange(pr0, pr1, dtype=np.float64))
            wr = camera.pixel_rays(np.column_stack([uu.ravel(), vv.ravel()]))
            wr = wr.reshape(pr1 - pr0, camera.lens.width, 3)
            el = np.arctan2(wr[..., 2], np.hypot(wr[..., 0], wr[..., 1]))
            az = np.arctan2(wr[..., 1], wr[..., 0])
            prow = (el - panorama.elev_min) / panorama.elev_step - 0.5
            pcol = az * (panorama.width / (2 * math.pi)) - 0.5
            b.data = np.stack([pcol, np.clip(prow, 0, panorama.image.shape[0] - 1)],
                              axis=-1).astype(np.float32)
            self.wall_rows = ((pr0 - r0) * ss, (pr1 - r0) * ss)  # sample rows the lookup covers
        self.buf = np.zeros((H, W, 3), np.uint16)


class Renderer:
    """Draws the view of ``camera`` at a robot pose.

    Rows whose every pixel magnifies the finest texture level are sampled once per pixel
    (supersampling would add nothing there); the rows above at ``ss x ss`` per pixel.

    Parameters
    ----------
    camera : CameraModel
    ground : GroundTexture
    panorama : Panorama
    ss : int
        Samples per pixel along each axis (away from the magnified near rows).
    lod_bias : float
        Added to the pyramid level (negative: sharper, more aliasing).
    """

    def __init__(self, camera: CameraModel, ground: GroundTexture, panorama: Panorama,
                 ss: int = 2, lod_bias: float = 0.0) -> None:
        self.camera, self.ground, self.panorama, self.ss = camera, ground, panorama, int(ss)
        lens = camera.lens
        split = lens.height
        if self.ss > 1:  # near rows: floor everywhere and one texel >= one pixel
            uu, vv = np.meshgrid(np.arange(lens.width, dtype=np.float64),
                                 np.arange(lens.height, dtype=np.float64))
            rays = camera.pixel_rays(np.column_stack([uu.ravel(), vv.ravel()]))
            _, floor, lv = _floor_samples(camera, ground, panorama,
                                          rays.reshape(lens.height, lens.width, 3), -0.5)
            fine = (floor & (lv == 0)).all(axis=1)
            split = lens.height
            while split > 0 and fine[split - 1]:
                split -= 1
        self.layers = [_Layer(camera, ground, panorama, r0, r1, s, lod_bias)
                       for r0, r1, s in ((0, split, self.ss), (split, lens.height, 1)) if r1 > r0]
        self.split = split
        self._out = np.zeros((lens.height, lens.width, 3), np.uint16)

    def render(self, x: float, y: float, theta: float) -> U16:
        """Linear radiance (H, W, 3) uint16 of the view from robot pose (x, y, theta)."""
        g, out = self.ground, self._out
        c, s = math.cos(theta), math.sin(theta)
        for layer in self.layers:
            buf = layer.buf
            for level, b in layer.floor_bands:
                # level-l texel i sits at level-0 texel 2^l i (cv2.pyrDown), and level-0
                # texel j at x0 + (j + 1/2) res
                k, o = 1.0 / (g.res * 2 ** level), 0.5 / 2 ** level
                M = np.array([[c * k, -s * k, (x - g.x0) * k - o],
                              [s * k, c * k, (y - g.y0) * k - o]], np.float32)
                maps = cv2.transform(b.data, M)
                _lookup(g.levels[level], maps, None, b, buf, cv2.BORDER_REFLECT)
            if layer.wall is not None:
                b = layer.wall
                turn = np.float32(theta * self.panorama.width / (2 * math.pi))
                mx = np.mod(b.data[..., 0] + turn, np.float32(self.panorama.width))
                img = cv2.remap(self.panorama.image, mx, b.data[..., 1], cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_WRAP)
                w0, w1 = layer.wall_rows
                if layer.ss > 1:
                    img = cv2.resize(img, (buf.shape[1], w1 - w0), interpolation=cv2.INTER_LINEAR)
                img = img[b.r0 - w0: b.r1 - w0]
                if b.mask is None:
                    buf[b.r0:b.r1] = img
                else:
                    cv2.copyTo(img, b.mask, buf[b.r0:b.r1])
            dst = out[layer.r0:layer.r1]
            if layer.ss == 1:
                dst[:] = buf
            else:
                cv2.resize(buf, (dst.shape[1], dst.shape[0]), dst=dst,
                           interpolation=cv2.INTER_AREA)
        return out.copy()


def _floor_samples(camera: CameraModel, ground: GroundTexture, panorama: Panorama,
                   rays: NDArray[np.float64], lod_bias: float
                   ) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.int32]]:
    """Floor points (H, W, 2) of sample rays (H, W, 3), whether each meets the floor before
    the wall, and its texture level (from the spacing of neighbouring samples)."""
    C = camera.mount.centre
    down = rays[..., 2] < -1e-9
    t = np.where(down, -C[2] / np.where(down, rays[..., 2], -1.0), np.inf)
    with np.errstate(invalid="ignore"):
        gx, gy = C[0] + t * rays[..., 0], C[1] + t * rays[..., 1]
        reach = np.hypot(gx - C[0], gy - C[1])
    floor = down & (reach <= panorama.radius)
    G = np.stack([np.where(floor, gx, C[0]), np.where(floor, gy, C[1])], axis=-1)
    H, W = floor.shape
    du, dv = np.zeros((H, W)), np.zeros((H, W))
    if W > 1:
        du[:, :-1] = np.hypot(*(G[:, 1:] - G[:, :-1]).transpose(2, 0, 1))
        du[:, -1] = du[:, -2]
    if H > 1:
        dv[:-1] = np.hypot(*(G[1:] - G[:-1]).transpose(2, 0, 1))
        dv[-1] = dv[-2]
    fp = np.maximum(du, dv)
    n_lv = len(ground.levels)
    lv = np.floor(np.log2(np.maximum(fp, 1e-9) / ground.res) + 0.5 + lod_bias)
    return G.astype(np.float32), floor, np.clip(lv, 0, n_lv - 1).astype(np.int32)


def _lookup(tex: U16, m1: NDArray[np.float32], m2: NDArray[np.float32] | None, b: _Band,
            buf: U16, border: int) -> None:
    dst = buf[b.r0:b.r1]
    if b.mask is None:
        cv2.remap(tex, m1, m2, cv2.INTER_LINEAR, dst=dst, borderMode=border)
    else:
        img = cv2.remap(tex, m1, m2, cv2.INTER_LINEAR, borderMode=border)
        cv2.copyTo(img, b.mask, dst)


def _band(mask: NDArray[np.bool_], data: NDArray[np.float32]) -> _Band | None:
    rows = np.nonzero(mask.any(axis=1))[0]
    if len(rows) == 0:
        return None
    r0, r1 = int(rows[0]), int(rows[-1]) + 1
    m = mask[r0:r1]
    return _Band(r0, r1, None if m.all() else m.astype(np.uint8),
                 np.ascontiguousarray(data[r0:r1]))
