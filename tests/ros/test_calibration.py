"""Where the node finds the robot's camera calibration (Duckietown's layout and fallbacks)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fepilot.cli import main
from fepilot.ros.calibration import (
    CALIBRATION_ENV,
    DEFAULT_CALIBRATION_DIR,
    calibration_dir,
    find_calibration,
    load_calibration,
)
from fepilot.rover.camera import CameraCalibration

#: The simulator's camera in Duckietown's files: camera_intrinsic/ and camera_extrinsic/.
DATA = Path(__file__).resolve().parents[1] / "data" / "calibrations"


def test_directory_option_then_environment_then_duckietown_default() -> None:
    assert calibration_dir("/x/cal", {CALIBRATION_ENV: "/env/cal"}) == Path("/x/cal")
    assert calibration_dir(None, {CALIBRATION_ENV: "/env/cal"}) == Path("/env/cal")
    assert calibration_dir(None, {}) == DEFAULT_CALIBRATION_DIR
    assert DEFAULT_CALIBRATION_DIR == Path("/data/config/calibrations")


def test_test_data_is_the_simulators_camera() -> None:
    cal, files = load_calibration(DATA, "testbot")
    ref = CameraCalibration.default()
    assert (cal.width, cal.height) == (ref.width, ref.height)
    for name in ("camera_matrix", "distortion", "homography"):  # to rounding (the machine's BLAS)
        np.testing.assert_allclose(getattr(cal, name), getattr(ref, name), rtol=1e-12,
                                   atol=1e-15)
    assert files.intrinsic.name == files.extrinsic.name == "default.yaml" and files.uses_default


def test_robot_files_first_default_for_each_missing_one(tmp_path: Path) -> None:
    shutil.copytree(DATA, tmp_path / "cal")
    root = tmp_path / "cal"
    shutil.copy(root / "camera_intrinsic" / "default.yaml", root / "camera_intrinsic" / "bot7.yaml")
    files = find_calibration(root, "bot7")
    assert files.intrinsic == root / "camera_intrinsic" / "bot7.yaml"
    assert files.extrinsic == root / "camera_extrinsic" / "default.yaml"  # not calibrated yet
    assert files.uses_default
    shutil.copy(root / "camera_extrinsic" / "default.yaml", root / "camera_extrinsic" / "bot7.yaml")
    assert not find_calibration(root, "bot7").uses_default
    assert find_calibration(root, "other").intrinsic.name == "default.yaml"


def test_missing_calibration_names_what_was_looked_for(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=f"does not exist.*{CALIBRATION_ENV}"):
        find_calibration(tmp_path / "nowhere", "bot7")
    (tmp_path / "camera_intrinsic").mkdir()
    (tmp_path / "camera_intrinsic" / "bot7.yaml").write_text("image_width: 640\n")
    with pytest.raises(FileNotFoundError, match=r"camera_extrinsic.*bot7\.yaml.*default\.yaml"):
        find_calibration(tmp_path, "bot7")


def test_malformed_calibration_names_the_file(tmp_path: Path) -> None:
    shutil.copytree(DATA, tmp_path / "cal")
    (tmp_path / "cal" / "camera_extrinsic" / "bot7.yaml").write_text("homography: [1, 2]\n")
    with pytest.raises(ValueError, match=r"bot7\.yaml.*9 numbers"):
        load_calibration(tmp_path / "cal", "bot7")


def test_cli_fails_at_start_up_without_a_calibration(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # Checked before ROS is touched: no roscore is needed for these errors.
    missing = tmp_path / "missing"
    rc = main(["ros", "--robot", "bot7", "--perception", "vision", "--calibration", str(missing)])
    err = capsys.readouterr().err
    assert rc == 2 and str(missing) in err and "does not exist" in err
    monkeypatch.setenv(CALIBRATION_ENV, str(tmp_path / "from_env"))
    rc = main(["ros", "--robot", "bot7", "--perception", "vision"])
    assert rc == 2 and "from_env" in capsys.readouterr().err
    monkeypatch.delenv(CALIBRATION_ENV)
    if not DEFAULT_CALIBRATION_DIR.is_dir():  # this machine is not a Duckiebot
        rc = main(["ros", "--robot", "bot7", "--perception", "vision"])
        assert rc == 2 and str(DEFAULT_CALIBRATION_DIR) in capsys.readouterr().err


def test_cli_vision_options_need_vision(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["ros", "--robot", "bot7", "--calibration", str(DATA)])
    assert rc == 2 and "--perception vision" in capsys.readouterr().err
    rc = main(["ros", "--robot", "bot7", "--debug-image"])
    assert rc == 2 and "--perception vision" in capsys.readouterr().err
