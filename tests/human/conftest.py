"""Shared data for the human-side tests: the labelled photos and landmark fixtures."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

HANDS = Path("/work/shared/data/hands")


def _labels() -> list[dict[str, str]]:
    path = HANDS / "labels.csv"
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


LABELS = _labels()
needs_data = pytest.mark.skipif(not LABELS, reason=f"{HANDS} not available")
