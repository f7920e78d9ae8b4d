"""Action grids and the differential-drive feasibility filter: counts and boundary ties."""

import numpy as np
import pytest

from fepilot.rover.grid import DiffDriveLimits, action_grid, candidate_grid


def _count_by_hand(vs, ws, inclusive, L=0.1, vmax=0.3, db=0.07, tol=1e-9):
    """An independent per-action count, written from NOTES.md's description."""
    n = 0
    for v in vs:
        for w in ws:
            wheels = (v + L / 2 * w, v - L / 2 * w)
            if inclusive:
                sat = any(abs(s) > vmax + tol for s in wheels)
            else:
                sat = any(abs(s) >= vmax - tol for s in wheels)
            dead = any(tol < abs(s) < db - tol for s in wheels)
            n += (not sat) and (abs(w) < tol or not dead)
    return n


CODE = ([0.025 * i for i in range(10)], [-2.5 + 0.25 * i for i in range(20)])
PAPER = (list(np.linspace(0, 0.25, 11)), list(np.linspace(-2.5, 2.5, 21)))


def test_code_grid_values():
    u = candidate_grid(0.25, 2.5, 10, 20, endpoint=False)
    np.testing.assert_allclose(np.unique(u[:, 0]), CODE[0], atol=1e-12)
    np.testing.assert_allclose(np.unique(u[:, 1]), CODE[1], atol=1e-12)


@pytest.mark.parametrize(
    "grid, endpoint, inclusive, expected",
    [(CODE, False, False, 96), (CODE, False, True, 100), (PAPER, True, False, 107),
     (PAPER, True, True, 113)],
)
def test_feasible_counts(grid, endpoint, inclusive, expected):
    M_v, M_w = len(grid[0]), len(grid[1])
    u = action_grid(0.25, 2.5, M_v, M_w, endpoint, DiffDriveLimits(inclusive=inclusive))
    assert len(u) == expected == _count_by_hand(*grid, inclusive)


def test_no_filter_keeps_the_full_grid():
    assert len(action_grid(0.25, 2.5, 11, 21, True, None)) == 231


def test_feasible_actions_respect_wheel_limits():
    u = action_grid(0.25, 2.5, 41, 81, True, DiffDriveLimits())
    wheels = np.abs(np.stack([u[:, 0] + 0.05 * u[:, 1], u[:, 0] - 0.05 * u[:, 1]], -1))
    assert np.all(wheels < 0.3)
    turning = np.abs(u[:, 1]) > 0
    assert not np.any((wheels[turning] > 1e-9) & (wheels[turning] < 0.07 - 1e-9))
