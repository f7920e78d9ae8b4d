"""The rover's camera: pinhole intrinsics, distortion, mount, image -> ground homography.

Frames. The ground frame is the robot's: origin at the robot's reference point on the floor,
``x`` forward, ``y`` left (metres), as in Duckietown's ground projection. Image points are pixel
coordinates ``(u, v)`` of the raw (distorted) image; the homography ``H`` maps *rectified* pixel
coordinates of an ``image_width x image_height`` image to ground points,
``[X, Y, 1] ~ H [u_r, v_r, 1]``, exactly as Duckietown's extrinsic calibration stores it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.rover.yamlmini import loads

FloatArray = NDArray[np.float64]
ArrayLike9 = tuple[float, ...] | list[float] | FloatArray


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the robot (a camera given by height and pitch).

    Attributes
    ----------
    height : float
        Height of the optical centre above the floor, m.
    pitch_deg : float
        Downward tilt of the optical axis below the horizontal, degrees.
    x_offset : float
        Forward offset of the optical centre from the robot's reference point, m.
    y_offset : float
        Leftward offset, m.
    """

    height: float = 0.10
    pitch_deg: float = 20.0
    x_offset: float = 0.07
    y_offset: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.height) and self.height > 0):
            raise ValueError(f"CameraMount.height must be positive, got {self.height!r}")
        if not (math.isfinite(self.pitch_deg) and 0.0 < self.pitch_deg < 89.0):
            raise ValueError(f"CameraMount.pitch_deg must be in (0, 89), got {self.pitch_deg!r}")
        for name in ("x_offset", "y_offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"CameraMount.{name} must be finite")

    def ground_to_camera(self) -> tuple[FloatArray, FloatArray]:
        """Rotation R (3, 3) and translation t (3,) with p_cam = R p_robot + t."""
        a = math.radians(self.pitch_deg)
        z = np.array([math.cos(a), 0.0, -math.sin(a)])  # optical axis, robot frame
        x = np.array([0.0, -1.0, 0.0])  # image right
        y = np.cross(z, x)  # image down
        R = np.stack([x, y, z])
        C = np.array([self.x_offset, self.y_offset, self.height])
        return R, -R @ C


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics (pinhole + plumb-bob distortion) and the image -> ground homography.

    Attributes
    ----------
    width, height : int
        Image size the calibration refers to, pixels.
    camera_matrix : tuple of 9 floats
        Row-major K.
    distortion : tuple of floats
        Plumb-bob coefficients (k1, k2, p1, p2[, k3]); all zero for an ideal pinhole.
    homography : tuple of 9 floats
        Row-major H, rectified pixel -> ground (robot frame, m).
    """

    width: int
    height: int
    camera_matrix: tuple[float, ...]
    distortion: tuple[float, ...]
    homography: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (isinstance(self.width, int) and isinstance(self.height, int)
                and self.width > 0 and self.height > 0):
            raise ValueError(
                f"image size must be positive integers, got {self.width}x{self.height}")
        if len(self.camera_matrix) != 9 or not all(map(math.isfinite, self.camera_matrix)):
            raise ValueError("camera_matrix must have 9 finite entries")
        if len(self.distortion) not in (0, 4, 5, 8) or not all(map(math.isfinite, self.distortion)):
            raise ValueError("distortion must have 0, 4, 5 or 8 finite coefficients")
        if len(self.homography) != 9 or not all(map(math.isfinite, self.homography)):
            raise ValueError("homography must have 9 finite entries")
        if abs(np.linalg.det(self.H)) < 1e-18:
            raise ValueError("homography is singular")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_mount(
        cls,
        camera_matrix: ArrayLike9,
        width: int = 640,
        height: int = 480,
        mount: CameraMount | None = None,
        distortion: tuple[float, ...] = (),
    ) -> CameraCalibration:
        """Intrinsics plus a camera given by its height, pitch and offsets."""
        mount = mount or CameraMount()
        K = np.asarray(camera_matrix, dtype=np.float64).reshape(3, 3)
        R, t = mount.ground_to_camera()
        G = K @ np.column_stack([R[:, 0], R[:, 1], t])  # ground (X, Y, 1) -> pixel, pinhole
        H = np.linalg.inv(G)
        H /= H[2, 2]
        return cls(int(width), int(height), tuple(K.ravel().tolist()),
                   tuple(float(c) for c in distortion), tuple(H.ravel().tolist()))

    @classmethod
    def from_fov(
        cls,
        width: int = 640,
        height: int = 480,
        hfov_deg: float = 92.0,
        mount: CameraMount | None = None,
        distortion: tuple[float, ...] = (),
    ) -> CameraCalibration:
        """A camera given only by image size, horizontal field of view, height and pitch.

        Square pixels, principal point at the image centre; ``hfov_deg`` is the field of view
        of the pinhole model (before distortion).
        """
        if not (math.isfinite(hfov_deg) and 10.0 < hfov_deg < 170.0):
            raise ValueError(f"hfov_deg must be in (10, 170), got {hfov_deg!r}")
        f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)  # pinhole focal length, px
        K = (f, 0.0, 0.5 * width, 0.0, f, 0.5 * height, 0.0, 0.0, 1.0)
        return cls.from_mount(K, width, height, mount, distortion)

    @classmethod
    def default(cls) -> CameraCalibration:
        """A Duckiebot-like camera: 640 x 480, f = 310 px, 0.10 m high, pitched 20 deg down,
        mild barrel distortion."""
        K = (310.0, 0.0, 320.0, 0.0, 310.0, 240.0, 0.0, 0.0, 1.0)
        return cls.from_mount(K, 640, 480, CameraMount(), (-0.18, 0.03, 0.0, 0.0, 0.0))

    @classmethod
    def from_files(cls, intrinsic: str | Path, extrinsic: str | Path) -> CameraCalibration:
        """Read Duckietown's ``camera_intrinsic/<robot>.yaml`` and ``camera_extrinsic/...yaml``.

        The intrinsic file has ROS camera_info keys ``image_width``, ``image_height``,
        ``camera_matrix`` (``data``: 9 numbers) and ``distortion_coefficients`` (``data``);
        the extrinsic file has ``homography`` (9 numbers, rectified pixel -> ground).
        """
        intr = _read_yaml(intrinsic)
        extr = _read_yaml(extrinsic)
        width = _require(intr, "image_width", intrinsic)
        height = _require(intr, "image_height", intrinsic)
        K = _matrix_data(_require(intr, "camera_matrix", intrinsic), 9, "camera_matrix", intrinsic)
        dist_field = intr.get("distortion_coefficients")
        D = () if dist_field is None else _matrix_data(dist_field, None, "distortion_coefficients",
                                                       intrinsic)
        H = _matrix_data(_require(extr, "homography", extrinsic), 9, "homography", extrinsic)
        if not (isinstance(width, int) and isinstance(height, int)):
            raise ValueError(f"{intrinsic}: image_width and image_height must be integers")
        return cls(width, height, K, D, H)

    @classmethod
    def load(cls, directory: str | Path, robot: str | None = None) -> CameraCalibration:
        """Load from a Duckietown calibration directory.

        Looks for ``camera_intrinsic/<robot>.yaml`` and ``camera_extrinsic/<robot>.yaml`` under
        ``directory``, each falling back to ``default.yaml`` in its folder as Duckietown does
        (without ``robot``: the only file there, else ``default``), or for
        ``intrinsic.yaml`` / ``extrinsic.yaml`` directly inside it.
        """
        root = Path(directory)
        if not root.is_dir():
            raise FileNotFoundError(f"calibration directory {root} does not exist")
        flat_i, flat_e = root / "intrinsic.yaml", root / "extrinsic.yaml"
        if flat_i.is_file() and flat_e.is_file():
            return cls.from_files(flat_i, flat_e)
        return cls.from_files(_pick(root / "camera_intrinsic", robot),
                              _pick(root / "camera_extrinsic", robot))

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> FloatArray:
        """Camera matrix (3, 3)."""
        return np.asarray(self.camera_matrix, dtype=np.float64).reshape(3, 3)

    @property
    def D(self) -> FloatArray:
        """Distortion coefficients (n,)."""
        return np.asarray(self.distortion, dtype=np.float64)

    @property
    def H(self) -> FloatArray:
        """Homography (3, 3), rectified pixel -> ground."""
        return np.asarray(self.homography, dtype=np.float64).reshape(3, 3)

    @property
    def _floor_sign(self) -> float:
        """Sign of H's third row on the floor side of the horizon (the image's bottom centre
        always sees the floor for a camera pitched down)."""
        w = self.H[2] @ np.array([self.K[0, 2], self.height - 1.0, 1.0])
        return 1.0 if w >= 0 else -1.0

    @property
    def has_distortion(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return any(c != 0.0 for c in self.distortion)

    # ------------------------------------------------------------------ mappings
    def rectify(self, uv: FloatArray, exact: bool = False) -> FloatArray:
        """Raw pixel coordinates (N, 2) -> rectified pixel coordinates (N, 2).

        By default OpenCV's ``undistortPoints`` (a fixed number of iterations: off by about
        0.3 px in the corners of the default camera, and far off for strong wide-angle
        distortion). ``exact=True`` inverts the lens model to 1e-9 px where it is invertible
        (beyond its first radial fold-over a point has no preimage and comes back as NaN).
        """
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or len(uv) == 0:
            return uv.copy()
        if exact:
            return self._rectify_exact(uv)
        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.D, P=self.K)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def _distort(self, x: FloatArray, y: FloatArray
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """OpenCV's lens model on normalized coordinates: distorted (xd, yd) of undistorted
        (x, y), and the Jacobian's entries d xd/dx, d xd/dy (= d yd/dx), d yd/dy."""
        c = np.zeros(8)
        c[: len(self.distortion)] = self.distortion
        k1, k2, p1, p2, k3, k4, k5, k6 = c
        r2 = x * x + y * y
        num, den = 1 + r2 * (k1 + r2 * (k2 + r2 * k3)), 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        dnum, dden = k1 + r2 * (2 * k2 + 3 * k3 * r2), k4 + r2 * (2 * k5 + 3 * k6 * r2)
        R = num / den
        dR = (dnum * den - num * dden) / (den * den)  # dR / d(r^2)
        xd = x * R + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * R + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        cross = 2 * x * y * dR + 2 * p1 * x + 2 * p2 * y
        return (xd, yd, R + 2 * x * x * dR + 2 * p1 * y + 6 * p2 * x, cross,
                R + 2 * y * y * dR + 6 * p1 * y + 2 * p2 * x)

    def _rectify_exact(self, uv: FloatArray) -> FloatArray:
        K = self.K
        yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
        xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        # the radial part first: r_d = g(r_u), tabulated up to g's first maximum (monotonic)
        r = np.linspace(0.0, 10.0, 20001)
        g = np.abs(self._distort(r, np.zeros_like(r))[0])
        fold = np.flatnonzero(np.diff(g) <= 0)
        end = int(fold[0]) + 1 if len(fold) else len(r)
        r, g = r[:end], g[:end]
        rd = np.hypot(xd, yd)
        scale = np.interp(rd, g, r) / np.maximum(rd, 1e-12)
        x, y = xd * scale, yd * scale
        for _ in range(4):  # Newton on the full model (radial + tangential), 2 x 2 per point
            fx, fy, a, b, d = self._distort(x, y)
            fx, fy = fx - xd, fy - yd
            det = a * d - b * b
            det = np.where(np.abs(det) > 1e-12, det, 1e-12)
            x, y = x - (d * fx - b * fy) / det, y - (a * fy - b * fx) / det
        fx, fy = self._distort(x, y)[:2]
        resid = np.hypot(fx - xd, fy - yd) * K[0, 0]
        bad = (rd >= g[-1]) | ~(resid < 1e-6) | (np.hypot(x, y) > r[-1])
        out = np.column_stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]])
        out[bad] = np.nan
        return out

    def image_to_ground(self, uv: FloatArray, exact: bool = False
                        ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Raw pixels (N, 2) -> ground points (N, 2) in the robot frame, and a validity mask.

        A point is invalid when its ray does not meet the floor in front of the camera (or,
        with ``exact``, when the lens model has no preimage for it; see ``rectify``).
        """
        r = self.rectify(uv, exact)
        p = np.column_stack([r, np.ones(len(r))]) @ self.H.T  # [X, Y, w] ~ H [u, v, 1]
        w = p[:, 2]
        ok = w * self._floor_sign > 1e-12  # H has an arbitrary scale: orient by the floor side
        ws = np.where(ok, w, 1.0)
        return p[:, :2] / ws[:, None], ok

    def ground_to_image(self, xy: FloatArray) -> FloatArray:
        """Ground points (N, 2) -> raw pixel coordinates (N, 2) (points must be visible)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        q = np.column_stack([xy, np.ones(len(xy))]) @ np.linalg.inv(self.H).T
        r = q[:, :2] / q[:, 2:3]
        if not self.has_distortion:
            return r
        Kinv = np.linalg.inv(self.K)
        n = np.column_stack([r, np.ones(len(r))]) @ Kinv.T
        pts, _ = cv2.projectPoints(n.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.D)
        return np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    def pose(self) -> tuple[FloatArray, FloatArray]:
        """The camera's rotation R (3, 3) and translation t (3,), p_cam = R p_robot + t (robot
        frame: x ahead, y left, z up), recovered from K and the ground homography: the inverse
        homography is K [r1 r2 t] up to scale (the ground is z = 0), r3 = r1 x r2."""
        M = np.linalg.inv(self.K) @ np.linalg.inv(self.H)
        M = M / np.linalg.norm(M[:, 0])
        if (M @ np.array([1.0, 0.0, 1.0]))[2] < 0:  # the ground ahead lies in front of it
            M = -M
        r1, r2, t = M[:, 0], M[:, 1], M[:, 2]
        R = np.column_stack([r1, r2, np.cross(r1, r2)])
        u, _, vt = np.linalg.svd(R)  # the nearest rotation (calibrations are not exact)
        return np.asarray(u @ vt, dtype=np.float64), np.asarray(t, dtype=np.float64)

    def project(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Robot-frame points (N, 3) -> raw pixel coordinates (N, 2) and their depth (N,)
        along the optical axis (positive: in front of the camera; distortion applied)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        R, t = self.pose()
        depth = p @ R[2] + t[2]
        rvec, _ = cv2.Rodrigues(R)
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, t, self.K,
                                  self.D if self.has_distortion else np.zeros(4))
        return np.asarray(uv, dtype=np.float64).reshape(-1, 2), np.asarray(depth)

    def scaled(self, width: int, height: int) -> CameraCalibration:
        """The same camera for a resized image (intrinsics and homography rescaled)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        S = np.diag([sx, sy, 1.0])
        K = S @ self.K
        H = self.H @ np.linalg.inv(S)  # new rectified pixel -> old rectified pixel -> ground
        return CameraCalibration(int(width), int(height), tuple(K.ravel().tolist()),
                                 self.distortion, tuple((H / H[2, 2]).ravel().tolist()))

    def pitched(self, delta_deg: float) -> CameraCalibration:
        """The same camera turned ``delta_deg`` further down about its own x axis (its
        optical centre fixed): the calibration of a mount whose pitch has moved since.

        A ray r = K^-1 p of the turned camera is R r in the calibrated one, with R the turn
        about x (y down, z forward) that takes the optical axis to (0, sin d, cos d), so
        H' = H K R K^-1 (docs/perception.md, "The calibration's pitch").
        """
        if not math.isfinite(delta_deg):
            raise ValueError(f"delta_deg must be finite, got {delta_deg!r}")
        if delta_deg == 0:
            return self
        c, s = math.cos(math.radians(delta_deg)), math.sin(math.radians(delta_deg))
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])
        H = self.H @ self.K @ R @ np.linalg.inv(self.K)  # H' = H K R K^-1
        return CameraCalibration(self.width, self.height, self.camera_matrix, self.distortion,
                                 tuple((H / H[2, 2]).ravel().tolist()))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for logs)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_duckietown(self, directory: str | Path, robot: str = "default") -> tuple[Path, Path]:
        """Write Duckietown's ``camera_intrinsic/<robot>.yaml`` and ``camera_extrinsic/...``.

        The files are what ``load(directory, robot)`` reads back (every number written
        exactly, as Python's shortest round-trip repr): ROS camera_info keys for the
        intrinsics (``rectification_matrix`` the identity, ``projection_matrix`` [K | 0]) and
        the ``homography`` for the extrinsics. Existing files of that robot are replaced.

        Returns
        -------
        (Path, Path)
            The intrinsic and the extrinsic file.
        """
        if not robot or any(c in robot for c in "/\\") or robot.startswith("."):
            raise ValueError(f"robot must be a plain file name, got {robot!r}")
        root = Path(directory)
        intr = root / "camera_intrinsic" / f"{robot}.yaml"
        extr = root / "camera_extrinsic" / f"{robot}.yaml"
        intr.parent.mkdir(parents=True, exist_ok=True)
        extr.parent.mkdir(parents=True, exist_ok=True)

        def data(values: tuple[float, ...] | list[float]) -> str:
            return "[" + ", ".join(repr(float(v)) for v in values) + "]"

        P = np.column_stack([self.K, np.zeros(3)]).ravel().tolist()
        model = "rational_polynomial" if len(self.distortion) == 8 else "plumb_bob"
        intr.write_text(
            f"image_width: {self.width}\n"
            f"image_height: {self.height}\n"
            f"camera_name: /{robot}/camera_node\n"
            f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {data(self.camera_matrix)}\n"
            f"distortion_model: {model}\n"
            f"distortion_coefficients:\n  rows: 1\n  cols: {len(self.distortion)}\n"
            f"  data: {data(self.distortion)}\n"
            f"rectification_matrix:\n  rows: 3\n  cols: 3\n"
            f"  data: {data([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])}\n"
            f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {data(P)}\n",
            encoding="utf-8")
        extr.write_text(f"homography: {data(self.homography)}\n", encoding="utf-8")
        return intr, extr



def _read_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"calibration file {p} does not exist")
    try:
        return loads(p.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _require(data: dict[str, Any], key: str, path: str | Path) -> Any:
    if key not in data:
        raise ValueError(f"{path}: missing key {key!r}")
    return data[key]


def _matrix_data(value: Any, n: int | None, name: str, path: str | Path) -> tuple[float, ...]:
    data = value.get("data") if isinstance(value, dict) else value
    if not isinstance(data, list):
        raise ValueError(f"{path}: {name} must be a list of numbers (or have a 'data' list)")
    try:
        out = tuple(float(v) for v in data)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {name} contains a non-number") from None
    if n is not None and len(out) != n:
        raise ValueError(f"{path}: {name} must have {n} numbers, got {len(out)}")
    return out


def _pick(folder: Path, robot: str | None) -> Path:
    if robot is not None:  # Duckietown's rule: an uncalibrated robot uses default.yaml
        for path in (folder / f"{robot}.yaml", folder / "default.yaml"):
            if path.is_file():
                return path
        raise FileNotFoundError(f"no calibration for robot {robot!r} in {folder}: neither "
                                f"{robot}.yaml nor default.yaml exists")
    files = sorted(folder.glob("*.yaml"))
    if len(files) == 1:
        return files[0]
    if (folder / "default.yaml").is_file():
        return folder / "default.yaml"
    raise FileNotFoundError(
        f"cannot choose a calibration file in {folder}: found {[f.name for f in files]}; "
        "pass the robot name"
    )
