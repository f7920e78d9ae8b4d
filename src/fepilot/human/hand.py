"""Finger states from the 21 hand landmarks, in the hand's own frame.

The authors decide "finger up" from image axes (thumb tip right of its joint, finger tips above
their middle joint): that assumes an upright right hand and fails on a left hand, a rolled
wrist, a hand pointing down or a mirrored webcam. Here every measure is a ratio of distances or
a distance in palm lengths, so it is unchanged by any rotation, translation, scale *and
reflection* of the landmarks (hence the same for a left hand, a right hand, a hand pointing up
or down, and a mirror image):

* **hand frame**: origin the wrist (0); axis ``y`` from the wrist to the middle-finger knuckle
  (9); axis ``x`` from the little-finger knuckle (17) towards the index knuckle (5), made
  orthogonal to ``y`` (so ``+x`` always points to the thumb side, whatever the chirality);
  unit length the palm length |0 -> 9|.
* **index .. pinky** are extended when the tip is farther from the wrist than the middle joint
  (PIP) by the factor ``finger_ratio``: |0 -> tip| / |0 -> PIP| (0.47-0.83 curled,
  1.23-1.47 straight on the labelled photos).
* **thumb** is extended when its tip stands away from the rest of the hand: the distance from
  the thumb tip to the nearest joint (knuckle, PIP or DIP) of the four fingers is more than
  ``thumb_gap`` palm lengths. A thumb folded into a fist, laid along the index (ASL "A"),
  across the curled fingers (ASL "S", "I") or across the palm (ASL "B") touches the hand
  (0.08-0.25 on the labelled fists and pinkies; 0.36 in MediaPipe's open-hand fixture, thumb
  against the index); a thumbs-up or a call sign holds it away (0.70-1.18).

Handedness (MediaPipe's label) does not enter the decision; it gives the chirality that tells
whether the camera sees the palm or the back of the hand (:func:`palm_facing`).
:func:`hand_problems` checks that a set of landmarks has the proportions of a hand at all.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.config import check_finite_numbers, check_keys

__all__ = [
    "FINGERS",
    "FingerStates",
    "HandGeometry",
    "doubtful",
    "finger_measures",
    "finger_states",
    "finger_states_batch",
    "hand_frame",
    "hand_problems",
    "palm_facing",
    "states_from_measures",
]

#: Finger names, in MediaPipe's order.
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
WRIST, THUMB_TIP, INDEX_MCP, MIDDLE_MCP, RING_MCP, PINKY_MCP = 0, 4, 5, 9, 13, 17
_PIPS = np.array([6, 10, 14, 18])
_TIPS = np.array([8, 12, 16, 20])
#: Knuckles, PIP and DIP joints of index .. pinky: what a folded thumb touches.
_FINGER_JOINTS = np.array([5, 6, 7, 9, 10, 11, 13, 14, 15, 17, 18, 19])
#: Bones of the five fingers (joint pairs), for the proportion check.
_PHALANGES = np.array([(1, 2), (2, 3), (3, 4), (5, 6), (6, 7), (7, 8), (9, 10), (10, 11),
                       (11, 12), (13, 14), (14, 15), (15, 16), (17, 18), (18, 19), (19, 20)])


@dataclass(frozen=True)
class FingerStates:
    """Which fingers are extended (True) — the authors' (thumb, index, middle, ring, pinky)."""

    thumb: bool
    index: bool
    middle: bool
    ring: bool
    pinky: bool

    def as_bits(self) -> tuple[int, int, int, int, int]:
        """The tuple of 0/1 the authors' mapping is written in."""
        return tuple(int(b) for b in astuple(self))  # type: ignore[return-value]


@dataclass(frozen=True)
class HandGeometry:
    """Thresholds of the finger-state rule (lengths in palm lengths |wrist -> middle knuckle|).

    Attributes
    ----------
    finger_ratio : float
        A finger is extended when |wrist->tip| > finger_ratio * |wrist->PIP|.
    thumb_gap : float
        The thumb is extended when its tip is farther than this from every knuckle, PIP and
        DIP joint of the four fingers.
    ratio_margin, gap_margin : float
        A reading with a finger ratio within ``ratio_margin`` of ``finger_ratio``, or a thumb
        gap within ``gap_margin`` of ``thumb_gap``, is doubtful (worth a second look).
    depth_weight : float
        Weight of MediaPipe's relative depth z in the distances (0 = image plane only).
    """

    finger_ratio: float = 1.05
    thumb_gap: float = 0.5
    ratio_margin: float = 0.08
    gap_margin: float = 0.1
    depth_weight: float = 1.0

    def __post_init__(self) -> None:
        check_finite_numbers(self)
        if self.finger_ratio <= 0 or self.thumb_gap <= 0 or self.depth_weight < 0:
            raise ValueError("HandGeometry: finger_ratio and thumb_gap must be > 0, "
                             "depth_weight >= 0")
        if self.ratio_margin < 0 or self.gap_margin < 0:
            raise ValueError("HandGeometry: ratio_margin and gap_margin must be >= 0")

    @classmethod
    def from_dict(cls, values: dict[str, float]) -> HandGeometry:
        """Build from a mapping; an unknown key is an error naming it."""
        check_keys(cls, values)
        return cls(**values)


