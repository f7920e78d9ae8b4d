"""Gesture recognition: camera frame -> MediaPipe Hands -> finger states -> preference.

MediaPipe Hands (mediapipe 0.10.21, the legacy ``mediapipe.solutions.hands`` API, whose wheel
ships the palm-detection and landmark models: nothing is downloaded) finds one hand and its 21
landmarks; :mod:`fepilot.human.hand` turns them into finger states in the hand's own frame;
:class:`~fepilot.human.mapping.GestureMapping` maps those to a command; a
:class:`~fepilot.human.mapping.CommandSmoother` votes over the last frames. A hand whose
MediaPipe score is below ``min_score`` counts as no hand. mediapipe is imported only when a
recognizer is created, never when this package is imported.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fepilot.core.config import check_keys
from fepilot.human.hand import FingerStates, HandGeometry, finger_measures, finger_states
from fepilot.human.hand import palm_facing as _palm_facing
from fepilot.human.mapping import CommandSmoother, GestureMapping
from fepilot.rover.preferences import Preference

__all__ = ["GestureConfig", "GestureReading", "GestureRecognizer", "classify_landmarks"]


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
    """

    mapping: GestureMapping = field(default_factory=GestureMapping)
    geometry: HandGeometry = field(default_factory=HandGeometry)
    min_score: float = 0.6
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    model_complexity: int = 1
    window: int = 5
    min_votes: int = 3

    def __post_init__(self) -> None:
        for name in ("min_score", "min_detection_confidence", "min_tracking_confidence"):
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
        Whether a hand above the confidence threshold was found.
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
        }


def classify_landmarks(
    points: NDArray[np.float64] | None,
    handedness: str | None = None,
    score: float | None = None,
    config: GestureConfig | None = None,
) -> GestureReading:
    """Classify one hand given its landmarks (no smoothing).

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
        raw = cfg.mapping.command(None)
        return GestureReading(False, handedness, score, None, None, raw,
                              Preference.STOP if raw is None else raw)
    fingers = finger_states(points, cfg.geometry)
    m = finger_measures(points, cfg.geometry)
    measures = {k: np.round(v[0], 3).tolist() for k, v in m.items()}
    facing = _palm_facing(points, handedness) if handedness in ("Left", "Right") else None
    raw = cfg.mapping.command(fingers)
    assert raw is not None
    return GestureReading(True, handedness, score, fingers, facing, raw, raw,
                          np.asarray(points, dtype=np.float64), measures)


class GestureRecognizer:
    """MediaPipe Hands plus the finger rule, the mapping and the smoother.

    Parameters
    ----------
    config : GestureConfig, optional
    static_image_mode : bool
        True for unrelated still images (detection on every image), False for video
        (tracking between frames, faster).

    Examples
    --------
    >>> rec = GestureRecognizer(static_image_mode=True)   # doctest: +SKIP
    >>> rec.process(cv2.imread("hand.jpg")).command       # doctest: +SKIP
    <Preference.FORWARD: 'F'>
    """

    def __init__(self, config: GestureConfig | None = None, static_image_mode: bool = False):
        import mediapipe as mp  # lazy: heavy, and only the operator's machine needs it

        self.config = config or GestureConfig()
        self._hands = mp.solutions.hands.Hands(
            static_image_mode=static_image_mode,
            max_num_hands=1,
            model_complexity=self.config.model_complexity,
            min_detection_confidence=self.config.min_detection_confidence,
            min_tracking_confidence=self.config.min_tracking_confidence,
        )
        self.smoother = CommandSmoother(self.config.window, self.config.min_votes)

    def detect(self, frame_bgr: NDArray[Any]) -> GestureReading:
        """Classify one BGR frame without smoothing."""
        import cv2

        img = np.asarray(frame_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected a BGR uint8 image (H, W, 3), got {img.dtype} {img.shape}")
        h, w = img.shape[:2]
        res = self._hands.process(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        if not res.multi_hand_landmarks:
            return classify_landmarks(None, config=self.config)
        lms = res.multi_hand_landmarks[0].landmark
        pts = np.array([[p.x * w, p.y * h, p.z * w] for p in lms], dtype=np.float64)
        cls = res.multi_handedness[0].classification[0]
        return classify_landmarks(pts, str(cls.label), float(cls.score), self.config)

    def process(self, frame_bgr: NDArray[Any]) -> GestureReading:
        """Classify one video frame and smooth: ``command`` is the smoothed command."""
        r = self.detect(frame_bgr)
        cmd = self.smoother.update(r.raw)
        return GestureReading(r.hand, r.handedness, r.score, r.fingers, r.palm_facing, r.raw,
                              cmd, r.landmarks, r.measures)

    def close(self) -> None:
        """Release MediaPipe's graph."""
        self._hands.close()

    def __enter__(self) -> GestureRecognizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
