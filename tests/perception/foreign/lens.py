"""The camera: an own lens model (not plumb-bob), its mount, and a calibration as a real one.

Lens. A ray at angle ``theta`` from the optical axis lands at normalized radius
``rho = ((1 - beta) tan(theta) + beta theta) (1 + c4 theta^4)``: ``beta = 0`` is a pinhole,
``beta = 1`` an equidistant fisheye (in plumb-bob terms about ``k1 = -beta / 3``). Decentering
(``t1``, ``t2``) acts on the distorted normalized point; then ``u = fx x + cx``,
``v = fy y + cy``. The focal length puts ``theta = hfov / 2`` at the image's side edge.

Mount. Camera axes: ``x`` right, ``y`` down, ``z`` optical axis. The camera is pitched down
by ``pitch``, rolled about its optical axis, yawed about the vertical, and sits at
(``x``, ``y``, ``height``) in the robot frame (x forward, y left, z up; origin on the floor
between the wheels).

Calibration. ``calibrate`` does what a Duckietown calibration does, on synthetic data:
intrinsics by ``cv2.calibrateCamera`` on checkerboard views projected by the true lens
(plumb-bob, k3 fixed at 0), extrinsics by ``cv2.findHomography`` from a floor checkerboard's
corners, undistorted with the fitted plumb-bob model, to their floor positions. The fit is
not exact (the lens is not plumb-bob, corners carry detection noise), as with a real robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Lens:
    """Image size and the lens's projection.

    Attributes
    ----------
    width, height : int
        Image size, px.
    hfov_deg : float
        Horizontal field of view (side edge to side edge through the principal point), deg.
    beta : float
        Fisheye blend in [0, 1] (0 pinhole, 1 equidistant).
    c4 : float
        Extra radial term (times theta^4).
    t1, t2 : float
        Decentering terms.
    cx_off, cy_off : float
        Principal point offset from the image centre, px.
    aspect : float
        fy / fx.
    """

    width: int = 640
    height: int = 480
    hfov_deg: float = 100.0
    beta: float = 0.55
    c4: float = 0.0
    t1: float = 0.0
    t2: float = 0.0
    cx_off: float = 0.0
    cy_off: float = 0.0
    aspect: float = 1.0

    def __post_init__(self) -> None:
        if not (self.width >= 16 and self.height >= 16):
            raise ValueError("Lens image size must be at least 16 x 16")
        if not 20.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"Lens.hfov_deg must be in [20, 150], got {self.hfov_deg}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"Lens.beta must be in [0, 1], got {self.beta}")
        th = np.linspace(0, self.theta_max, 512)
        if np.any(np.diff(self._rho(th)) <= 0):
            raise ValueError("Lens radial mapping is not monotonic over the image")

    @property
    def theta_max(self) -> float:
        """Largest ray angle the model is used for, rad."""
        return math.radians(min(85.0, 0.5 * self.hfov_deg * 1.6 + 5))

    def _rho(self, th: FloatArray) -> FloatArray:
        return ((1 - self.beta) * np.tan(th) + self.beta * th) * (1 + self.c4 * th ** 4)

    @property
    def fx(self) -> float:
        return 0.5 * self.width / float(self._rho(np.array(math.radians(0.5 * self.hfov_deg))))

    @property
    def fy(self) -> float:
        return self.fx * self.aspect

    @property
    def cx(self) -> float:
        return 0.5 * self.width - 0.5 + self.cx_off

    @property
    def cy(self) -> float:
        return 0.5 * self.height - 0.5 + self.cy_off

    def project(self, P: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Camera-frame points (N, 3) -> pixels (N, 2) and whether the lens images them."""
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        rxy = np.hypot(P[:, 0], P[:, 1])
        th = np.arctan2(rxy, P[:, 2])
        ok = th < self.theta_max
        rho = self._rho(np.minimum(th, self.theta_max))
        safe = np.where(rxy > 0, rxy, 1.0)
        x, y = rho * P[:, 0] / safe, rho * P[:, 1] / safe
        x, y = self._decenter(x, y)
        return np.column_stack([self.fx * x + self.cx, self.fy * y + self.cy]), ok

    def _decenter(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        r2 = x * x + y * y
        return (x + 2 * self.t1 * x * y + self.t2 * (r2 + 2 * x * x),
                y + self.t1 * (r2 + 2 * y * y) + 2 * self.t2 * x * y)

    def rays(self, uv: FloatArray) -> FloatArray:
        """Pixels (N, 2) -> unit ray directions (N, 3) in the camera frame."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xd, yd = (uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(20):  # undo the decentering by fixed-point iteration
            ex, ey = self._decenter(x, y)
            x, y = x - (ex - xd), y - (ey - yd)
        rho = np.hypot(x, y)
        grid = np.linspace(0.0, self.theta_max, 4096)
        th = np.interp(rho, self._rho(grid), grid)
        for _ in range(3):  # Newton polish of rho(theta) = rho
            h = 1e-6
            dr = (self._rho(th + h) - self._rho(th - h)) / (2 * h)
            th = np.clip(th - (self._rho(th) - rho) / dr, 0.0, self.theta_max)
        safe = np.where(rho > 0, rho, 1.0)
        s = np.sin(th)
        return np.column_stack([s * x / safe, s * y / safe, np.cos(th)])


@dataclass(frozen=True)
class Mount:
    """Where and how the camera sits on the robot (see the module docstring).

    Attributes
    ----------
    height : float
        Optical centre above the floor, m.
    pitch_deg : float
        Downward tilt of the optical axis, deg.
    roll_deg, yaw_deg : float
        Roll about the optical axis and yaw to the left, deg.
    x, y : float
        Forward and leftward position of the optical centre from the reference point, m.
    """

    height: float = 0.11
    pitch_deg: float = 18.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    x: float = 0.065
    y: float = 0.0

    def __post_init__(self) -> None:
        if not 0.02 <= self.height <= 1.0:
            raise ValueError(f"Mount.height must be in [0.02, 1], got {self.height}")
        if not 2.0 <= self.pitch_deg <= 80.0:
            raise ValueError(f"Mount.pitch_deg must be in [2, 80], got {self.pitch_deg}")

    def rotation(self) -> FloatArray:
        """R (3, 3): camera-frame vectors -> robot-frame vectors (columns: camera axes)."""
        p, r, w = (math.radians(a) for a in (self.pitch_deg, self.roll_deg, self.yaw_deg))
        base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        Rz = np.array([[math.cos(w), -math.sin(w), 0], [math.sin(w), math.cos(w), 0], [0, 0, 1]])
        Rc = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
        return Rz @ Ry @ base @ Rc

    @property
    def centre(self) -> FloatArray:
        return np.array([self.x, self.y, self.height])


@dataclass(frozen=True)
class CameraModel:
    """Lens plus mount: pixels <-> rays and floor points in the robot frame."""

    lens: Lens = field(default_factory=Lens)
    mount: Mount = field(default_factory=Mount)

    def pixel_rays(self, uv: FloatArray) -> FloatArray:
        """Pixels (N, 2) -> unit rays (N, 3) in the robot frame."""
        return self.lens.rays(uv) @ self.mount.rotation().T

    def pixel_to_ground(self, uv: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Pixels (N, 2) -> floor points (N, 2) in the robot frame, and whether the ray meets
        the floor."""
        d = self.pixel_rays(uv)
        ok = d[:, 2] < -1e-9
        t = np.where(ok, -self.mount.height / np.where(ok, d[:, 2], -1.0), 0.0)
        C = self.mount.centre
        return np.column_stack([C[0] + t * d[:, 0], C[1] + t * d[:, 1]]), ok

    def ground_to_pixel(self, xy: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Floor points (N, 2) in the robot frame -> pixels (N, 2), and whether they are in
        front of the lens and inside the image."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        P = np.column_stack([xy, np.zeros(len(xy))]) - self.mount.centre
        Pc = P @ self.mount.rotation()  # robot -> camera: R^T p, row-wise
        uv, ok = self.lens.project(Pc)
        ok &= Pc[:, 2] > 0
        w, h = self.lens.width, self.lens.height
        ok &= (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5)
        ok &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
        return uv, ok


@dataclass(frozen=True)
class Calibration:
    """What the calibration files hold: plumb-bob intrinsics and the ground homography."""

    width: int
    height: int
    K: FloatArray
    D: FloatArray  # k1, k2, p1, p2, k3
    H: FloatArray  # rectified pixel -> robot-frame floor point, H[2, 2] = 1
    rms_intrinsic: float  # px, reprojection error of the intrinsic fit
    rms_extrinsic: float  # m, floor error of the homography fit

    def image_to_ground(self, uv: FloatArray) -> FloatArray:
        """Raw pixels (N, 2) -> floor points (N, 2) through the files' model."""
        r = cv2.undistortPoints(np.asarray(uv, np.float64).reshape(-1, 1, 2), self.K, self.D,
                                P=self.K).reshape(-1, 2)
        q = np.column_stack([r, np.ones(len(r))]) @ self.H.T
        return q[:, :2] / q[:, 2:3]

    def write(self, directory: str | Path, robot: str) -> Path:
        """Write ``camera_intrinsic/<robot>.yaml`` and ``camera_extrinsic/<robot>.yaml``."""
        root = Path(directory)
        (root / "camera_intrinsic").mkdir(parents=True, exist_ok=True)
        (root / "camera_extrinsic").mkdir(parents=True, exist_ok=True)
        P = np.column_stack([self.K, np.zeros(3)])

        def block(name: str, rows: int, cols: int, data: FloatArray) -> str:
            nums = ", ".join(f"{v:.10g}" for v in np.asarray(data).ravel())
            return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{nums}]\n"

        intr = (f"image_width: {self.width}\nimage_height: {self.height}\n"
                f"camera_name: {robot}\n" + block("camera_matrix", 3, 3, self.K)
                + "distortion_model: plumb_bob\n"
                + block("distortion_coefficients", 1, 5, self.D)
                + block("rectification_matrix", 3, 3, np.eye(3))
                + block("projection_matrix", 3, 4, P))
        (root / "camera_intrinsic" / f"{robot}.yaml").write_text(intr, encoding="utf-8")
        h = ", ".join(f"{v:.10g}" for v in self.H.ravel())
        (root / "camera_extrinsic" / f"{robot}.yaml").write_text(
            f"homography: [{h}]\n", encoding="utf-8")
        return root


def _board_views(cam: CameraModel, rng: np.random.Generator, n_views: int,
                 noise_px: float) -> tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]]:
    """Checkerboard corners (7 x 5 inner corners, 31 mm squares) seen from many poses."""
    lens = cam.lens
    obj = np.array([[i * 0.031, j * 0.031, 0.0] for j in range(5) for i in range(7)])
    obj -= obj.mean(axis=0)
    objs: list[NDArray[np.float32]] = []
    imgs: list[NDArray[np.float32]] = []
    targets = [(u, v) for v in np.linspace(0.15, 0.85, 4) for u in np.linspace(0.12, 0.88, 5)]
    rng.shuffle(targets)
    tries = 0
    while len(objs) < n_views and tries < 4000:
        tries += 1
        u, v = targets[tries % len(targets)]
        uv0 = np.array([[u * lens.width + rng.normal(0, 10), v * lens.height + rng.normal(0, 10)]])
        ray = lens.rays(uv0)[0]
        dist = rng.uniform(0.2, 0.45)
        ax = rng.normal(0, 0.45, 3)
        R, _ = cv2.Rodrigues(ax)
        P = obj @ R.T + ray * dist
        if np.any(P[:, 2] < 0.05):
            continue
        px, ok = lens.project(P)
        inside = ((px[:, 0] > 3) & (px[:, 0] < lens.width - 4) & (px[:, 1] > 3)
                  & (px[:, 1] < lens.height - 4))
        if not (ok.all() and inside.all()):
            continue
        px = px + rng.normal(0, noise_px, px.shape)
        objs.append(obj.astype(np.float32))
        imgs.append(px.astype(np.float32).reshape(-1, 1, 2))
    if len(objs) < 8:
        raise RuntimeError("could not place enough checkerboard views in the image")
    return objs, imgs


