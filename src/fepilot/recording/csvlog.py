"""A per-run CSV log with the authors' columns plus ours, flushed after every row.

Columns, in order: the authors' ``time, step, d, phi, gesture_v, gesture_omega, chosen_v,
chosen_omega, barrier`` (``gesture_*`` is u_ref of the preference in force, ``barrier`` 0/1),
then ``preference, segment, curvature, x, y, theta, d_true, phi_true``. ``d, phi`` are what
the controller saw; the ``*_true`` columns and the pose are ground truth (empty on a real
robot, where they are unknown). Missing values are written as empty cells.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

AUTHORS_COLUMNS: tuple[str, ...] = (
    "time", "step", "d", "phi", "gesture_v", "gesture_omega", "chosen_v", "chosen_omega",
    "barrier",
)
EXTRA_COLUMNS: tuple[str, ...] = (
    "preference", "segment", "curvature", "x", "y", "theta", "d_true", "phi_true",
)
COLUMNS: tuple[str, ...] = AUTHORS_COLUMNS + EXTRA_COLUMNS
#: Columns kept as text (the rest are numbers).
TEXT_COLUMNS = {"preference", "segment", "reason", "operators", "veto"}


def _cell(key: str, value: Any) -> str:
    if value is None:
        return ""
    if key in TEXT_COLUMNS:
        return str(getattr(value, "value", value))
    if key in ("step", "barrier"):
        return str(int(value))
    f = float(value)
    return repr(f) if math.isfinite(f) else ""


class RunLog:
    """Append rows to a CSV file, flushing each one (a crash loses at most the current row).

    Parameters
    ----------
    path : str or Path
        The file to create (parent directories are made).
    extra_columns : sequence of str
        Further columns after ``COLUMNS``.

    Examples
    --------
    >>> with RunLog(path) as log:                       # doctest: +SKIP
    ...     log.write(time=0.0, step=0, d=0.01, phi=0.0, barrier=False, preference="F")
    """

    def __init__(self, path: str | Path, extra_columns: tuple[str, ...] = ()) -> None:
        self.path = Path(path)
        self.columns = COLUMNS + tuple(c for c in extra_columns if c not in COLUMNS)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[str] | None = open(self.path, "w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        self._writer.writerow(self.columns)
        self._file.flush()
        self.rows = 0

    def write(self, row: Mapping[str, Any] | None = None, **values: Any) -> None:
        """Write one row from a mapping and/or keywords; an unknown column is an error."""
        if self._file is None:
            raise ValueError(f"RunLog {self.path} is closed")
        data = dict(row or {}, **values)
        for key in data:
            if key not in self.columns:
                raise ValueError(f"unknown RunLog column {key!r}")
        self._writer.writerow([_cell(c, data.get(c)) for c in self.columns])
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def read_log(path: str | Path) -> dict[str, NDArray[Any]]:
    """Read a RunLog file back: numeric columns as float arrays (empty cells NaN), text as str."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = list(reader)
    out: dict[str, NDArray[Any]] = {}
    for j, name in enumerate(header):
        col = [r[j] if j < len(r) else "" for r in rows]
        if name in TEXT_COLUMNS:
            out[name] = np.array(col, dtype=str)
        else:
            out[name] = np.array([float(c) if c != "" else np.nan for c in col])
    return out
