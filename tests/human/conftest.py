"""Data for the human-side tests: the labelled photos and landmark fixtures, in the repository.

``tests/data/hands/`` and ``tests/data/hands2/`` hold real photographs labelled by a person
(``labels.csv``: file, gesture, command, source and licence; see each folder's README for the
attribution and the labelling rule) and MediaPipe's landmark fixtures (``hands/landmarks/``).
"""

from __future__ import annotations

import csv
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data"
HANDS = DATA / "hands"
HANDS2 = DATA / "hands2"
PHOTO_SETS = (HANDS, HANDS2)


def read_labels(folder: Path) -> list[dict[str, str]]:
    """The rows of ``folder/labels.csv``, each with ``path`` (the photo) and ``set`` added."""
    with (folder / "labels.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{**r, "path": str(folder / r["file"]), "set": folder.name} for r in rows]


LABELS = read_labels(HANDS)
LABELS2 = read_labels(HANDS2)
ALL_LABELS = LABELS + LABELS2
