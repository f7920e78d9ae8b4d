"""Shared data for the human-side tests: the labelled photos and landmark fixtures."""

from __future__ import annotations

import csv

import pytest

from tests.support import shared_dir

HANDS = shared_dir() / "data" / "hands"


def _labels() -> list[dict[str, str]]:
    path = HANDS / "labels.csv"
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


LABELS = _labels()
needs_data = pytest.mark.skipif(not LABELS, reason=f"{HANDS} not available")
