"""The rover's camera model: Duckietown's file layout, homography round trips, rescaling."""

from pathlib import Path

import numpy as np
import pytest

from fepilot.rover.camera import CameraCalibration, CameraMount
from fepilot.rover.yamlmini import loads

INTRINSIC = """\
image_width: 640
image_height: 480
camera_name: /duckie/camera_node
camera_matrix:
  rows: 3
  cols: 3
  data: [305.57, 0, 303.08, 0, 308.83, 231.88, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.2944, 0.0701, 0.00059, -0.00067, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
"""


def _write(root: Path, H: np.ndarray) -> None:
    (root / "camera_intrinsic").mkdir(parents=True)
    (root / "camera_extrinsic").mkdir(parents=True)
    (root / "camera_intrinsic" / "duckie.yaml").write_text(INTRINSIC)
    rows = ",\n  ".join(f"{v:.10e}" for v in H.ravel())
    (root / "camera_extrinsic" / "duckie.yaml").write_text(f"# extrinsics\nhomography: [{rows}]\n")


def test_duckietown_files_load(tmp_path: Path) -> None:
    K = (305.57, 0, 303.08, 0, 308.83, 231.88, 0, 0, 1)
    ref = CameraCalibration.from_mount(K, 640, 480, CameraMount(0.1, 18.0, 0.06),
                                       (-0.2944, 0.0701, 0.00059, -0.00067, 0.0))
    H = ref.H * -3.7  # a homography's scale (and sign) is arbitrary, as in Duckietown's files
    _write(tmp_path, H)
    cal = CameraCalibration.load(tmp_path)
    assert (cal.width, cal.height) == (640, 480)
    assert cal.distortion == pytest.approx((-0.2944, 0.0701, 0.00059, -0.00067, 0.0))
    ground = np.array([[0.3, 0.05], [0.5, -0.1], [0.2, 0.0]])
    uv = ref.ground_to_image(ground)
    back, ok = cal.image_to_ground(uv)
    assert ok.all()
    np.testing.assert_allclose(back, ground, atol=1e-6)


def test_pinhole_projection_is_physical() -> None:
    cal = CameraCalibration.from_fov(640, 480, 90.0, CameraMount(0.1, 20.0, 0.0))
    # independent: a point straight ahead at the optical axis' floor hit lies on the image centre
    x_hit = 0.1 / np.tan(np.radians(20.0))
    np.testing.assert_allclose(cal.ground_to_image(np.array([[x_hit, 0.0]])), [[320, 240]],
                               atol=1e-6)
    # a pixel above the horizon does not see the floor
    _, ok = cal.image_to_ground(np.array([[320.0, 10.0]]))
    assert not ok[0]


def test_scaled_keeps_geometry() -> None:
    cal = CameraCalibration.default()
    small = cal.scaled(160, 120)
    g = np.array([[0.4, 0.1]])
    uv = cal.ground_to_image(g)
    back, ok = small.image_to_ground(uv / 4.0)  # scaled() maps u -> u * (new / old size)
    assert ok.all()
    np.testing.assert_allclose(back, g, atol=1e-6)


def test_yaml_subset_and_errors(tmp_path: Path) -> None:
    data = loads("a: 1\nb:\n  - 2.5\n  - x\nc: [1,\n 2]\nd: 'q # not a comment'  # c\n")
    assert data == {"a": 1, "b": [2.5, "x"], "c": [1, 2], "d": "q # not a comment"}
    with pytest.raises(ValueError, match="unsupported"):
        loads("a: &anchor 1\n")
    (tmp_path / "intrinsic.yaml").write_text("image_width: 640\n")
    (tmp_path / "extrinsic.yaml").write_text("homography: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n")
    with pytest.raises(ValueError, match="missing key 'image_height'"):
        CameraCalibration.load(tmp_path)
    with pytest.raises(FileNotFoundError):
        CameraCalibration.load(tmp_path / "nope")


def test_uncalibrated_robot_falls_back_to_default_files(tmp_path: Path) -> None:
    # Duckietown's rule, per file: <robot>.yaml, else default.yaml
    cal = CameraCalibration.default()
    cal.to_duckietown(tmp_path, "default")
    other = CameraCalibration.from_fov(640, 480, 80.0)
    other.to_duckietown(tmp_path, "bot7")
    (tmp_path / "camera_extrinsic" / "bot7.yaml").unlink()  # only its intrinsics calibrated
    mixed = CameraCalibration.load(tmp_path, "bot7")
    assert mixed.camera_matrix == pytest.approx(other.camera_matrix)
    assert mixed.homography == pytest.approx(cal.homography)
    assert CameraCalibration.load(tmp_path, "nobody").camera_matrix == pytest.approx(
        cal.camera_matrix)
    for f in (tmp_path / "camera_intrinsic").glob("*.yaml"):
        f.unlink()
    with pytest.raises(FileNotFoundError, match=r"default\.yaml"):
        CameraCalibration.load(tmp_path, "bot7")