def _as_points(points: ArrayLike, geometry: HandGeometry) -> NDArray[np.float64]:
    P = np.asarray(points, dtype=np.float64)
    if P.shape[-2:] == (21, 2):
        P = np.concatenate([P, np.zeros((*P.shape[:-1], 1))], axis=-1)
    if P.shape[-2:] != (21, 3):
        raise ValueError(f"hand landmarks must have shape (..., 21, 3) or (..., 21, 2), "
                         f"got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("hand landmarks must be finite")
    return P * np.array([1.0, 1.0, geometry.depth_weight])


def hand_frame(
    points: ArrayLike, geometry: HandGeometry | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The hand's own frame.

    Parameters
    ----------
    points : array_like, shape (N, 21, 3) or (21, 3)
        Landmarks in any Cartesian units (pixels, or normalized x, y with z).

    Returns
    -------
    local : ndarray, shape (N, 21, 3)
        Landmarks in the hand frame (x to the thumb side, y to the fingers, z the normal),
        in palm lengths.
    axes : ndarray, shape (N, 3, 3)
        Rows x, y, z of the frame in input coordinates.
    palm : ndarray, shape (N,)
        The palm length |0 -> 9| in input units.
    """
    geo = geometry or HandGeometry()
    P = _as_points(points, geo).reshape(-1, 21, 3)
    rel = P - P[:, WRIST : WRIST + 1]  # (N, 21, 3)
    palm = np.sqrt(np.einsum("ni,ni->n", rel[:, MIDDLE_MCP], rel[:, MIDDLE_MCP]))  # (N,)
    if np.any(palm < 1e-9):
        raise ValueError("degenerate hand: wrist and middle knuckle coincide")
    y = rel[:, MIDDLE_MCP] / palm[:, None]
    lateral = rel[:, INDEX_MCP] - rel[:, PINKY_MCP]
    x = lateral - np.einsum("ni,ni->n", lateral, y)[:, None] * y  # Gram-Schmidt
    x = x / np.maximum(np.sqrt(np.einsum("ni,ni->n", x, x)), 1e-12)[:, None]
    z = x[:, [1, 2, 0]] * y[:, [2, 0, 1]] - x[:, [2, 0, 1]] * y[:, [1, 2, 0]]  # x cross y
    axes = np.stack([x, y, z], axis=1)  # (N, 3, 3)
    local = rel @ axes.transpose(0, 2, 1) / palm[:, None, None]
    return local, axes, palm


def finger_measures(
    points: ArrayLike, geometry: HandGeometry | None = None
) -> dict[str, NDArray[np.float64]]:
    """The quantities the rule thresholds.

    Parameters
    ----------
    points : array_like, shape (N, 21, 3) or (21, 3)

    Returns
    -------
    dict
        ``finger_ratio`` (N, 4): |0->tip| / |0->PIP| for index..pinky;
        ``thumb_gap`` (N,): distance from the thumb tip to the nearest knuckle, PIP or DIP
        joint of the four fingers, in palm lengths.
    """
    local, _, _ = hand_frame(points, geometry)
    tips = np.linalg.norm(local[:, _TIPS], axis=-1)  # (N, 4)
    pips = np.linalg.norm(local[:, _PIPS], axis=-1)
    gaps = np.linalg.norm(local[:, _FINGER_JOINTS] - local[:, THUMB_TIP : THUMB_TIP + 1],
                          axis=-1)  # (N, 12)
    return {"finger_ratio": tips / np.maximum(pips, 1e-12), "thumb_gap": gaps.min(axis=1)}


def states_from_measures(
    measures: dict[str, NDArray[np.float64]], geometry: HandGeometry | None = None
) -> NDArray[np.bool_]:
    """Threshold :func:`finger_measures` (or an average of several readings of one hand).

    Returns
    -------
    ndarray of bool, shape (N, 5)
        (thumb, index, middle, ring, pinky) extended.
    """
    geo = geometry or HandGeometry()
    ratio = np.asarray(measures["finger_ratio"], dtype=np.float64).reshape(-1, 4)
    gap = np.asarray(measures["thumb_gap"], dtype=np.float64).reshape(-1)
    return np.concatenate([(gap > geo.thumb_gap)[:, None], ratio > geo.finger_ratio], axis=1)


def doubtful(
    measures: dict[str, NDArray[np.float64]], geometry: HandGeometry | None = None
) -> NDArray[np.bool_]:
    """Whether a reading lies near a threshold (within the margins), shape (N,)."""
    geo = geometry or HandGeometry()
    ratio = np.asarray(measures["finger_ratio"], dtype=np.float64).reshape(-1, 4)
    gap = np.asarray(measures["thumb_gap"], dtype=np.float64).reshape(-1)
    near_ratio = np.any(np.abs(ratio - geo.finger_ratio) < geo.ratio_margin, axis=1)
    return near_ratio | (np.abs(gap - geo.thumb_gap) < geo.gap_margin)


def finger_states_batch(
    points: ArrayLike, geometry: HandGeometry | None = None
) -> NDArray[np.bool_]:
    """Finger states of N hands at once.

    Parameters
    ----------
    points : array_like, shape (N, 21, 3) or (N, 21, 2)

    Returns
    -------
    ndarray of bool, shape (N, 5)
        (thumb, index, middle, ring, pinky) extended.
    """
    return states_from_measures(finger_measures(points, geometry), geometry)


def finger_states(points: ArrayLike, geometry: HandGeometry | None = None) -> FingerStates:
    """Finger states of one hand (see the module docstring for the rule).

    Parameters
    ----------
    points : array_like, shape (21, 3) or (21, 2)
        One hand's landmarks in Cartesian units (for MediaPipe's normalized output, multiply
        x by the image width, y by the height and z by the width first).
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2:
        raise ValueError(f"one hand has shape (21, 3), got {P.shape}")
    row = finger_states_batch(P[None], geometry)[0]
    return FingerStates(*(bool(b) for b in row))


def hand_problems(
    points: ArrayLike,
    size: tuple[int, int] | None = None,
    min_palm: float = 0.0,
    margin: float = 0.5,
) -> list[str]:
    """Why a set of landmarks is not a plausible hand (empty list: plausible).

    The bounds are anatomical and wide (MediaPipe always draws some hand, so these catch
    gross failures; a confident false hand usually has the right shape and is rejected by its
    score and size instead):

    * the palm length |0 -> 9| is at least ``min_palm`` (input units);
    * the index and little-finger metacarpals |0 -> 5|, |0 -> 17| are 0.6-1.6 palm lengths
      (about 1.0 and 0.9 on real hands) and the knuckles run index, middle, ring, little
      across the palm (to within 0.05 palm lengths);
    * no phalanx is longer than 1.2 palm lengths (real ones: 0.1-0.7);
    * with ``size = (width, height)``, no landmark lies more than ``margin`` palm lengths
      outside the image.

    Parameters
    ----------
    points : array_like, shape (21, 3) or (21, 2)
        One hand's landmarks (pixels when ``size`` is given).
    """
    P = np.asarray(points, dtype=np.float64)
    if P.shape not in ((21, 3), (21, 2)) or not np.all(np.isfinite(P)):
        return ["not 21 finite landmarks"]
    palm = float(np.linalg.norm(P[MIDDLE_MCP, :2] - P[WRIST, :2]))
    out: list[str] = []
    if palm < max(min_palm, 1e-9):
        return [f"palm {palm:.1f} shorter than {min_palm:g}"]
    local, _, _ = hand_frame(P)
    L = local[0]
    for k in (INDEX_MCP, PINKY_MCP):
        r = float(np.linalg.norm(L[k]))
        if not 0.6 <= r <= 1.6:
            out.append(f"metacarpal 0-{k} is {r:.2f} palm lengths")
    x = L[[INDEX_MCP, MIDDLE_MCP, RING_MCP, PINKY_MCP], 0]
    if np.any(np.diff(x) > 0.05):  # index, middle, ring, little from the thumb side
        out.append("knuckles out of order across the palm")
    bones = np.linalg.norm(L[_PHALANGES[:, 0]] - L[_PHALANGES[:, 1]], axis=-1)
    if np.max(bones) > 1.2:
        out.append(f"a phalanx of {np.max(bones):.2f} palm lengths")
    if size is not None:
        w, h = size
        lo = -margin * palm
        if (np.min(P[:, :2]) < lo or np.max(P[:, 0]) > w - lo or np.max(P[:, 1]) > h - lo):
            out.append("landmarks outside the image")
    return out


def palm_facing(points: ArrayLike, handedness: str) -> bool:
    """True when the camera sees the palm (not the back of the hand).

    Parameters
    ----------
    points : array_like, shape (21, 2) or (21, 3)
        Image coordinates with y pointing down (pixels or normalized).
    handedness : {"Left", "Right"}
        MediaPipe's label (which assumes a mirrored, selfie-style image; mirroring the image
        flips both the label and the chirality below, so the answer is unchanged).
    """
    if handedness not in ("Left", "Right"):
        raise ValueError(f"handedness must be 'Left' or 'Right', got {handedness!r}")
    P = np.asarray(points, dtype=np.float64)[:, :2]
    lateral = P[INDEX_MCP] - P[PINKY_MCP]
    up = P[MIDDLE_MCP] - P[WRIST]
    chirality = float(np.sign(lateral[0] * up[1] - lateral[1] * up[0]))  # 2-D cross product
    return chirality * (1.0 if handedness == "Right" else -1.0) > 0
