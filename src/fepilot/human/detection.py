"""Finding the hand: MediaPipe Hands, then a fallback pass when the first one finds nothing.

The first pass is MediaPipe Hands as configured (tracking between frames in video mode). When
it finds no hand, or one that fails the checks below, a second MediaPipe graph (static image
mode, lower thresholds ``fallback_detection_confidence``) looks again at a changed copy of the
frame. The changes, each a name in ``GestureConfig.fallback``:

* ``"downscale"``: the frame shrunk with area averaging so that its long side is
  ``downscale_px``. MediaPipe resizes every frame to its 192 x 192 palm-detector input by
  plain interpolation; on large or detailed frames that aliases, and a smoothed copy is found.
* ``"low_threshold"``: the same frame, with the fallback graph's lower thresholds.
* ``"swap_channels"``: red and blue exchanged. MediaPipe's palm detector depends on colour: on
  the photo of a grey-looking hand on a wooden, skin-coloured floor it finds nothing in the
  true colours (nor in grey), and finds the hand once red and blue are exchanged.

Two more, ``"mirror"`` (the frame flipped left-right) and ``"pad"`` (a black border), can be
configured; on the photo sets they found no hand that the three above miss (docs/operator.md).
A still image tries the configured passes in order until one finds a hand. In video mode a
frame without a hand tries one of them (the one that last worked first, else the next in
turn), so a frame costs at most two detections; and while no hand is found at all, only every
``fallback_every``-th frame does, which keeps frames without a hand cheap. Once a fallback pass
finds the hand, it runs on every frame the first pass misses. Every candidate must pass
:func:`~fepilot.human.hand.hand_problems` (palm at least ``min_palm_px`` long, hand
proportions, landmarks inside the image) and have a handedness score of at least
``min_score``; a fallback candidate needs ``max(min_score, fallback_min_score)``, since its
thresholds are lower.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fepilot.human.hand import hand_problems

if TYPE_CHECKING:
    from fepilot.human.gestures import GestureConfig

__all__ = ["FALLBACK_PASSES", "Detection", "HandDetector"]


#: A pass's view of the frame: the RGB image MediaPipe looks at, and the map from landmarks in
#: that image's pixels (N, 3) back to the frame's pixels; ``True`` when the view is mirrored
#: (MediaPipe's handedness label then flips).
View = tuple[NDArray[Any], Callable[[NDArray[np.float64]], NDArray[np.float64]], bool]


def _same(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    return pts


def _downscale(bgr: NDArray[Any], rgb: NDArray[Any], long_side: int) -> View:
    import cv2

    s = long_side / max(rgb.shape[:2])
    if s >= 1.0:
        return rgb, _same, False
    small = cv2.resize(rgb, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    k = np.array([rgb.shape[1] / small.shape[1], rgb.shape[0] / small.shape[0],
                  rgb.shape[1] / small.shape[1]])
    return small, lambda pts: pts * k, False


def _low_threshold(bgr: NDArray[Any], rgb: NDArray[Any], long_side: int) -> View:
    return rgb, _same, False


def _swap_channels(bgr: NDArray[Any], rgb: NDArray[Any], long_side: int) -> View:
    return bgr, _same, False  # OpenCV's BGR read as RGB: red and blue exchanged


def _mirror(bgr: NDArray[Any], rgb: NDArray[Any], long_side: int) -> View:
    w = rgb.shape[1]
    return rgb[:, ::-1], lambda pts: pts * np.array([-1.0, 1.0, 1.0]) + np.array([w, 0, 0]), True


def _pad(bgr: NDArray[Any], rgb: NDArray[Any], long_side: int) -> View:
    import cv2

    p = max(rgb.shape[:2]) // 4
    padded = cv2.copyMakeBorder(rgb, p, p, p, p, cv2.BORDER_CONSTANT, value=(0, 0, 0))
    return padded, lambda pts: pts - np.array([p, p, 0.0]), False


#: Fallback passes: name -> (frame BGR, frame RGB, downscale_px) -> View. The default uses the
#: first three; ``"mirror"`` (the frame flipped left-right) and ``"pad"`` (a black border a
#: quarter of the long side wide) were measured and left out (docs/operator.md).
FALLBACK_PASSES: dict[str, Callable[[NDArray[Any], NDArray[Any], int], View]] = {
    "downscale": _downscale,
    "low_threshold": _low_threshold,
    "swap_channels": _swap_channels,
    "mirror": _mirror,
    "pad": _pad,
}


@dataclass(frozen=True)
class Detection:
    """The outcome of looking for a hand in one frame.

    Attributes
    ----------
    points : ndarray, shape (21, 3), or None
        The accepted hand's landmarks in pixels of the frame (z scaled like x); None: no hand.
    handedness : str or None
        MediaPipe's ``"Left"`` / ``"Right"`` of the accepted hand, or of the best rejected one.
    score : float or None
        Its handedness score (also for a rejected hand, for logs).
    source : str or None
        Which pass found it: ``"first"`` or a fallback name; None when no hand was accepted.
    rejected : tuple of str
        Why candidates were turned down (``"first: score 0.41 < 0.6"``, ...).
    """

    points: NDArray[np.float64] | None
    handedness: str | None
    score: float | None
    source: str | None
    rejected: tuple[str, ...] = ()


_FLIP = {"Left": "Right", "Right": "Left"}


def _candidate(res: Any, view: View) -> tuple[NDArray[np.float64], str, float] | None:
    if not res.multi_hand_landmarks:
        return None
    image, to_frame, mirrored = view
    h, w = image.shape[:2]
    lms = res.multi_hand_landmarks[0].landmark
    pts = to_frame(np.array([[p.x * w, p.y * h, p.z * w] for p in lms], dtype=np.float64))
    cls = res.multi_handedness[0].classification[0]
    label = str(cls.label)
    return pts, _FLIP.get(label, label) if mirrored else label, float(cls.score)


class HandDetector:
    """MediaPipe Hands with the fallback passes and the plausibility checks.

    Parameters
    ----------
    config : GestureConfig
    static_image_mode : bool
        True for unrelated still images, False for video (tracking in the first pass).
    """

    def __init__(self, config: GestureConfig, static_image_mode: bool = False) -> None:
        import mediapipe as mp  # lazy: heavy, and only the operator's machine needs it

        self.config = config
        self.static_image_mode = static_image_mode
        hands = mp.solutions.hands.Hands
        self._first = hands(static_image_mode=static_image_mode, max_num_hands=1,
                            model_complexity=config.model_complexity,
                            min_detection_confidence=config.min_detection_confidence,
                            min_tracking_confidence=config.min_tracking_confidence)
        thr = config.fallback_detection_confidence
        self._second = None if not config.fallback else hands(
            static_image_mode=True, max_num_hands=1, model_complexity=config.model_complexity,
            min_detection_confidence=thr, min_tracking_confidence=thr)
        self._turn = 0  # video mode: the fallback pass to try next
        self._misses = 0  # video mode: frames in a row without a hand
        self._hit = False  # video mode: whether the last frame's hand came from a fallback
        self.passes_run: Counter[str] = Counter()  # how often each pass ran (logs, benchmarks)

    def _look(self, graph: Any, view: View, w: int, h: int, name: str,
              min_score: float, rejected: list[str]) -> Detection | None:
        self.passes_run[name] += 1
        cand = _candidate(graph.process(np.ascontiguousarray(view[0])), view)
        if cand is None:
            return None
        pts, label, score = cand
        problems = hand_problems(pts, (w, h), self.config.min_palm_px)
        if score < min_score:
            problems.insert(0, f"score {score:.2f} < {min_score:g}")
        if problems:
            rejected.append(f"{name}: {'; '.join(problems)}")
            return Detection(None, label, score, None)
        return Detection(pts, label, score, name)

    def look_again(self, frame_bgr: NDArray[Any], name: str | None = None) -> Detection:
        """One fallback pass (default: the first in ``config.fallback``) on a frame."""
        import cv2

        if self._second is None:
            raise ValueError("no fallback passes configured")
        name = name or self.config.fallback[0]
        h, w = frame_bgr.shape[:2]
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        rejected: list[str] = []
        got = self._look(self._second, FALLBACK_PASSES[name](frame_bgr, rgb,
                         self.config.downscale_px), w, h, name, self._fallback_score, rejected)
        return got or Detection(None, None, None, None, tuple(rejected))

    @property
    def _fallback_score(self) -> float:
        return max(self.config.min_score, self.config.fallback_min_score)

    def detect(self, frame_bgr: NDArray[Any]) -> Detection:
        """Look for one hand in a BGR uint8 frame (H, W, 3)."""
        import cv2

        h, w = frame_bgr.shape[:2]
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        rejected: list[str] = []
        best = self._look(self._first, (rgb, _same, False), w, h, "first",
                          self.config.min_score, rejected)
        if best is not None and best.points is not None:
            self._hit, self._misses = False, 0
            return best
        names = self.config.fallback
        due = self._hit or self._misses % self.config.fallback_every == 0
        if self.static_image_mode:
            order = names
        else:  # video: one pass, on the frames it is due
            order = (names[self._turn % len(names)],) if names and due else ()
        for name in order:
            view = FALLBACK_PASSES[name](frame_bgr, rgb, self.config.downscale_px)
            got = self._look(self._second, view, w, h, name, self._fallback_score, rejected)
            if got is not None and got.points is not None:
                self._hit, self._misses = True, 0
                return Detection(got.points, got.handedness, got.score, got.source,
                                 tuple(rejected))
            if got is not None and (best is None or (got.score or 0) > (best.score or 0)):
                best = got
            if not self.static_image_mode:
                self._turn += 1  # this pass found nothing: the next try is the next one
        self._hit = False
        self._misses += 1
        if best is None:
            return Detection(None, None, None, None, tuple(rejected))
        return Detection(None, best.handedness, best.score, None, tuple(rejected))

    def close(self) -> None:
        """Release MediaPipe's graphs."""
        self._first.close()
        if self._second is not None:
            self._second.close()
