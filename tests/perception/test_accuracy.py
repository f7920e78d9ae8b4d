"""Accuracy of the vision pipeline against the simulator's ground truth, around the lap."""

import cv2
import numpy as np
import pytest

from tests.perception.drives import odometry_drive_errors

N_FRAMES = 1000


@pytest.fixture(scope="module")
def errors() -> np.ndarray:
    """Drive 1000 frames (20 fps, 0.2 m/s, weaving in d and phi) with random lighting; rows
    (d error, phi error, curve, known)."""
    cv2.setNumThreads(1)
    rows = odometry_drive_errors(N_FRAMES)
    return rows[:, [1, 2, 0, 3]]


@pytest.mark.slow
def test_covers_straights_and_curves(errors: np.ndarray) -> None:
    assert 0.2 < errors[:, 2].mean() < 0.8
    assert errors[:, 3].mean() > 0.98  # known almost always


@pytest.mark.slow
def test_median_and_p95_lateral(errors: np.ndarray) -> None:
    ad = np.abs(errors[:, 0])
    assert np.median(ad) <= 0.01
    assert np.percentile(ad, 95) <= 0.03


@pytest.mark.slow
def test_median_heading(errors: np.ndarray) -> None:
    assert np.median(np.abs(errors[:, 1])) <= 0.05


@pytest.mark.slow
def test_p95_heading(errors: np.ndarray) -> None:
    assert np.percentile(np.abs(errors[:, 1]), 95) <= 0.15
