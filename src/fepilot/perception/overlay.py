"""Drawing of detected segments and the estimate over a frame (for ``fepilot perceive``)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from fepilot.perception.detector import WHITE
from fepilot.perception.estimator import LaneEstimate, LanePoseEstimator


def draw_overlay(frame: NDArray[np.uint8], estimator: LanePoseEstimator,
                 estimate: LaneEstimate) -> NDArray[np.uint8]:
    """A copy of ``frame`` with the last segments (white: red, yellow: blue) and the estimate."""
    out = frame.copy()
    sx, sy = estimator.proc_to_frame
    segs = estimator.segments
    if len(segs):
        pts = segs.points * np.array([sx, sy])
        for (p, q), c in zip(pts, segs.color, strict=True):  # drawing only: a few dozen
            color = (0, 0, 255) if c == WHITE else (255, 0, 0)
            cv2.line(out, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), color, 2, cv2.LINE_AA)
    text = (f"d={estimate.d:+.3f} m  phi={estimate.phi:+.2f} rad  conf={estimate.confidence:.2f}"
            if estimate.known else f"unknown (conf={estimate.confidence:.2f})")
    cv2.rectangle(out, (0, 0), (out.shape[1], 26), (0, 0, 0), -1)
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                (80, 255, 80) if estimate.known else (80, 80, 255), 1, cv2.LINE_AA)
    return out
