"""The per-run CSV log: the authors' columns, flushing, reading back."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from fepilot.recording.csvlog import AUTHORS_COLUMNS, COLUMNS, RunLog, read_log


def test_columns_are_the_authors_then_ours() -> None:
    assert AUTHORS_COLUMNS == ("time", "step", "d", "phi", "gesture_v", "gesture_omega",
                               "chosen_v", "chosen_omega", "barrier")
    assert COLUMNS[9:] == ("preference", "segment", "curvature", "x", "y", "theta", "d_true",
                           "phi_true")


def test_rows_are_flushed_before_close(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "log.csv"
    log = RunLog(path)
    log.write(time=0.2, step=1, d=-0.01, phi=0.1, barrier=True, preference="F")
    with open(path, newline="") as fh:  # read by another handle while the log is open
        rows = list(csv.reader(fh))
    assert rows[0] == list(COLUMNS)
    assert rows[1][:4] == ["0.2", "1", "-0.01", "0.1"] and rows[1][8] == "1"
    assert rows[1][9] == "F" and rows[1][10] == ""  # missing values are empty
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        log.write(time=1.0)


def test_round_trip_and_bad_values(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    with RunLog(path, extra_columns=("note_value",)) as log:
        log.write({"time": 0.0, "d": 1e-17, "segment": "curve"}, note_value=3.5)
        log.write(time=0.2, d=float("nan"), phi=float("inf"))
        with pytest.raises(ValueError, match="bogus"):
            log.write(bogus=1)
    data = read_log(path)
    assert data["d"][0] == 1e-17 and math.isnan(data["d"][1]) and math.isnan(data["phi"][1])
    assert data["segment"].tolist() == ["curve", ""]
    assert data["note_value"][0] == 3.5
