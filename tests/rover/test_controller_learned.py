"""The controller with a learnable environment model: its loss terms against an independent
assembly of the same formulas (docs/learning.md), the exploration term, and the generative
state model that follows p."""

from __future__ import annotations

import numpy as np
import pytest

from fepilot import Controller
from fepilot.core.gaussian import kl_gaussian
from fepilot.core.policy import integrated_policy
from fepilot.rover.env_model import EnvContext, LearnedLaneModel, LearnedLaneModelConfig
from fepilot.rover.params import load_preset

PARAMS = load_preset("full_lap")


def _trained_model(seed: int = 0) -> LearnedLaneModel:
    """A posterior after some transitions of a robot that turns at half the commanded rate."""
    rng = np.random.default_rng(seed)
    m = LearnedLaneModel(LearnedLaneModelConfig(dt=PARAMS.dt))
    hist = np.zeros((m.config.history, 2))
    x = np.zeros(2)
    for _ in range(120):
        u = np.array([rng.uniform(0.05, 0.25), rng.uniform(-2.0, 2.0)])
        x_next = x + np.array([0.7 * u[0] * 0.2 * np.sin(x[1]), 0.5 * u[1] * 0.2])
        x_next += rng.normal(0, [0.005, 0.02])
        m.observe(x, u, EnvContext(u_hist=hist, kappa=0.0), x_next)
        hist = np.vstack([u[None], hist[:-1]])
        x = np.clip(x_next, [-0.1, -0.6], [0.1, 0.6])
    return m


@pytest.mark.parametrize("generative_state", ["model", "environment"])
def test_loss_is_kl_full_cov_plus_cost_at_the_mean(generative_state: str) -> None:
    model = _trained_model()
    ctrl = Controller(PARAMS.replace(generative_state=generative_state),
                      environment_model=model)
    x = np.array([0.02, -0.15])
    ctx = EnvContext(u_hist=np.tile([0.2, 0.5], (model.config.history, 1)), kappa=2.4)
    pol = ctrl.policy(x, "F", context=ctx)
    mu_p, cov_p = model.predict(x, ctrl.actions, ctx, held=True)
    mu_q = mu_p if generative_state == "environment" else ctrl.generative_model.mean(
        x, ctrl.actions)
    cov_q = np.broadcast_to(PARAMS.sigma_q**2 * np.eye(2), cov_p.shape)
    kl = kl_gaussian(mu_p, cov_p, mu_q, cov_q)  # the general D-dimensional formula
    np.testing.assert_allclose(pol.kl, kl, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pol.expected_cost, ctrl.cost(mu_p), rtol=1e-12)
    want = integrated_policy(pol.log_q_u, kl + ctrl.cost(mu_p)).log_probs
    np.testing.assert_allclose(pol.log_probs, want, atol=1e-10)
    assert ctrl.act(x, "F", context=ctx) == pol.chosen


def test_exploration_term_is_minus_weight_times_information_gain() -> None:
    model = _trained_model(1)
    x = np.array([0.0, 0.1])
    ctx = EnvContext(u_hist=np.zeros((model.config.history, 2)), kappa=0.0)
    base = Controller(PARAMS.replace(generative_state="environment"), environment_model=model)
    w = 0.7
    explore = Controller(PARAMS.replace(generative_state="environment", explore=w),
                         environment_model=model)
    ig = model.info_gain(x, base.actions, ctx)
    assert np.all(ig >= 0)
    diff = explore.policy(x, "F", ctx).loss - base.policy(x, "F", ctx).loss
    np.testing.assert_allclose(diff, -w * ig, atol=1e-12)


def test_a_learned_model_rejects_langevin_and_a_wrong_period() -> None:
    with pytest.raises(ValueError, match="langevin"):
        Controller(PARAMS.replace(sampler="langevin"),
                   environment_model=LearnedLaneModel(LearnedLaneModelConfig(dt=PARAMS.dt)))
    with pytest.raises(ValueError, match="dt"):
        Controller(PARAMS, environment_model=LearnedLaneModel(LearnedLaneModelConfig(dt=0.1)))


def test_commands_are_finite_for_any_context() -> None:
    model = _trained_model(2)
    ctrl = Controller(PARAMS.replace(generative_state="environment"), environment_model=model)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = rng.uniform([-0.15, -1.0], [0.15, 1.0])
        ctx = EnvContext(u_hist=rng.uniform([0, -2.5], [0.25, 2.5], (model.config.history, 2)),
                         kappa=float(rng.choice([0.0, 2.4, -5.46, np.nan])))
        v, omega = ctrl.act(x, "L", context=ctx)
        assert np.isfinite(v) and np.isfinite(omega)
        assert (v, omega) in {tuple(a) for a in ctrl.actions.tolist()}
