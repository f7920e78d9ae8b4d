"""The results table of a study: ``results.csv`` (one row appended per finished cell) and
``results.parquet`` (rewritten atomically every few cells and at the end), one row per run.

The CSV is the journal: a study that stops (Ctrl-C, a crash, a power cut) keeps every row it
appended, and ``load`` reads them back (a torn last line is dropped), typed by column.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ResultsTable", "read_csv_rows"]


def _column_type(values: Sequence[str]) -> type:
    """The narrowest of bool, int, float, str that reads every non-empty text."""
    got = [v for v in values if v != ""]
    if not got:
        return str
    if all(v in ("True", "False") for v in got):
        return bool
    for kind in (int, float):
        try:
            for v in got:
                kind(v)
        except ValueError:
            continue
        return kind
    return str


def read_csv_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results CSV, typed by column (empty = None); a torn last line is dropped."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return []
        texts = [r for r in reader if len(r) == len(header)]
    types = {name: _column_type([r[j] for r in texts]) for j, name in enumerate(header)}
    rows = []
    for r in texts:
        row: dict[str, Any] = {}
        for name, text in zip(header, r, strict=True):
            kind = types[name]
            if text == "":
                row[name] = None
            elif kind is bool:
                row[name] = text == "True"
            else:
                row[name] = kind(text)
        rows.append(row)
    return rows


def _arrow_type(values: Sequence[Any], numeric: bool = False) -> tuple[Any, list[Any]]:
    """A pyarrow type for a column and its values (mixed kinds fall back to text; an empty
    ``numeric`` column is float64)."""
    import pyarrow as pa

    got = [v for v in values if v is not None]
    if not got:
        return (pa.float64() if numeric else pa.string()), list(values)
    if all(isinstance(v, bool) for v in got):
        return pa.bool_(), list(values)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in got):
        return pa.int64(), list(values)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in got):
        return pa.float64(), [None if v is None else float(v) for v in values]
    return pa.string(), [None if v is None else str(v) for v in values]


class ResultsTable:
    """The table of a study in ``out``: rows by cell id, written as they come.

    Parameters
    ----------
    out : str or Path
        The study's folder.
    columns : sequence of str
        The columns, in order (a row's missing keys are empty; extra keys are added at the end).
    checkpoint : int
        Rewrite the Parquet file every this many new rows (and at least every 30 s).
    numeric : collection of str
        Columns that are numbers even when every row has them empty.
    """

    def __init__(self, out: str | Path, columns: Sequence[str], checkpoint: int = 10,
                 numeric: Collection[str] = ()) -> None:
        self.out = Path(out)
        self.numeric = frozenset(numeric)
        self.csv = self.out / "results.csv"
        self.parquet = self.out / "results.parquet"
        self.columns = list(columns)
        self.checkpoint = max(1, checkpoint)
        self.rows: dict[str, dict[str, Any]] = {}
        self._new = 0
        self._last = time.monotonic()
        self._written: list[str] | None = None  # the CSV's header as written

    def exists(self) -> bool:
        """Whether the folder already holds results."""
        return self.csv.is_file() or self.parquet.is_file()

    def load(self) -> list[dict[str, Any]]:
        """Read the rows written so far (the CSV, else the Parquet file); the latest row of a
        cell id wins."""
        if self.csv.is_file():
            rows = read_csv_rows(self.csv)
        elif self.parquet.is_file():
            import pyarrow.parquet as pq

            rows = pq.read_table(self.parquet).to_pylist()
        else:
            rows = []
        for row in rows:
            if row.get("cell_id"):
                self.rows[str(row["cell_id"])] = row
        return list(self.rows.values())

    def start(self) -> None:
        """Write the CSV afresh from the rows loaded so far, ready for appending."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._write_csv(self.rows.values())

    def add(self, row: dict[str, Any]) -> None:
        """Record a finished cell: append its CSV line, checkpoint the Parquet file now and then."""
        self.rows[str(row["cell_id"])] = row
        header = self._header(self.rows.values())
        if header != self._written or not self.csv.is_file():
            self._write_csv(self.rows.values())
        else:
            with open(self.csv, "a", newline="", encoding="utf-8") as f:
                csv.writer(f).writerow([_text(row.get(c)) for c in header])
        self._new += 1
        if self._new >= self.checkpoint or time.monotonic() - self._last > 30.0:
            self.write_parquet()

    def write(self, order: Iterable[str] = ()) -> list[dict[str, Any]]:
        """The final table: rows in ``order`` (cell ids) first, then the rest as they came;
        CSV and Parquet both rewritten atomically. Returns the rows."""
        rank = {cid: i for i, cid in enumerate(order)}
        rows = sorted(self.rows.values(),
                      key=lambda r: rank.get(str(r["cell_id"]), len(rank)))
        self.rows = {str(r["cell_id"]): r for r in rows}
        self._write_csv(rows)
        self.write_parquet()
        return rows

    def write_parquet(self) -> None:
        """Rewrite results.parquet from every row so far (a temporary file, then a rename)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = list(self.rows.values())
        header = self._header(rows)
        arrays, names = [], []
        for c in header:
            kind, values = _arrow_type([r.get(c) for r in rows], c in self.numeric)
            arrays.append(pa.array(values, type=kind))
            names.append(c)
        tmp = self.parquet.with_suffix(".parquet.tmp")
        pq.write_table(pa.Table.from_arrays(arrays, names=names), tmp)
        os.replace(tmp, self.parquet)
        self._new, self._last = 0, time.monotonic()

    # ------------------------------------------------------------------ internals
    def _header(self, rows: Iterable[dict[str, Any]]) -> list[str]:
        extra: dict[str, None] = {}
        known = set(self.columns)
        for r in rows:
            for k in r:
                if k not in known:
                    extra[k] = None
        return [*self.columns, *extra]

    def _write_csv(self, rows: Iterable[dict[str, Any]]) -> None:
        rows = list(rows)
        header = self._header(rows)
        tmp = self.csv.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(header)
            for r in rows:
                w.writerow([_text(r.get(c)) for c in header])
        os.replace(tmp, self.csv)
        self._written = header


def _text(value: Any) -> str:
    """A CSV field: empty for None, repr for floats (exact round trip)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)
