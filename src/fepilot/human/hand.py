"""Finger states from the 21 hand landmarks, in the hand's own frame.

The authors decide "finger up" from image axes (thumb tip right of its joint, finger tips above
their middle joint): that assumes an upright right hand and fails on a left hand, a rolled
wrist or a mirrored webcam. Here every measure is a ratio of distances or a coordinate in a
frame built from the hand itself, so it is unchanged by any rotation, translation, scale *and
reflection* of the landmarks (hence the same for a left hand, a right hand and a mirror image):

* **hand frame**: origin the wrist (0); axis ``y`` from the wrist to the middle-finger knuckle
  (9); axis ``x`` from the little-finger knuckle (17) towards the index knuckle (5), made
  orthogonal to ``y`` (so ``+x`` always points to the thumb side, whatever the chirality);
  unit length the palm length |0 -> 9|.
* **index .. pinky** are extended when the tip is farther from the wrist than the middle joint
  (PIP) by the factor ``finger_ratio``: |0 -> tip| / |0 -> PIP| (about 0.5-0.8 curled,
  1.3-1.45 straight on real hands).
* **thumb** is extended when its tip stands out sideways beyond the index knuckle by more
  than ``thumb_out`` palm lengths, or, lying along the index side (offset above
  ``thumb_side``), does not reach forward past the knuckle line by more than ``thumb_wrap``
  (a thumb that wraps over curled fingers reaches well past it).

Handedness (MediaPipe's label) does not enter the decision; it gives the chirality that tells
whether the camera sees the palm or the back of the hand (:func:`palm_facing`).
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
    "finger_measures",
    "finger_states",
    "finger_states_batch",
    "hand_frame",
    "palm_facing",
]

#: Finger names, in MediaPipe's order.
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
WRIST, THUMB_TIP, INDEX_MCP, MIDDLE_MCP, PINKY_MCP = 0, 4, 5, 9, 17
_PIPS = np.array([6, 10, 14, 18])
_TIPS = np.array([8, 12, 16, 20])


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
    thumb_out : float
        Thumb extended when its tip is more than this far beyond the index knuckle, sideways.
    thumb_side : float
        ... or more than this far sideways and ...
    thumb_wrap : float
        ... not more than this far forward of the index knuckle (else it wraps a fist).
    depth_weight : float
        Weight of MediaPipe's relative depth z in the distances (0 = image plane only).
    """

    finger_ratio: float = 1.05
    thumb_out: float = 0.5
    thumb_side: float = 0.08
    thumb_wrap: float = 0.2
    depth_weight: float = 1.0

    def __post_init__(self) -> None:
        check_finite_numbers(self)
        if self.finger_ratio <= 0 or self.depth_weight < 0:
            raise ValueError("HandGeometry: finger_ratio must be > 0 and depth_weight >= 0")
        if self.thumb_side >= self.thumb_out:
            raise ValueError("HandGeometry: thumb_side must be smaller than thumb_out")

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
    palm = np.linalg.norm(rel[:, MIDDLE_MCP], axis=-1)  # (N,)
    lateral = rel[:, INDEX_MCP] - rel[:, PINKY_MCP]
    if np.any(palm < 1e-9):
        raise ValueError("degenerate hand: wrist and middle knuckle coincide")
    y = rel[:, MIDDLE_MCP] / palm[:, None]
    x = lateral - np.sum(lateral * y, axis=-1, keepdims=True) * y  # Gram-Schmidt
    xn = np.linalg.norm(x, axis=-1, keepdims=True)
    x = x / np.maximum(xn, 1e-12)
    z = np.cross(x, y)
    axes = np.stack([x, y, z], axis=1)  # (N, 3, 3)
    local = np.einsum("nkj,nij->nik", axes, rel) / palm[:, None, None]
    return local, axes, palm


def finger_measures(
    points: ArrayLike, geometry: HandGeometry | None = None
) -> dict[str, NDArray[np.float64]]:
    """The quantities the rule thresholds, shape (N,) or (N, 4) each.

    Returns
    -------
    dict
        ``finger_ratio`` (N, 4): |0->tip| / |0->PIP| for index..pinky;
        ``thumb_side`` (N,): tip offset beyond the index knuckle along x (palm lengths);
        ``thumb_reach`` (N,): tip offset forward of the index knuckle along y.
    """
    local, _, _ = hand_frame(points, geometry)
    tips = np.linalg.norm(local[:, _TIPS], axis=-1)  # (N, 4)
    pips = np.linalg.norm(local[:, _PIPS], axis=-1)
    off = local[:, THUMB_TIP] - local[:, INDEX_MCP]  # (N, 3)
    return {"finger_ratio": tips / np.maximum(pips, 1e-12), "thumb_side": off[:, 0],
            "thumb_reach": off[:, 1]}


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
    geo = geometry or HandGeometry()
    m = finger_measures(points, geo)
    fingers = m["finger_ratio"] > geo.finger_ratio  # (N, 4)
    side, reach = m["thumb_side"], m["thumb_reach"]
    thumb = (side > geo.thumb_out) | ((side > geo.thumb_side) & (reach < geo.thumb_wrap))
    return np.concatenate([thumb[:, None], fingers], axis=1)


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
