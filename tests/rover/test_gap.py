"""The gap to the robot ahead: its prediction written out, its cost's shape, and what it does to
the policy (a Forward behind a slower robot attenuated, a Stop ahead respected)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot import Controller
from fepilot.rover.gap import GapCost, Obstacle, predicted_gap


def test_predicted_gap_is_the_constant_speed_obstacle() -> None:
    ob = Obstacle.of([0.5, 0.3], rate=[-0.05, 0.0], v_prev=[0.2, 0.1])
    g = predicted_gap(ob, [0.0, 0.3], np.array([0.0, 0.2]), 0.2)
    # robot 0: ahead at 0.15 m/s; robot 1: ahead at 0.1 m/s, our heading 0.3 rad
    want = [[0.5 + 0.2 * 0.15, 0.5 + 0.2 * (0.15 - 0.2)],
            [0.3 + 0.2 * 0.1, 0.3 + 0.2 * (0.1 - 0.2 * math.cos(0.3))]]
    np.testing.assert_allclose(g, want, rtol=1e-12)
    assert math.isinf(Obstacle.of(np.nan).gap[0])  # NaN: nothing ahead
    with pytest.raises(ValueError):
        Obstacle.of(-0.1)


def test_gap_cost_shape() -> None:
    c = GapCost()
    g = np.array([np.inf, 2.0, c.g_safe, 0.2, c.g_min, 0.05, 0.0])
    cost = c(g)
    assert cost[0] == 0.0
    assert cost[1] == pytest.approx(cost[2], abs=1e-3)  # beyond the safe gap: ~ nothing
    assert np.all(np.diff(cost[1:]) > 0)  # closer is always worse
    # the headway term alone at 0.2 m: gamma (1 - 0.2 / g_safe)^2
    assert c(0.2) - GapCost(gamma_gap_barrier=0.0)(0.2) < cost[3]
    assert GapCost(gamma_gap_barrier=0.0)(0.2) == pytest.approx(
        c.gamma_gap * (1 - 0.2 / c.g_safe) ** 2)
    with pytest.raises(ValueError):
        GapCost(g_min=0.5, g_safe=0.3)


def test_forward_behind_a_slower_robot_is_attenuated_and_a_stop_ahead_respected() -> None:
    ctrl = Controller.from_preset("full_lap")
    x = np.zeros((3, 2))
    prefs = ["F", "F", "F"]
    free = ctrl.act_batch(x, prefs)
    none_ahead = ctrl.act_batch(x, prefs, obstacle=Obstacle.of([np.inf] * 3, 0.0, 0.2))
    np.testing.assert_array_equal(free, none_ahead)  # nothing ahead: the paper's policy
    # ahead at 0.3 m: cruising at 0.2 m/s like us; slower (0.1 m/s); stopped (rate = -v_prev)
    u = ctrl.act_batch(x, prefs, obstacle=Obstacle.of([0.3, 0.3, 0.16], [0.0, -0.1, -0.2],
                                                      [0.2, 0.2, 0.2]))
    assert free[0, 0] == pytest.approx(0.2, abs=0.03)
    assert u[0, 0] >= u[1, 0] > u[2, 0]  # the slower the robot ahead, the slower we go
    assert u[1, 0] < free[0, 0]  # a Forward behind a slower robot is attenuated
    assert u[2, 0] * ctrl.params.dt < 0.16 - ctrl.params.gap_min + 0.02  # we keep the gap
    pol = ctrl.log_policy_batch(x, prefs, obstacle=Obstacle.of([0.3, 0.3, 0.16],
                                                               [0.0, -0.1, -0.2], 0.2))
    np.testing.assert_allclose(np.exp(pol).sum(axis=1), 1.0)
