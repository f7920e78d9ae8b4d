"""The rover's CBF constraint: every action the policy may take satisfies it (checked with the
unicycle computed independently), the chance version against Monte Carlo, and forward
invariance in closed loop against an operator who pushes the rover off the road."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot import Controller
from fepilot.experiments.runner import Testbed, run_experiment
from fepilot.human.scripted import Schedule
from fepilot.rover.preferences import Preference

# weak task weights and a trusted operator: the cost alone would not keep the rover on the lane
WEAK = {"gamma_barrier": 2.0, "sigma_omega": 0.5, "gamma_d": 0.5, "gamma_phi": 0.2,
        "gamma_c": 0.0}


def _next_d(x: np.ndarray, actions: np.ndarray, dt: float) -> np.ndarray:
    """d' of the exact unicycle, written out (not the package's function)."""
    d, phi = x
    out = []
    for v, w in actions:
        out.append(d + v * dt * math.sin(phi) if abs(w) < 1e-12 else
                   d + v / w * (math.cos(phi) - math.cos(phi + w * dt)))
    return np.array(out)


@pytest.mark.parametrize("x", [(0.0, 0.0), (0.08, 0.4), (-0.09, -0.6), (0.1, 0.1)])
def test_every_action_with_mass_satisfies_the_cbf(x: tuple[float, float]) -> None:
    ctrl = Controller.from_preset("full_lap", safety="cbf", cbf_alpha=0.3)
    p = ctrl.params
    pol = ctrl.policy(np.array(x), "L")
    h = lambda d: 1 - (d / p.cbf_d_max) ** 2  # noqa: E731
    ok = h(_next_d(np.array(x), ctrl.actions, p.dt)) >= (1 - p.cbf_alpha) * h(x[0])
    assert not pol.cbf_fallback
    np.testing.assert_array_equal(pol.probs > 0, ok)
    assert ok[pol.index]


def test_chance_constraint_holds_under_monte_carlo() -> None:
    ctrl = Controller.from_preset("full_lap", safety="cbf", cbf_epsilon=0.1)
    p = ctrl.params
    x = np.array([0.07, 0.3])
    pol = ctrl.policy(x, "L")
    rng = np.random.default_rng(2)
    d_next = _next_d(x, ctrl.actions, p.dt)[:, None] + p.cbf_sigma_d * rng.standard_normal(
        (ctrl.M, 100_000))
    c = (1 - p.cbf_alpha) * (1 - (x[0] / p.cbf_d_max) ** 2)
    prob = np.mean(1 - (d_next / p.cbf_d_max) ** 2 >= c, axis=1)
    allowed = pol.probs > 0
    if pol.cbf_fallback:  # none satisfies it: the kept one is the most probable to
        assert allowed.sum() == 1 and prob[allowed][0] >= prob.max() - 0.01
    else:
        assert np.all(prob[allowed] >= 0.9 - 0.01) and np.all(prob[~allowed] < 0.9 + 0.01)


def test_the_constraint_keeps_the_rover_on_the_lane_against_a_pushing_operator() -> None:
    times, prefs = [], []
    for k in range(10):  # turn left, drive on, again and again
        times += [4.0 * k, 4.0 * k + 0.6]
        prefs += [Preference.LEFT, Preference.FORWARD]
    push = Schedule(tuple(times), tuple(prefs), name="push-left")
    lane = {}
    for safety, eps in (("soft", 0.0), ("cbf", 0.1), ("both", 0.1)):
        ctrl = Controller.from_preset("straight", safety=safety, cbf_epsilon=eps, **WEAK)
        r = run_experiment(ctrl, push, kind="straight", duration=40.0, seed=0,
                           testbed=Testbed())
        lane[safety] = float(np.mean(np.abs(r.path_d) <= r.track.lane_width / 2))
    assert lane["soft"] < 0.5  # the weakened soft barrier gives way
    assert lane["cbf"] == 1.0 and lane["both"] == 1.0
