"""Online correction of the calibration's camera pitch (a mount that moved since calibration).

A pitch error of a degree scales the floor by several per cent at 0.3-0.5 m, more with the
distance: lines that are parallel on the floor come out converging, the lane wider far away
than near, and the votes of the near and the far segments disagree on the pose. The search
keeps a grid of pitch corrections ``delta`` (``CameraCalibration.pitched``) and climbs it one
step at a time. A round scores the current correction and its two neighbours by the agreement
of one frame's segments on one pose under each (``HistogramLaneFilter.agreement``: the peak of
their vote histogram over their total vote), one candidate every ``every`` frames on the
segments of the frame the round started with: a round costs one extra vote every ``every``
frames and compares the candidates on the same evidence. Each neighbour's
``log a(neighbour) - log a(current)`` enters a running mean (the last ``window`` rounds);
after ``min_rounds`` rounds the correction moves to the neighbour whose

    mean log-agreement gain - prior x (delta_neighbour^2 - delta_current^2)

exceeds ``margin`` (docs/perception.md, "The calibration's pitch"), and the means restart. The
calibration is probably right: the prior and the margin keep it unless the evidence is clear.
Pure bookkeeping: the estimator projects and scores, this class decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PitchSearchConfig:
    """Grid and decision rule of the pitch correction.

    Parameters
    ----------
    span_deg : float
        Corrections tried, -span_deg..span_deg; 0 disables the search.
    step_deg : float
        Grid spacing, deg.
    every : int
        Frames (with a known estimate) per scored candidate.
    window : int
        Rounds averaged (a running mean up to ``window`` rounds, then exponential).
    min_rounds : int
        Rounds before a step (counted again after each step).
    margin : float
        Mean log-agreement a neighbour must gain over the current correction.
    prior : float
        Penalty per deg^2 of correction.
    """

    span_deg: float = 2.0
    step_deg: float = 0.5
    every: int = 3
    window: int = 200
    min_rounds: int = 30
    margin: float = 0.02
    prior: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.span_deg) and 0 <= self.span_deg <= 10):
            raise ValueError(f"span_deg must be in [0, 10], got {self.span_deg!r}")
        if not (math.isfinite(self.step_deg) and self.step_deg > 0):
            raise ValueError(f"step_deg must be > 0, got {self.step_deg!r}")
        if self.every < 1 or self.window < 1 or self.min_rounds < 1:
            raise ValueError("every, window and min_rounds must be >= 1")
        if not (self.margin >= 0 and self.prior >= 0):
            raise ValueError("margin and prior must be >= 0")


class PitchSearch:
    """Which correction to score on a frame, and the correction the scores support.

    Parameters
    ----------
    config : PitchSearchConfig, optional

    Attributes
    ----------
    candidates_deg : array (C,)
        The corrections, deg (0 among them).
    index : int
        The current correction's index into ``candidates_deg``.
    rounds : int
        Rounds completed since the last step.
    gain : array (2,)
        Mean log-agreement gain of the lower and the upper neighbour over the current one.
    """

    def __init__(self, config: PitchSearchConfig | None = None) -> None:
        self.config = c = config or PitchSearchConfig()
        n = math.floor(c.span_deg / c.step_deg + 1e-9)
        self.candidates_deg: FloatArray = c.step_deg * np.arange(-n, n + 1, dtype=np.float64)
        self.index = n
        self.rounds = 0
        self.gain = np.zeros(2)
        self._round: list[int] = []  # candidates of the open round, the current one first
        self._scores: list[float] = []
        self._frames = 0

    @property
    def enabled(self) -> bool:
        """False when there is nothing to search (``span_deg`` below one step)."""
        return len(self.candidates_deg) > 1

    @property
    def correction_deg(self) -> float:
        """The current pitch correction, deg (positive: the camera looks further down)."""
        return float(self.candidates_deg[self.index])

    def due(self) -> tuple[int, bool] | None:
        """Count a frame with a known estimate: the candidate to score on it and whether it
        starts a round (None: not this frame's turn, or the search is off). A round starts
        with the current correction: score it on this frame's segments, and the round's
        neighbours on the same ones (at the grid's ends the missing neighbour is the current
        correction again, and is never chosen)."""
        if not self.enabled:
            return None
        self._frames += 1
        if self._frames % self.config.every:
            return None
        start = not self._round
        if start:
            last = len(self.candidates_deg) - 1
            self._round = [self.index, max(self.index - 1, 0), min(self.index + 1, last)]
            self._scores = []
        return self._round[len(self._scores)], start

    def abandon(self) -> None:
        """Drop the open round (the next candidate due is the current correction)."""
        self._round = []

    def record(self, score: float | None) -> bool:
        """The agreement of the candidate ``due`` returned (None or not positive: the round
        is abandoned). Returns True when the correction changed."""
        if score is None or not (math.isfinite(score) and score > 0):
            self.abandon()
            return False
        self._scores.append(math.log(score))
        if len(self._scores) < len(self._round):
            return False
        a = np.array(self._scores)
        self.abandon()
        self.rounds += 1
        self.gain += (a[1:] - a[0] - self.gain) / min(self.rounds, self.config.window)
        if self.rounds < self.config.min_rounds:
            return False
        d = self.candidates_deg
        nb = np.array([self.index - 1, self.index + 1])
        inside = (nb >= 0) & (nb < len(d))
        value = np.where(inside, self.gain - self.config.prior
                         * (np.square(d[np.clip(nb, 0, len(d) - 1)]) - d[self.index] ** 2),
                         -np.inf)
        k = int(np.argmax(value))
        if value[k] <= self.config.margin:
            return False
        self.index = int(nb[k])
        self.rounds = 0
        self.gain[:] = 0.0
        return True