def calibrate(cam: CameraModel, rng: np.random.Generator, noise_px: float = 0.12,
              n_views: int = 24) -> Calibration:
    """Plumb-bob intrinsics and the floor homography of ``cam``, fitted as a real robot's."""
    lens = cam.lens
    objs, imgs = _board_views(cam, rng, n_views, noise_px)
    K0 = np.array([[lens.fx, 0, lens.width / 2], [0, lens.fy, lens.height / 2], [0, 0, 1]])
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_USE_INTRINSIC_GUESS
    rms, K, D, _, _ = cv2.calibrateCamera(objs, imgs, (lens.width, lens.height), K0.copy(),
                                          np.zeros(5), flags=flags)
    D = np.asarray(D, np.float64).ravel()[:5]
    # extrinsic: a checkerboard on the floor in front of the robot (corners every 31 mm)
    xs = 0.14 + 0.031 * np.arange(9)
    ys = 0.031 * (np.arange(9) - 4)
    g = np.array([(x, y) for x in xs for y in ys])
    uv, ok = cam.ground_to_pixel(g)
    if ok.sum() < 12:
        raise RuntimeError("the floor checkerboard is not visible")
    g, uv = g[ok], uv[ok] + rng.normal(0, noise_px, (int(ok.sum()), 2))
    rect = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
    H, _ = cv2.findHomography(rect, g, 0)
    H = H / H[2, 2]
    q = np.column_stack([rect, np.ones(len(rect))]) @ H.T
    err = np.hypot(*(q[:, :2] / q[:, 2:3] - g).T)
    return Calibration(lens.width, lens.height, np.asarray(K, np.float64), D, H, float(rms),
                       float(np.sqrt(np.mean(err ** 2))))


def calibration_camera(cam: CameraModel, dheight: float, dpitch_deg: float,
                       droll_deg: float = 0.0) -> CameraModel:
    """The camera as it was when calibrated (before its mount moved by the given amounts)."""
    m = cam.mount
    return replace(cam, mount=replace(m, height=m.height - dheight,
                                      pitch_deg=m.pitch_deg - dpitch_deg,
                                      roll_deg=m.roll_deg - droll_deg))
