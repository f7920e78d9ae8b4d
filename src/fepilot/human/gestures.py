"""Gesture recognition: camera frame -> MediaPipe Hands -> finger states -> preference.

MediaPipe Hands (mediapipe 0.10.21, the legacy ``mediapipe.solutions.hands`` API, whose wheel
ships the palm-detection and landmark models: nothing is downloaded) finds one hand and its 21
landmarks, with a fallback pass when the first finds nothing (:mod:`fepilot.human.detection`);
:mod:`fepilot.human.hand` turns the landmarks into finger states in the hand's own frame;
:class:`~fepilot.human.mapping.GestureMapping` maps those to a command; a
:class:`~fepilot.human.mapping.CommandSmoother` votes over the last frames. A hand whose
MediaPipe score is below ``min_score`` counts as no hand. A reading close to a threshold in a
way that could change its command (:func:`doubt_matters`) gets a second look through the
first fallback pass, and the measures of both looks are averaged. mediapipe is imported only
when a recognizer is created, never when this package is imported.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.core.config import check_keys
from fepilot.human.detection import FALLBACK_PASSES, HandDetector
from fepilot.human.hand import (
    FingerStates,
    HandGeometry,
    doubtful,
    finger_measures,
    states_from_measures,
)
from fepilot.human.hand import palm_facing as _palm_facing
from fepilot.human.mapping import CommandSmoother, GestureMapping
from fepilot.rover.preferences import Preference

__all__ = [
    "GestureConfig",
    "GestureReading",
    "GestureRecognizer",
    "classify_landmarks",
    "doubt_matters",
]


@dataclass(frozen=True)
class GestureConfig:
    """Settings of the recognizer.

    Attributes
    ----------
    mapping : GestureMapping
        Finger tuples -> commands, and the no-hand behaviour.
    geometry : HandGeometry
        Thresholds of the finger-state rule.
    min_score : float
        Confidence threshold on MediaPipe's hand score, in [0, 1] (below: no hand).
    min_detection_confidence, min_tracking_confidence : float
        MediaPipe's own thresholds (the authors use 0.9 for detection, which misses some
        real photos here; 0.5 is MediaPipe's default).
    model_complexity : {0, 1}
        MediaPipe's landmark model (0: lite, the authors'; 1: full).
    window, min_votes : int
        Smoothing: a command must hold ``min_votes`` of the last ``window`` frames.
    fallback : tuple of str
        Passes tried when the first finds no plausible hand, in order (names in
        :data:`~fepilot.human.detection.FALLBACK_PASSES`; empty: no fallback).
    fallback_detection_confidence : float
        MediaPipe's detection and presence thresholds in the fallback passes, in [0, 1].
    fallback_min_score : float
        Handedness score a fallback hand needs (at least ``min_score``), in [0, 1].
    downscale_px : int
        Long side of the ``"downscale"`` pass's image (pixels).
    min_palm_px : float
        Shortest plausible palm |wrist -> middle knuckle| (pixels); smaller hands are rejected.
    fallback_every : int
        Video mode: while no hand is found, the fallback runs on every ``fallback_every``-th
        frame (1: every frame); once a fallback pass finds the hand it runs on every frame.
    second_look : bool
        Whether a doubtful reading is looked at again through the first fallback pass.
    """

    mapping: GestureMapping = field(default_factory=GestureMapping)
    geometry: HandGeometry = field(default_factory=HandGeometry)
    min_score: float = 0.6
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    model_complexity: int = 1
    window: int = 5
    min_votes: int = 3
    fallback: tuple[str, ...] = ("downscale", "low_threshold", "swap_channels")
    fallback_detection_confidence: float = 0.2
    fallback_min_score: float = 0.9
    downscale_px: int = 256
    min_palm_px: float = 16.0
    fallback_every: int = 3
    second_look: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.fallback, str):
            raise ValueError("GestureConfig.fallback is a list of pass names, not one string")
        object.__setattr__(self, "fallback", tuple(self.fallback))
        for name in self.fallback:
            if name not in FALLBACK_PASSES:
                raise ValueError(f"GestureConfig.fallback: unknown pass {name!r}; known: "
                                 f"{', '.join(FALLBACK_PASSES)}")
        if not isinstance(self.downscale_px, int) or self.downscale_px < 64:
            raise ValueError(f"GestureConfig.downscale_px must be an int >= 64, "
                             f"got {self.downscale_px!r}")
        if not isinstance(self.min_palm_px, int | float) or not self.min_palm_px >= 0:
            raise ValueError(f"GestureConfig.min_palm_px must be >= 0, got {self.min_palm_px!r}")
        if not isinstance(self.fallback_every, int) or self.fallback_every < 1:
            raise ValueError(f"GestureConfig.fallback_every must be an int >= 1, "
                             f"got {self.fallback_every!r}")
        if not isinstance(self.second_look, bool):
            raise ValueError(f"GestureConfig.second_look must be a bool, got {self.second_look!r}")
        for name in ("min_score", "min_detection_confidence", "min_tracking_confidence",
                     "fallback_detection_confidence", "fallback_min_score"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
                raise ValueError(f"GestureConfig.{name} must be in [0, 1], got {v!r}")
        if self.model_complexity not in (0, 1):
            raise ValueError(f"model_complexity must be 0 or 1, got {self.model_complexity!r}")
        CommandSmoother(self.window, self.min_votes)  # validates window / min_votes

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> GestureConfig:
        """Build from a mapping (``mapping`` / ``geometry`` may be nested dicts); unknown keys
        are errors naming the key."""
        check_keys(cls, values)
        kw = dict(values)
        if isinstance(kw.get("mapping"), dict):
            kw["mapping"] = GestureMapping.from_dict(kw["mapping"])
        if isinstance(kw.get("geometry"), dict):
            kw["geometry"] = HandGeometry.from_dict(kw["geometry"])
        return cls(**kw)


@dataclass(frozen=True)
class GestureReading:
    """What one frame shows.

    Attributes
    ----------
    hand : bool
        Whether a plausible hand above the confidence threshold was found.
    handedness : str or None
        MediaPipe's ``"Left"`` / ``"Right"`` label.
    score : float or None
        MediaPipe's handedness score for the hand (also when below ``min_score``).
    fingers : FingerStates or None
    palm_facing : bool or None
        Whether the camera sees the palm.
    raw : Preference or None
        This frame's command (None: no hand with ``no_hand="keep"``).
    command : Preference
        The smoothed command (for a still image, equal to ``raw`` or Stop).
    landmarks : ndarray, shape (21, 3), or None
        Landmarks in pixels (z scaled like x).
    measures : dict
        The measured quantities behind the finger states (for logs and ``--json``).
    source : str or None
        The detection pass that found the hand (``"first"``, ``"downscale"``, ...;
        ``"first+downscale"`` after a second look).
    doubtful : bool
        Whether the first reading lay near a threshold in a way that could change its command
        (:func:`doubt_matters`).
    """

    hand: bool
    handedness: str | None
    score: float | None
    fingers: FingerStates | None
    palm_facing: bool | None
    raw: Preference | None
    command: Preference
    landmarks: NDArray[np.float64] | None = None
    measures: dict[str, Any] = field(default_factory=dict)
    source: str | None = None
    doubtful: bool = False

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dictionary (no landmarks)."""
        return {
            "hand": self.hand,
            "handedness": self.handedness,
            "score": None if self.score is None else round(self.score, 4),
            "fingers": None if self.fingers is None else asdict(self.fingers),
            "finger_bits": None if self.fingers is None else "".join(
                map(str, self.fingers.as_bits())),
            "palm_facing": self.palm_facing,
            "command": self.command.value,
            "measures": self.measures,
            "source": self.source,
            "doubtful": self.doubtful,
        }


