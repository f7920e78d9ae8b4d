"""The rover's continuous-action potential, its gradient, its exact density and Langevin samples."""

from __future__ import annotations

import numpy as np
import pytest

from fepilot import Controller
from fepilot.core.langevin import LangevinConfig
from fepilot.rover.continuous import (
    RoverPotential,
    lane_cost_and_gradient,
    lane_cost_gradient,
    langevin_act_batch,
    langevin_actions,
    langevin_config,
    langevin_run,
    pick_action,
)
from fepilot.rover.kinematics import unicycle_lane_step

STATES = [(0.03, -0.2), (0.09, 0.3), (-0.05, 0.1), (0.0, 0.0), (-0.1, -0.5)]


@pytest.fixture(scope="module")
def lap() -> Controller:
    return Controller.from_preset("full_lap")


def random_actions(pot: RoverPotential, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return pot.lower + (pot.upper - pot.lower) * rng.random((n, 2))


# --- Phi agrees with the controller's own grid policy ----------------------------------------
@pytest.mark.parametrize("expectation", ["mean", "gauss-hermite"])
@pytest.mark.parametrize("pref", ["F", "L", "R", "none", "S"])
def test_phi_on_the_grid_is_the_controllers_log_policy(expectation: str, pref: str) -> None:
    """exp(-Phi) renormalized over the unfiltered grid is the controller's pi* on that grid."""
    ctrl = Controller.from_preset("full_lap", feasibility_filter=False, expectation=expectation)
    for x in STATES:
        pot = RoverPotential.from_controller(ctrl, np.array(x), pref)
        logits = -pot(ctrl.actions)
        log_pi = logits - np.log(np.sum(np.exp(logits - logits.max()))) - logits.max()
        np.testing.assert_allclose(log_pi, ctrl.policy(x, pref).log_probs, atol=1e-10)


def test_batched_states_and_mixed_preferences_equal_single_ones(lap: Controller) -> None:
    xs = np.array(STATES)
    prefs = ["F", "L", "none", "R", "S"]
    batch = RoverPotential.from_controller(lap, xs, prefs)
    u = np.stack([random_actions(batch, 30, seed=i) for i in range(len(xs))])  # (S, C, 2)
    f, g = batch.phi_and_grad(u)
    for i, (x, p) in enumerate(zip(STATES, prefs, strict=True)):
        f1, g1 = RoverPotential.from_controller(lap, np.array(x), p).phi_and_grad(u[i])
        np.testing.assert_allclose(f[i], f1, rtol=1e-13)
        np.testing.assert_allclose(g[i], g1, rtol=1e-13)


def test_mu_p_is_the_kinematics_module_and_its_jacobian_is_right(lap: Controller) -> None:
    pot = RoverPotential.from_controller(lap, np.array([0.04, 0.3]), "F")
    u = random_actions(pot, 40)
    u[:5, 1] = [0.0, 1e-9, -1e-4, 3e-3, -0.04]  # through the sinc series near omega = 0
    mu, J = pot.mu_p(u)
    np.testing.assert_allclose(mu, unicycle_lane_step(np.array([0.04, 0.3]), u, lap.params.dt),
                               atol=1e-15)
    eps = 1e-6
    for k in range(2):
        e = np.eye(2)[k] * eps
        fd = (pot.mu_p(u + e)[0] - pot.mu_p(u - e)[0]) / (2 * eps)
        np.testing.assert_allclose(J[..., :, k], fd, atol=1e-9)


@pytest.mark.parametrize("expectation", ["mean", "gauss-hermite"])
def test_gradient_matches_finite_differences(expectation: str) -> None:
    ctrl = Controller.from_preset("full_lap", expectation=expectation)
    for i, x in enumerate(STATES):
        for j, pref in enumerate(("F", "L", "none")):
            pot = RoverPotential.from_controller(ctrl, np.array(x), pref)
            u = random_actions(pot, 25, seed=10 * i + j)
            u[0, 1] = 0.0
            g = pot.grad(u)
            eps = np.array([1e-7, 1e-6])
            fd = np.stack([(pot(u + eps[k] * np.eye(2)[k]) - pot(u - eps[k] * np.eye(2)[k]))
                           / (2 * eps[k]) for k in range(2)], axis=-1)
            np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-5)


