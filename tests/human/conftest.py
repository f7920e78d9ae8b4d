"""Data for the human-side tests: the labelled photos and landmark fixtures (see photos.py)."""

from __future__ import annotations

from .photos import ALL_LABELS, DATA, HANDS, HANDS2, LABELS, LABELS2

__all__ = ["ALL_LABELS", "DATA", "HANDS", "HANDS2", "LABELS", "LABELS2"]
