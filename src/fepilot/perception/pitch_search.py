"""Online correction of the calibration's camera pitch (a mount that moved since calibration),
and of the lane width the votes assume.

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

The lane width (between the inner paint edges) is searched the same way (``LaneWidthSearch``,
offsets of the geometry's ``lane_width`` in 1 cm steps): a lane wider or narrower than assumed
splits the white and the yellow line's votes on d, which the same agreement sees, and without
it the pitch search would take a lane-width error for a pitch error. Pure bookkeeping: the
estimator projects and scores, these classes decide (``GridSearch``).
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
        _check(self.span_deg, self.step_deg, self.every, self.window, self.min_rounds,
               self.margin, self.prior, 10.0)


@dataclass(frozen=True)
class LaneWidthSearchConfig:
    """Grid and decision rule of the lane-width correction (as ``PitchSearchConfig``).

    Parameters
    ----------
    span_m : float
        Offsets of the geometry's lane width tried, -span_m..span_m; 0 disables the search.
    step_m : float
        Grid spacing, m.
    every, window, min_rounds, margin
        As ``PitchSearchConfig``.
    prior : float
        Penalty per m^2 of offset.
    """

    span_m: float = 0.03
    step_m: float = 0.01
    every: int = 6
    window: int = 200
    min_rounds: int = 10
    margin: float = 0.02
    prior: float = 50.0

    def __post_init__(self) -> None:
        _check(self.span_m, self.step_m, self.every, self.window, self.min_rounds,
               self.margin, self.prior, 0.1)


def _check(span: float, step: float, every: int, window: int, min_rounds: int, margin: float,
           prior: float, span_max: float) -> None:
    if not (math.isfinite(span) and 0 <= span <= span_max):
        raise ValueError(f"the span must be in [0, {span_max}], got {span!r}")
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"the step must be > 0, got {step!r}")
    if every < 1 or window < 1 or min_rounds < 1:
        raise ValueError("every, window and min_rounds must be >= 1")
    if not (margin >= 0 and prior >= 0):
        raise ValueError("margin and prior must be >= 0")


class GridSearch:
    """Which candidate to score on a frame, and the correction the scores support: the
    hill-climb of the module docstring on the grid ``step x (-n..n)``, n = floor(span / step).

    Attributes
    ----------
    candidates : array (C,)
        The corrections (0 among them).
    index : int
        The current correction's index into ``candidates``.
    rounds : int
        Rounds completed since the last step.
    gain : array (2,)
        Mean log-agreement gain of the lower and the upper neighbour over the current one.
    """

    def __init__(self, span: float, step: float, every: int, window: int, min_rounds: int,
                 margin: float, prior: float) -> None:
        n = math.floor(span / step + 1e-9)
        self.candidates: FloatArray = step * np.arange(-n, n + 1, dtype=np.float64)
        self.every, self.window, self.min_rounds = every, window, min_rounds
        self.margin, self.prior = margin, prior
        self.index = n
        self.rounds = 0
        self.gain = np.zeros(2)
        self._round: list[int] = []  # candidates of the open round, the current one first
        self._scores: list[float] = []
        self._frames = 0

    @property
    def enabled(self) -> bool:
        """False when there is nothing to search (a span below one step)."""
        return len(self.candidates) > 1

    @property
    def value(self) -> float:
        """The current correction."""
        return float(self.candidates[self.index])

    def due(self) -> tuple[int, bool] | None:
        """Count a frame with a known estimate: the candidate to score on it and whether it
        starts a round (None: not this frame's turn, or the search is off). A round starts
        with the current correction: score it on this frame's segments, and the round's
        neighbours on the same ones (at the grid's ends the missing neighbour is the current
        correction again, and is never chosen)."""
        if not self.enabled:
            return None
        self._frames += 1
        if self._frames % self.every:
            return None
        start = not self._round
        if start:
            last = len(self.candidates) - 1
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
        self.gain += (a[1:] - a[0] - self.gain) / min(self.rounds, self.window)
        if self.rounds < self.min_rounds:
            return False
        d = self.candidates
        nb = np.array([self.index - 1, self.index + 1])
        inside = (nb >= 0) & (nb < len(d))
        worth = np.where(inside, self.gain - self.prior
                         * (np.square(d[np.clip(nb, 0, len(d) - 1)]) - d[self.index] ** 2),
                         -np.inf)
        k = int(np.argmax(worth))
        if worth[k] <= self.margin:
            return False
        self.index = int(nb[k])
        self.rounds = 0
        self.gain[:] = 0.0
        return True


class PitchSearch(GridSearch):
    """The pitch correction's search (``CameraCalibration.pitched``).

    Parameters
    ----------
    config : PitchSearchConfig, optional
    """

    def __init__(self, config: PitchSearchConfig | None = None) -> None:
        self.config = c = config or PitchSearchConfig()
        super().__init__(c.span_deg, c.step_deg, c.every, c.window, c.min_rounds, c.margin,
                         c.prior)

    @property
    def candidates_deg(self) -> FloatArray:
        """The corrections, deg."""
        return self.candidates

    @property
    def correction_deg(self) -> float:
        """The current pitch correction, deg (positive: the camera looks further down)."""
        return self.value


class LaneWidthSearch(GridSearch):
    """The lane-width correction's search (offsets of ``LaneGeometry.lane_width``).

    Parameters
    ----------
    config : LaneWidthSearchConfig, optional
    """

    def __init__(self, config: LaneWidthSearchConfig | None = None) -> None:
        self.config = c = config or LaneWidthSearchConfig()
        super().__init__(c.span_m, c.step_m, c.every, c.window, c.min_rounds, c.margin,
                         c.prior)

    @property
    def offset_m(self) -> float:
        """The current offset of the lane width, m (positive: wider than assumed)."""
        return self.value