def test_lane_cost_gradient_in_the_barrier_region(lap: Controller) -> None:
    x = np.array([[0.095, 0.1], [-0.12, -0.3], [0.01, 0.02]])  # |d_bar| above and below d_th
    eps = 1e-7
    fd = np.stack([(lap.cost(x + eps * np.eye(2)[k]) - lap.cost(x - eps * np.eye(2)[k]))
                   / (2 * eps) for k in range(2)], axis=-1)
    np.testing.assert_allclose(lane_cost_gradient(lap.cost, x), fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lane_cost_and_gradient(lap.cost, x)[0], lap.cost(x), rtol=1e-14)


# --- the exact density -----------------------------------------------------------------------
def test_exact_density_is_normalized_and_converged(lap: Controller) -> None:
    pot = RoverPotential.from_controller(lap, np.array([0.03, -0.2]), "L")
    assert float(pot.log_normalizer(200)) == pytest.approx(float(pot.log_normalizer(400)),
                                                           abs=1e-5)
    P8, P16 = pot.bin_probabilities(20, 20, sub=8), pot.bin_probabilities(20, 20, sub=16)
    assert P8.sum() == pytest.approx(1.0, abs=1e-12)
    assert 0.5 * np.abs(P8 - P16).sum() < 1e-4
    # the density integrates to one over the box (independent midpoint rule on 300^2 points)
    n = 300
    fv = (np.arange(n) + 0.5) / n * lap.params.v_max
    fw = -lap.params.omega_max + (np.arange(n) + 0.5) / n * 2 * lap.params.omega_max
    V, W = np.meshgrid(fv, fw, indexing="ij")
    dens = np.exp(pot.log_density(np.stack([V.ravel(), W.ravel()], axis=-1)))
    area = lap.params.v_max * 2 * lap.params.omega_max
    assert dens.sum() * area / n**2 == pytest.approx(1.0, abs=1e-4)


# --- validation of the samplers against the exact density ------------------------------------
MALA_CASES = [
    ("full_lap", (0.03, -0.2), "F"),
    ("full_lap", (0.09, 0.3), "L"),  # |d_bar| > d_th: the barrier is active
    ("full_lap", (-0.05, 0.1), "none"),
    ("straight", (-0.02, 0.25), "R"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("preset", "x", "pref"), MALA_CASES)
def test_mala_samples_match_the_exact_density(preset: str, x: tuple[float, float],
                                              pref: str) -> None:
    """4e5 MALA samples on 20 x 20 bins of the box against pi* integrated on the same bins.

    The total-variation distance of 4e5 independent draws from the exact bins is itself
    about 0.011 (multinomial noise), which is where MALA lands.
    """
    ctrl = Controller.from_preset(preset)
    pot = RoverPotential.from_controller(ctrl, np.array(x), pref)
    cfg = LangevinConfig(step=0.05, steps=30, burn_in=10, thin=3, chains=40_000)
    res = langevin_run(ctrl, np.array(x), pref, np.random.default_rng(0), cfg)
    samples = res.flat()
    assert samples.shape == (400_000, 2)
    tv = 0.5 * np.abs(pot.histogram(samples, 20, 20) - pot.bin_probabilities(20, 20)).sum()
    assert tv <= 0.02
    assert 0.4 < res.acceptance_rate < 0.95


@pytest.mark.slow
def test_ula_bias_shrinks_with_the_step_and_mala_removes_it(lap: Controller) -> None:
    x, pref = np.array([0.03, -0.2]), "F"
    pot = RoverPotential.from_controller(lap, x, pref)
    P = pot.bin_probabilities(20, 20)

    def tv(method: str, step: float) -> float:
        # start (almost) at the target: a 100 x 100 piecewise-constant draw, then let the
        # chains relax to the sampler's own stationary law
        cfg = LangevinConfig(method=method, step=step, steps=20, burn_in=40, thin=4,
                             chains=20_000, init_cells=100)
        res = langevin_run(lap, x, pref, np.random.default_rng(4), cfg)
        return float(0.5 * np.abs(pot.histogram(res.flat(), 20, 20) - P).sum())

    ula = [tv("ula", h) for h in (0.04, 0.02, 0.01)]
    mala = tv("mala", 0.04)
    assert ula[0] > ula[1] > ula[2]
    assert ula[0] > 2.0 * mala and mala < 0.025


# --- the action API --------------------------------------------------------------------------
def test_langevin_actions_shape_box_seed_and_stop(lap: Controller) -> None:
    x = np.array([0.02, -0.1])
    a = langevin_actions(lap, x, "F", 1000, np.random.default_rng(3))
    b = langevin_actions(lap, x, "F", 1000, np.random.default_rng(3))
    assert a.shape == (1000, 2) and np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)
    p = lap.params
    assert np.all((a[:, 0] >= 0) & (a[:, 0] <= p.v_max) & (np.abs(a[:, 1]) <= p.omega_max))
    odd = langevin_actions(lap, x, "L", 7, np.random.default_rng(3),
                           LangevinConfig(steps=6, thin=2))
    assert odd.shape == (7, 2)
    np.testing.assert_array_equal(langevin_actions(lap, x, "S", 5, np.random.default_rng(0)),
                                  np.zeros((5, 2)))
    with pytest.raises(ValueError, match="n must be"):
        langevin_actions(lap, x, "F", 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="finite"):
        langevin_actions(lap, np.array([np.nan, 0.0]), "F", 3, np.random.default_rng(0))
    with pytest.raises(ValueError):
        langevin_actions(lap, x, "sideways", 3, np.random.default_rng(0))


