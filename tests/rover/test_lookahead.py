"""The rover's look-ahead: its cost-to-go against an independent computation (the one-step
policy's free energy on the grid, interpolated by scipy), its cache, and its limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from fepilot import Controller
from fepilot.rover.env_model import LearnedLaneModel, LearnedLaneModelConfig
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.lookahead import D_MAX, PHI_MAX
from fepilot.rover.preferences import Preference


@pytest.mark.parametrize("pref", ["F", "L"])
def test_two_step_loss_adds_the_interpolated_one_step_free_energy(pref: str) -> None:
    n = 11
    one = Controller.from_preset("full_lap")
    two = Controller.from_preset("full_lap", horizon=2, horizon_grid=n)
    d, phi = np.linspace(-D_MAX, D_MAX, n), np.linspace(-PHI_MAX, PHI_MAX, n)
    # V_1 = -log Z of the one-step problem (Lemma 1 iii), from the H = 1 policy at each node
    V1 = np.array([[one.policy([a, b], pref).free_energy for b in phi] for a in d])
    interp = RegularGridInterpolator((d, phi), V1, method="linear")
    rng = np.random.default_rng(0)
    for x in rng.uniform([-0.08, -0.5], [0.08, 0.5], (5, 2)):
        nxt = unicycle_lane_step(x, one.actions, one.params.dt)  # (M, 2)
        nxt = np.clip(nxt, [d[0], phi[0]], [d[-1], phi[-1]])
        want = one.policy(x, pref).loss + interp(nxt)
        np.testing.assert_allclose(two.policy(x, pref).loss, want, rtol=1e-9, atol=1e-9)


def test_values_are_computed_once_per_preference() -> None:
    ctrl = Controller.from_preset("full_lap", horizon=3, horizon_grid=9)
    la = ctrl._lookahead
    assert la is not None
    first = la.values(Preference.FORWARD)
    assert la.values(Preference.FORWARD) is first
    assert la.values(Preference.LEFT) is not first


def test_horizon_needs_the_fixed_model() -> None:
    with pytest.raises(ValueError, match="horizon"):
        Controller(Controller.from_preset("full_lap").params.replace(horizon=3),
                   environment_model=LearnedLaneModel(LearnedLaneModelConfig(dt=0.2)))