def doubt_matters(m: dict[str, NDArray[np.float64]], cfg: GestureConfig) -> bool:
    """Whether a reading is doubtful *and* the doubt could change its command.

    A measure within its margin of a threshold could fall on either side; the reading is worth
    a second look only if flipping some of those fingers changes the mapped command (a flat
    palm's thumb, for instance, does not: Stop either way).
    """
    geo = cfg.geometry
    if not doubtful(m, geo)[0]:
        return False
    values = np.concatenate([np.reshape(m["thumb_gap"], -1)[:1],
                             np.reshape(m["finger_ratio"], -1)[:4]])  # (5,)
    thr = np.array([geo.thumb_gap] + [geo.finger_ratio] * 4)
    margin = np.array([geo.gap_margin] + [geo.ratio_margin] * 4)
    bits = values > thr
    near = np.flatnonzero(np.abs(values - thr) < margin)
    base = cfg.mapping.command(FingerStates(*(bool(b) for b in bits)))
    for k in range(1, 2 ** len(near)):  # every way the near fingers could be misread
        flipped = bits.copy()
        flipped[near[[j for j in range(len(near)) if k >> j & 1]]] ^= True
        if cfg.mapping.command(FingerStates(*(bool(b) for b in flipped))) != base:
            return True
    return False