def test_mode_pick_approaches_the_continuous_argmax(lap: Controller) -> None:
    """The best of 2000 samples is within a small Phi gap of the minimum over a fine grid."""
    for x, pref in [((0.03, -0.2), "F"), ((0.09, 0.3), "L"), ((-0.05, 0.1), "none")]:
        pot = RoverPotential.from_controller(lap, np.array(x), pref)
        n = 400
        fv = (np.arange(n) + 0.5) / n * lap.params.v_max
        fw = -lap.params.omega_max + (np.arange(n) + 0.5) / n * 2 * lap.params.omega_max
        V, W = np.meshgrid(fv, fw, indexing="ij")
        phi_min = float(pot(np.stack([V.ravel(), W.ravel()], axis=-1)).min())
        res = langevin_run(lap, np.array(x), pref, np.random.default_rng(1),
                           LangevinConfig(chains=2000))
        v, w = pick_action(res, "mode")
        assert float(pot(np.array([[v, w]]))[0]) - phi_min < 0.05
        v1, w1 = pick_action(res, "sample")
        assert np.isfinite(v1) and np.isfinite(w1)
    with pytest.raises(ValueError, match="pick rule"):
        pick_action(res, "median")


def test_custom_action_cost_is_refused_and_the_progress_cost_is_included() -> None:
    ctrl = Controller(Controller.from_preset("full_lap").params,
                      action_cost=lambda u: 0.1 * u[:, 0])
    with pytest.raises(ValueError, match="action cost"):
        RoverPotential.from_controller(ctrl, np.zeros(2), "F")
    prog = Controller.from_preset("full_lap", gamma_progress=1.0, feasibility_filter=False)
    for x in STATES[:3]:
        pot = RoverPotential.from_controller(prog, np.array(x), "L")
        logits = -pot(prog.actions)
        log_pi = logits - np.log(np.sum(np.exp(logits)))
        np.testing.assert_allclose(log_pi, prog.policy(x, "L").log_probs, atol=1e-10)
        u = random_actions(pot, 30)
        u = u[np.abs(u[:, 0] - prog.params.v_ref) > 1e-3]  # away from the kink at v_ref
        eps = 1e-7
        fd = np.stack([(pot(u + eps * np.eye(2)[k]) - pot(u - eps * np.eye(2)[k])) / (2 * eps)
                       for k in range(2)], axis=-1)
        np.testing.assert_allclose(pot.grad(u), fd, rtol=1e-6, atol=1e-5)


def test_batch_of_states_in_one_run(lap: Controller) -> None:
    xs = np.array(STATES)
    prefs = ["F", "L", "S", "none", "R"]
    u = langevin_act_batch(lap, xs, prefs, np.random.default_rng(2),
                           LangevinConfig(chains=500, steps=5, thin=5))
    assert u.shape == (5, 2) and np.all(np.isfinite(u))
    np.testing.assert_array_equal(u[2], [0.0, 0.0])
    n = 200
    fv = (np.arange(n) + 0.5) / n * lap.params.v_max
    fw = -lap.params.omega_max + (np.arange(n) + 0.5) / n * 2 * lap.params.omega_max
    V, W = np.meshgrid(fv, fw, indexing="ij")
    fine = np.stack([V.ravel(), W.ravel()], axis=-1)
    for i in (0, 1, 3, 4):
        pot = RoverPotential.from_controller(lap, xs[i], prefs[i])
        assert float(pot(u[i][None, :])[0]) - float(pot(fine).min()) < 0.1
    one = langevin_act_batch(lap, xs, "F", np.random.default_rng(2), pick="sample")
    assert one.shape == (5, 2)


def test_config_from_params_keeps_one_state_per_chain(lap: Controller) -> None:
    cfg = langevin_config(lap)
    assert cfg.kept == 1 and cfg.method == "mala"
