"""Where the node finds the robot's camera calibration, the way Duckietown's own nodes do.

Duckietown keeps the calibrations of a robot under ``/data/config/calibrations/``:
``camera_intrinsic/<robot>.yaml`` (ROS camera_info) and ``camera_extrinsic/<robot>.yaml``
(the ground homography). Its camera node and ground projection fall back to ``default.yaml``
in each folder when the robot has not been calibrated; so does :func:`find_calibration`, for
each of the two files on its own. The directory is, in order: the ``--calibration`` option,
the environment variable ``DUCKIETOWN_CALIBRATION``, Duckietown's default.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # OpenCV is imported only when a calibration is read
    from fepilot.rover.camera import CameraCalibration

__all__ = ["CALIBRATION_ENV", "DEFAULT_CALIBRATION_DIR", "CalibrationFiles", "calibration_dir",
           "find_calibration", "load_calibration"]

#: Duckietown's calibration directory on the robot.
DEFAULT_CALIBRATION_DIR = Path("/data/config/calibrations")
#: Environment variable that overrides :data:`DEFAULT_CALIBRATION_DIR`.
CALIBRATION_ENV = "DUCKIETOWN_CALIBRATION"


@dataclass(frozen=True)
class CalibrationFiles:
    """The two files of a robot's camera calibration.

    Attributes
    ----------
    intrinsic, extrinsic : Path
        The camera_info file and the homography file.
    """

    intrinsic: Path
    extrinsic: Path

    @property
    def uses_default(self) -> bool:
        """Whether either file is Duckietown's ``default.yaml`` (the robot is not calibrated)."""
        return self.intrinsic.name == "default.yaml" or self.extrinsic.name == "default.yaml"


def calibration_dir(option: str | Path | None = None,
                    environ: Mapping[str, str] | None = None) -> Path:
    """The calibration directory: ``option``, else ``$DUCKIETOWN_CALIBRATION``, else
    ``/data/config/calibrations``."""
    env = os.environ if environ is None else environ
    if option is not None and str(option) != "":
        return Path(option)
    if env.get(CALIBRATION_ENV):
        return Path(env[CALIBRATION_ENV])
    return DEFAULT_CALIBRATION_DIR


def find_calibration(directory: str | Path, robot: str) -> CalibrationFiles:
    """``camera_intrinsic/<robot>.yaml`` and ``camera_extrinsic/<robot>.yaml`` under
    ``directory``, each falling back to ``default.yaml`` in its folder.

    Raises
    ------
    FileNotFoundError
        Naming the directory and every file looked for.
    """
    root = Path(directory)
    if not root.is_dir():
        raise FileNotFoundError(
            f"camera calibration directory {root} does not exist (pass --calibration DIR or set "
            f"{CALIBRATION_ENV}; Duckietown keeps it in {DEFAULT_CALIBRATION_DIR})")
    found = []
    for kind in ("camera_intrinsic", "camera_extrinsic"):
        tried = [root / kind / f"{robot}.yaml", root / kind / "default.yaml"]
        path = next((p for p in tried if p.is_file()), None)
        if path is None:
            raise FileNotFoundError(
                f"no {kind} calibration for robot {robot!r}: neither "
                f"{tried[0]} nor {tried[1]} exists")
        found.append(path)
    return CalibrationFiles(found[0], found[1])


def load_calibration(directory: str | Path, robot: str) -> tuple[CameraCalibration,
                                                                  CalibrationFiles]:
    """Read the robot's calibration (see :func:`find_calibration`).

    Raises
    ------
    FileNotFoundError
        If a file is missing.
    ValueError
        If a file is malformed (the message names the file and the problem).
    """
    from fepilot.rover.camera import CameraCalibration

    files = find_calibration(directory, robot)
    return CameraCalibration.from_files(files.intrinsic, files.extrinsic), files