def _no_hand(cfg: GestureConfig, handedness: str | None, score: float | None) -> GestureReading:
    raw = cfg.mapping.command(None)
    return GestureReading(False, handedness, score, None, None, raw,
                          Preference.STOP if raw is None else raw)


def _reading(points: NDArray[np.float64], handedness: str | None, score: float | None,
             cfg: GestureConfig, m: dict[str, NDArray[np.float64]], source: str | None,
             doubt: bool) -> GestureReading:
    fingers = FingerStates(*(bool(b) for b in states_from_measures(m, cfg.geometry)[0]))
    measures = {k: np.round(np.asarray(v)[0], 3).tolist() for k, v in m.items()}
    facing = _palm_facing(points, handedness) if handedness in ("Left", "Right") else None
    raw = cfg.mapping.command(fingers)
    assert raw is not None
    return GestureReading(True, handedness, score, fingers, facing, raw, raw,
                          np.asarray(points, dtype=np.float64), measures, source, doubt)


def classify_landmarks(
    points: NDArray[np.float64] | None,
    handedness: str | None = None,
    score: float | None = None,
    config: GestureConfig | None = None,
) -> GestureReading:
    """Classify one hand given its landmarks (no smoothing, no second look).

    Parameters
    ----------
    points : ndarray, shape (21, 3), or None
        Cartesian landmarks (pixels), or None for no hand.
    handedness : str, optional
    score : float, optional
        Below ``config.min_score`` the hand counts as absent.
    """
    cfg = config or GestureConfig()
    if points is None or (score is not None and score < cfg.min_score):
        return _no_hand(cfg, handedness, score)
    m = finger_measures(points, cfg.geometry)
    return _reading(points, handedness, score, cfg, m, None, doubt_matters(m, cfg))


class GestureRecognizer:
    """MediaPipe Hands (with its fallback) plus the finger rule, the mapping and the smoother.

    Parameters
    ----------
    config : GestureConfig, optional
    static_image_mode : bool
        True for unrelated still images (detection on every image, every fallback pass),
        False for video (tracking between frames, faster; at most one fallback pass a frame).

    Examples
    --------
    >>> rec = GestureRecognizer(static_image_mode=True)   # doctest: +SKIP
    >>> rec.process(cv2.imread("hand.jpg")).command       # doctest: +SKIP
    <Preference.FORWARD: 'F'>
    """

    def __init__(self, config: GestureConfig | None = None, static_image_mode: bool = False):
        self.config = config or GestureConfig()
        self.detector = HandDetector(self.config, static_image_mode)
        self.smoother = CommandSmoother(self.config.window, self.config.min_votes)

    def detect(self, frame_bgr: NDArray[Any]) -> GestureReading:
        """Classify one BGR frame without smoothing."""
        img = np.asarray(frame_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected a BGR uint8 image (H, W, 3), got {img.dtype} {img.shape}")
        cfg = self.config
        det = self.detector.detect(img)
        if det.points is None:
            return _no_hand(cfg, det.handedness, det.score)
        m = finger_measures(det.points, cfg.geometry)
        doubt = doubt_matters(m, cfg)
        source = det.source
        if doubt and cfg.second_look and cfg.fallback and det.source == "first":
            again = self.detector.look_again(img)
            if again.points is not None:  # two looks at one hand: average what they measure
                m2 = finger_measures(again.points, cfg.geometry)
                m = {k: (m[k] + m2[k]) / 2.0 for k in m}
                source = f"{det.source}+{again.source}"
        return _reading(det.points, det.handedness, det.score, cfg, m, source, doubt)

    def process(self, frame_bgr: NDArray[Any]) -> GestureReading:
        """Classify one video frame and smooth: ``command`` is the smoothed command."""
        r = self.detect(frame_bgr)
        return replace(r, command=self.smoother.update(r.raw))

    def close(self) -> None:
        """Release MediaPipe's graphs."""
        self.detector.close()

    def __enter__(self) -> GestureRecognizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
