"""Accuracy on held-out randomized worlds: plain videos (no motion input), both directions.

The worlds are drawn from ``fepilot.sim.randomize.HELD_OUT`` (wider than the ranges the
estimator was developed on) with the fixed ``HELD_OUT_SEEDS``; the estimator gets the
*reported* calibration (with its calibration error) and the default lane geometry (it is not
told the world's widths). Ground truth: the track's own lane pose.

The bounds are regression guards at about 1.5 x the measured level (here: straights 0.9 /
2.4 cm, 0.029 / 0.209 rad; curves 0.8 / 3.1 cm, 0.082 / 0.238 rad; docs/perception.md lists
the figures per randomization family and for all families at once): with every family drawn
from the held-out ranges at once the issue's targets are met by the medians and the lateral
p95s, not by the heading p95s.
"""

import cv2
import numpy as np
import pytest

from fepilot.sim.randomize import HELD_OUT, HELD_OUT_SEEDS
from tests.perception.drives import plain_video_errors


@pytest.fixture(scope="module")
def errors() -> np.ndarray:
    cv2.setNumThreads(1)
    return plain_video_errors(HELD_OUT, tuple(HELD_OUT_SEEDS[:2]), frames=160)


@pytest.mark.slow
def test_known_most_of_the_time(errors: np.ndarray) -> None:
    assert errors[:, 3].mean() >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("curve, d_med, phi_med", [(0, 0.015, 0.05), (1, 0.02, 0.12)])
def test_medians(errors: np.ndarray, curve: int, d_med: float,
                                    phi_med: float) -> None:
    sel = (errors[:, 0] == curve) & (errors[:, 3] > 0)
    assert sel.sum() > 50
    assert np.median(np.abs(errors[sel, 1])) <= d_med
    assert np.median(np.abs(errors[sel, 2])) <= phi_med


@pytest.mark.slow
def test_straight_p95(errors: np.ndarray) -> None:
    sel = (errors[:, 0] == 0) & (errors[:, 3] > 0)
    assert np.percentile(np.abs(errors[sel, 1]), 95) <= 0.04
    assert np.percentile(np.abs(errors[sel, 2]), 95) <= 0.3


@pytest.mark.slow
def test_curve_p95(errors: np.ndarray) -> None:
    sel = (errors[:, 0] == 1) & (errors[:, 3] > 0)
    assert np.percentile(np.abs(errors[sel, 1]), 95) <= 0.05
    assert np.percentile(np.abs(errors[sel, 2]), 95) <= 0.4
