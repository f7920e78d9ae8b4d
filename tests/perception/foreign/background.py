"""The room around the tile world: a cylindrical wall at a fixed distance, and the ceiling.

The wall is a cylinder of radius ``radius`` about the camera (far away features do not
move with the robot's translation, only with its heading), ``wall_height`` high, with a
skirting board, doors, windows (bright), furniture and posters; above it, the ceiling with
light panels. Stored as a panorama: columns are azimuth (world frame, counter-clockwise from
east, ``width`` columns for 360 deg), rows elevation from ``elev_min`` (the wall's foot, seen
from the camera height) up, ``elev_step`` rad per row. Linear radiance in uint16 as in
``texture``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from .texture import RADIANCE_SCALE, NoiseField, rgb_linear

WALL_COLOURS = ((226, 222, 212), (205, 200, 190), (188, 196, 204), (214, 206, 178),
                (176, 190, 168), (232, 232, 232), (150, 150, 155))


class Panorama:
    """The wall and ceiling panorama.

    Parameters
    ----------
    rng : numpy.random.Generator
    cam_height : float
        Camera height above the floor, m (sets the elevation of the wall's foot).
    radius : float
        Distance of the wall from the camera, m.
    brightness : float
        Radiance of a white wall, relative to the floor's lighting.
    wall_height : float
        m.
    width : int
        Columns for 360 deg.
    """

    def __init__(self, rng: np.random.Generator, cam_height: float, radius: float,
                 brightness: float = 0.5, wall_height: float = 2.6, width: int = 2048) -> None:
        self.radius, self.width = float(radius), int(width)
        self.elev_min = -math.atan2(cam_height, radius) - 0.01
        self.elev_step = 2 * math.pi / width
        elev_max = math.radians(80.0)
        rows = math.ceil((elev_max - self.elev_min) / self.elev_step)
        el = self.elev_min + (np.arange(rows) + 0.5) * self.elev_step
        z = cam_height + radius * np.tan(el)  # height on the wall of each row, m
        az = (np.arange(width) + 0.5) * (2 * math.pi / width)
        metre_cols = width / (2 * math.pi * radius)  # columns per metre along the wall
        wall = rgb_linear(WALL_COLOURS[int(rng.integers(len(WALL_COLOURS)))])
        noise = NoiseField(rng, (rows, width), (6, 6)).sample(0, rows, 0, width)
        img = np.empty((rows, width, 3), np.float32)
        img[:] = wall * brightness
        img *= (1 + 0.04 * noise)[..., None]
        shade = np.clip(1.0 - 0.25 * np.cos(az - rng.uniform(0, 2 * math.pi)), 0.5, 1.5)
        img *= shade[None, :, None].astype(np.float32)  # walls facing the lamps are brighter

        def rect(a0: float, w_m: float, z0: float, z1: float, colour: NDArray[np.float32]) -> None:
            c0 = int(a0 / (2 * math.pi) * width)
            cols = (c0 + np.arange(max(1, int(w_m * metre_cols)))) % width
            rr = np.nonzero((z >= z0) & (z <= z1))[0]
            if len(rr):
                img[np.ix_(rr, cols)] = colour

        skirting = rgb_linear((60, 55, 50) if rng.random() < 0.5 else (235, 235, 230))
        img[z < 0.07] = skirting * brightness
        for _ in range(int(rng.integers(1, 4))):  # doors
            rect(rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 1.0), 0.0, 2.0,
                 rgb_linear(tuple(rng.uniform(80, 200, 3))) * brightness)
        for _ in range(int(rng.integers(0, 4))):  # windows: overexposed daylight
            rect(rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 2.0), 0.85, 2.1,
                 rgb_linear((200, 220, 250)) * rng.uniform(1.5, 3.5))
        for _ in range(int(rng.integers(2, 7))):  # furniture
            rect(rng.uniform(0, 2 * math.pi), rng.uniform(0.4, 1.6), 0.0,
                 rng.uniform(0.45, 1.9), rgb_linear(tuple(rng.uniform(20, 160, 3))) * brightness)
        for _ in range(int(rng.integers(0, 6))):  # posters, of any colour
            z0 = rng.uniform(1.0, 1.7)
            rect(rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 0.8), z0, z0 + rng.uniform(0.3, 0.8),
                 rgb_linear(tuple(rng.uniform(30, 250, 3))) * brightness)
        ceiling = z > wall_height
        img[ceiling] = rgb_linear((200, 200, 198)) * (0.6 * brightness)
        n_pan = int(rng.integers(2, 6))
        for _ in range(n_pan):  # light panels on the ceiling
            a0 = rng.uniform(0, 2 * math.pi)
            e0 = rng.uniform(math.radians(30), math.radians(70))
            r0 = int((e0 - self.elev_min) / self.elev_step)
            c0 = int(a0 / (2 * math.pi) * width)
            cv2.ellipse(img, (c0, r0), (int(rng.uniform(15, 50)), int(rng.uniform(6, 15))), 0, 0,
                        360, tuple(float(v) for v in np.full(3, rng.uniform(4.0, 8.0))), -1)
        self.image = np.clip(img * RADIANCE_SCALE, 0, 65535).astype(np.uint16)
