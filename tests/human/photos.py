"""The labelled hand photographs in the repository, and the held-out image variants.

``tests/data/hands/`` and ``tests/data/hands2/`` hold real photographs labelled by a person
(``labels.csv``: file, gesture, command, source and licence; each folder's README gives the
attribution and the labelling rule) and MediaPipe's landmark fixtures (``hands/landmarks/``).
The variants (rotated, scaled, shrunk into a webcam-sized frame) are not used to choose any
threshold; they check that the choices generalize.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data"
HANDS = DATA / "hands"
HANDS2 = DATA / "hands2"
COMMANDS = ("F", "L", "R", "S", "none", "no_hand")


def read_labels(folder: Path) -> list[dict[str, str]]:
    """The rows of ``folder/labels.csv``, each with ``path`` (the photo) and ``set`` added."""
    with (folder / "labels.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{**r, "path": str(folder / r["file"]), "set": folder.name} for r in rows]


LABELS = read_labels(HANDS)
LABELS2 = read_labels(HANDS2)
ALL_LABELS = LABELS + LABELS2


def rotate(img: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate about the centre on a canvas large enough for the whole image (edges repeated)."""
    h, w = img.shape[:2]
    M = cv2.getRotationMatrix2D((w / 2, h / 2), degrees, 1.0)
    c, s = abs(M[0, 0]), abs(M[0, 1])
    W, H = int(h * s + w * c), int(h * c + w * s)
    M[0, 2] += W / 2 - w / 2
    M[1, 2] += H / 2 - h / 2
    return cv2.warpAffine(img, M, (W, H), borderMode=cv2.BORDER_REPLICATE)


def in_frame(img: np.ndarray, fraction: float = 0.6, w: int = 640, h: int = 480) -> np.ndarray:
    """The photo shrunk to ``fraction`` of a grey w x h frame (a hand farther from the webcam)."""
    s = fraction * min(w / img.shape[1], h / img.shape[0])
    small = cv2.resize(img, (int(img.shape[1] * s), int(img.shape[0] * s)),
                       interpolation=cv2.INTER_AREA)
    out = np.full((h, w, 3), 114, np.uint8)
    y, x = (h - small.shape[0]) // 2, (w - small.shape[1]) // 2
    out[y : y + small.shape[0], x : x + small.shape[1]] = small
    return out


def letterbox(img: np.ndarray, w: int = 640, h: int = 480) -> np.ndarray:
    """The photo scaled to fit a white w x h frame (what a 640 x 480 webcam delivers)."""
    s = min(w / img.shape[1], h / img.shape[0])
    small = cv2.resize(img, (int(img.shape[1] * s), int(img.shape[0] * s)))
    out = np.full((h, w, 3), 255, np.uint8)
    y, x = (h - small.shape[0]) // 2, (w - small.shape[1]) // 2
    out[y : y + small.shape[0], x : x + small.shape[1]] = small
    return out


#: Held-out variants: name -> transform of a BGR photo.
HELD_OUT: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "rotated +20": lambda im: rotate(im, 20.0),
    "rotated -20": lambda im: rotate(im, -20.0),
    "scaled x0.5": lambda im: cv2.resize(im, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA),
    "60% of a 640x480 frame": lambda im: in_frame(im, 0.6),
}


def confusion(pairs: list[tuple[str, str]]) -> dict[str, dict[str, int]]:
    """Counts ``matrix[labelled][recognized]`` over (labelled, recognized) command pairs."""
    m = {a: dict.fromkeys(COMMANDS, 0) for a in COMMANDS}
    for want, got in pairs:
        m[want][got] += 1
    return m


def format_confusion(m: dict[str, dict[str, int]], title: str = "") -> str:
    """A Markdown table: rows labelled, columns recognized."""
    rows = [f"{title}" if title else "",
            "| labelled \\ recognized | " + " | ".join(COMMANDS) + " |",
            "|---|" + "---|" * len(COMMANDS)]
    rows += [f"| {a} | " + " | ".join(str(m[a][b]) for b in COMMANDS) + " |" for a in COMMANDS]
    return "\n".join(r for r in rows if r)
