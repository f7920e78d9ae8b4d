"""A camera given by its physical parameters (size, focal length, lens, mount), for randomized
worlds: the true camera that renders, and the slightly wrong one reported to the estimator.

``CameraSpec.calibration()`` builds the ``CameraCalibration`` (intrinsics, plumb-bob
distortion, image -> ground homography) of a camera that may also be yawed and rolled on its
mount, which ``CameraMount`` does not describe.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from fepilot.rover.camera import CameraCalibration, CameraMount


@dataclass(frozen=True)
class CameraSpec:
    """One camera (lengths in metres, angles in degrees).

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    focal : float
        Focal length (square pixels), pixels.
    cx, cy : float
        Principal point, pixels.
    distortion : tuple of 5 floats
        Plumb-bob (k1, k2, p1, p2, k3).
    cam_height : float
        Height of the optical centre above the floor.
    pitch_deg, yaw_deg, roll_deg : float
        Downward tilt of the optical axis; its turn to the left; the image's rotation about
        the optical axis (clockwise in the image positive).
    x_offset : float
        Forward offset of the optical centre from the robot's reference point.
    """

    width: int = 640
    height: int = 480
    focal: float = 310.0
    cx: float = 320.0
    cy: float = 240.0
    distortion: tuple[float, ...] = (-0.18, 0.03, 0.0, 0.0, 0.0)
    cam_height: float = 0.10
    pitch_deg: float = 20.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    x_offset: float = 0.07

    def calibration(self) -> CameraCalibration:
        """The calibration of this camera; ``CameraSpec()`` gives exactly
        ``CameraCalibration.default()``."""
        K = np.array([[self.focal, 0.0, self.cx], [0.0, self.focal, self.cy], [0.0, 0.0, 1.0]])
        mount = CameraMount(self.cam_height, self.pitch_deg, self.x_offset, 0.0)
        R0, _ = mount.ground_to_camera()
        a, b = math.radians(self.yaw_deg), math.radians(self.roll_deg)
        Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                       [0.0, 0.0, 1.0]])  # turns the camera to the left about the vertical
        Rr = np.array([[math.cos(b), -math.sin(b), 0.0], [math.sin(b), math.cos(b), 0.0],
                       [0.0, 0.0, 1.0]])  # rotates the image about the optical axis
        R = Rr @ R0 @ Rz.T  # p_cam = R (p_robot - C)
        t = -R @ np.array([mount.x_offset, mount.y_offset, mount.height])
        G = K @ np.column_stack([R[:, 0], R[:, 1], t])  # ground (X, Y, 1) -> pixel, pinhole
        H = np.linalg.inv(G)
        H /= H[2, 2]
        return CameraCalibration(int(self.width), int(self.height), tuple(K.ravel().tolist()),
                                 tuple(float(c) for c in self.distortion),
                                 tuple(H.ravel().tolist()))

    def hfov_deg(self) -> float:
        """The horizontal field of view through the principal point, edge to edge of the raw
        image (distortion included), degrees."""
        half = [abs(u - self.cx) / self.focal for u in (0.0, float(self.width))]
        return math.degrees(sum(math.atan(undistorted_radius(self.distortion, r))
                                for r in half))

    def with_errors(self, d_height: float = 0.0, d_pitch_deg: float = 0.0,
                    focal_scale: float = 1.0, d_yaw_deg: float = 0.0, d_roll_deg: float = 0.0,
                    d_k1: float = 0.0) -> CameraSpec:
        """The same camera as a calibration that is a little wrong would describe it."""
        dist = list(self.distortion)
        dist[0] += d_k1
        return replace(self, cam_height=self.cam_height + d_height,
                       pitch_deg=self.pitch_deg + d_pitch_deg, focal=self.focal * focal_scale,
                       yaw_deg=self.yaw_deg + d_yaw_deg, roll_deg=self.roll_deg + d_roll_deg,
                       distortion=tuple(dist))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for logs)."""
        return asdict(self)


def radial(distortion: tuple[float, ...], r: Any) -> Any:
    """Distorted radius r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) of normalized radius r."""
    c = [*distortion, 0.0, 0.0, 0.0, 0.0, 0.0][:5]
    r2 = np.asarray(r, dtype=np.float64) ** 2
    return np.asarray(r) * (1 + r2 * (c[0] + r2 * (c[1] + r2 * c[4])))


def radial_limit(distortion: tuple[float, ...], r_max: float = 10.0) -> tuple[float, float]:
    """(r_u, r_d) at the first maximum of the radial model (where it folds over), or at
    ``r_max`` when it is monotonic up to there."""
    r = np.linspace(0.0, r_max, 40001)
    g = radial(distortion, r)
    fold = np.flatnonzero(np.diff(g) <= 0)
    i = int(fold[0]) if len(fold) else len(r) - 1
    return float(r[i]), float(g[i])


def undistorted_radius(distortion: tuple[float, ...], r_d: float) -> float:
    """The undistorted normalized radius whose distorted radius is ``r_d`` (on the monotonic
    part of the model); inf beyond the fold-over."""
    r_u_max, r_d_max = radial_limit(distortion)
    if r_d >= r_d_max:
        return math.inf
    lo, hi = 0.0, r_u_max
    for _ in range(100):  # bisection: g is increasing on [0, r_u_max]
        mid = 0.5 * (lo + hi)
        if float(radial(distortion, mid)) < r_d:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def focal_for_fov(hfov_deg: float, width: int, distortion: tuple[float, ...]) -> float | None:
    """Focal length (px) that gives a horizontal field of view of ``hfov_deg`` edge to edge
    for a centred principal point, with the lens' radial distortion; None when the lens folds
    over before that angle."""
    r_u = math.tan(math.radians(hfov_deg) / 2)
    r_u_max, _ = radial_limit(distortion)
    if r_u >= 0.98 * r_u_max:
        return None
    return 0.5 * width / float(radial(distortion, r_u))


def lens_covers_image(spec: CameraSpec, margin: float = 0.98) -> bool:
    """Whether the radial model is monotonic over the whole raw image (corners included)."""
    _, r_d_max = radial_limit(spec.distortion)
    corner = max(math.hypot(u - spec.cx, v - spec.cy) for u in (0.0, spec.width)
                 for v in (0.0, spec.height)) / spec.focal
    return corner < margin * r_d_max
