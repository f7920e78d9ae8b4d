"""The Controller against a slow, obvious per-action reference and the paper's rules."""

import math

import numpy as np
import pytest

from fepilot import Controller
from fepilot.rover.params import RoverParams, load_preset, preset_names
from fepilot.rover.preferences import Preference


def reference_policy(ctrl: Controller, x, pref: str) -> np.ndarray:
    """pi*(u|x) by a per-action loop in plain Python, straight from the paper's formulas."""
    p = ctrl.params
    coef, b = ctrl.generative_model.coef, ctrl.generative_model.intercept
    u_ref = {"F": (p.v_ref, 0.0), "L": (0.0, p.omega_ref), "R": (0.0, -p.omega_ref)}.get(pref)
    d, phi = x
    weights = []
    for v, w in ctrl.actions:
        if abs(w) > 1e-12:
            d1 = d + v / w * (math.cos(phi) - math.cos(phi + w * p.dt))
        else:
            d1 = d + v * math.sin(phi) * p.dt
        phi1 = phi + w * p.dt
        f = [d, phi, v, w, p.dt]
        mq = [sum(coef[i][j] * f[j] for j in range(5)) + b[i] for i in range(2)]
        kl = ((d1 - mq[0]) ** 2 + (phi1 - mq[1]) ** 2) / (2 * p.sigma_p**2)
        db, pb = d1 / p.d_scale, phi1 / p.phi_scale
        c = p.gamma_d * db**2 + p.gamma_phi * pb**2 + p.gamma_c * db * pb
        c += p.gamma_barrier * (math.log1p(math.exp(p.beta * (abs(db) - p.d_th))) / p.beta) ** 2
        q = 1.0 if u_ref is None else math.exp(
            -0.5 * (((v - u_ref[0]) / p.sigma_v) ** 2 + ((w - u_ref[1]) / p.sigma_omega) ** 2))
        weights.append(q * math.exp(-(kl + c)))
    w = np.array(weights)
    return w / w.sum()


STATES = [(0.0, 0.0), (0.05, -0.3), (-0.08, 0.6), (0.1, 0.0)]


@pytest.mark.parametrize("preset", ["straight", "full_lap", "authors_code"])
@pytest.mark.parametrize("pref", ["F", "L", "R", "none"])
def test_policy_matches_per_action_reference(preset, pref):
    ctrl = Controller.from_preset(preset)
    for x in STATES:
        pol = ctrl.policy(np.array(x), pref)
        np.testing.assert_allclose(pol.probs, reference_policy(ctrl, x, pref), rtol=1e-9)
        np.testing.assert_allclose(pol.probs.sum(), 1.0, rtol=1e-12)
        i = int(np.argmax(pol.probs))
        assert ctrl.act(np.array(x), pref) == (ctrl.actions[i, 0], ctrl.actions[i, 1])


def test_free_energy_is_minus_log_Z_of_the_per_action_sum():
    ctrl = Controller.from_preset("full_lap")
    pol = ctrl.policy([0.02, 0.1], "F")
    Z = np.sum(np.exp(pol.log_q_u) * np.exp(-pol.loss))
    np.testing.assert_allclose(pol.free_energy, -np.log(Z), rtol=1e-12)


def test_batch_equals_single_state():
    ctrl = Controller.from_preset("straight")
    xs = np.array(STATES)
    prefs = ["F", "L", "R", "none"]
    batch = ctrl.policy_batch(xs, prefs)
    assert batch.shape == (4, ctrl.M)
    for i, (x, p) in enumerate(zip(xs, prefs, strict=True)):
        np.testing.assert_allclose(batch[i], ctrl.policy(x, p).probs, rtol=1e-12)
    u = ctrl.act_batch(xs, ["F", "S", "R", "L"])
    assert tuple(u[1]) == (0.0, 0.0)
    assert tuple(u[0]) == ctrl.act(xs[0], "F")


def test_stop_bypasses_the_policy_exactly():
    ctrl = Controller.from_preset("full_lap")
    for x in STATES:
        v, w = ctrl.act(np.array(x), "S")
        assert (v, w) == (0.0, 0.0) and type(v) is float
        pol = ctrl.policy(np.array(x), Preference.STOP)
        assert pol.bypassed and pol.chosen == (0.0, 0.0)


def test_none_gives_uniform_prior():
    ctrl = Controller.from_preset("full_lap")
    pol = ctrl.policy([0.0, 0.0], "none")
    np.testing.assert_allclose(np.exp(pol.log_q_u), 1.0 / ctrl.M)


def test_constant_cost_shift_leaves_policy_unchanged():
    ctrl = Controller.from_preset("full_lap")
    shifted = Controller(ctrl.params, action_cost=lambda u: np.full(len(u), 5.0))
    a, b = ctrl.policy([0.03, 0.2], "L"), shifted.policy([0.03, 0.2], "L")
    np.testing.assert_allclose(a.probs, b.probs, rtol=1e-12)
    np.testing.assert_allclose(b.free_energy - a.free_energy, 5.0, rtol=1e-12)


def test_gauss_hermite_expectation_matches_monte_carlo():
    ctrl = Controller.from_preset("full_lap", expectation="gauss-hermite", gh_order=12)
    x = np.array([0.06, 0.2])
    pol = ctrl.policy(x, "F")
    rng = np.random.default_rng(0)
    i = int(np.argmax(pol.probs))
    samples = pol.mu_p[i] + ctrl.params.sigma_p * rng.standard_normal((400_000, 2))
    values = ctrl.cost(samples)
    se = values.std() / np.sqrt(len(values))
    assert abs(pol.expected_cost[i] - values.mean()) < 5 * se
    at_mean = Controller.from_preset("full_lap").policy(x, "F")
    assert not np.allclose(pol.expected_cost, at_mean.expected_cost)


def test_random_sampler_is_seeded():
    ctrl = Controller.from_preset("full_lap", sampler="random")
    a = [ctrl.act([0.0, 0.1], "F", rng=np.random.default_rng(3)) for _ in range(5)]
    b = [ctrl.act([0.0, 0.1], "F", rng=np.random.default_rng(3)) for _ in range(5)]
    assert a == b
    draws = {ctrl.act([0.0, 0.1], "F", rng=np.random.default_rng(s)) for s in range(30)}
    assert len(draws) > 1


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [0.0, -np.inf]])
def test_non_finite_state_raises(bad):
    ctrl = Controller.from_preset("full_lap")
    with pytest.raises(ValueError, match="finite"):
        ctrl.act(np.array(bad), "F")
    with pytest.raises(ValueError, match="finite"):
        ctrl.policy_batch(np.array([bad]), "F")


def test_bad_shapes_and_preferences_raise():
    ctrl = Controller.from_preset("full_lap")
    with pytest.raises(ValueError, match="shape"):
        ctrl.act(np.zeros(3), "F")
    with pytest.raises(ValueError, match="shape"):
        ctrl.policy_batch(np.zeros((3, 3)), "F")
    with pytest.raises(ValueError, match="preferences for"):
        ctrl.policy_batch(np.zeros((3, 2)), ["F", "L"])
    with pytest.raises(ValueError, match="unknown preference"):
        ctrl.act(np.zeros(2), "X")


def test_overflowing_states_raise_instead_of_acting():
    ctrl = Controller.from_preset("full_lap")
    with np.errstate(over="ignore", invalid="ignore"):
        with pytest.raises(ValueError, match="overflow"):
            ctrl.act(np.array([1e300, 0.0]), "F")
        with pytest.raises(ValueError, match="overflow"):
            ctrl.act_batch(np.array([[1e300, 0.0]]), "F")
        with pytest.raises(ValueError):
            ctrl.policy(np.array([1e300, 0.0]), "F")


def test_extreme_states_never_give_nan():
    ctrl = Controller.from_preset("full_lap")
    for x in [(5.0, 3.0), (-50.0, -20.0), (1e3, 0.0)]:
        v, w = ctrl.act(np.array(x), "F")
        assert math.isfinite(v) and math.isfinite(w)
        assert np.all(np.isfinite(ctrl.policy(np.array(x), "L").log_probs))


def test_presets_hold_the_published_table():
    names = preset_names()
    assert {"straight", "full_lap", "authors_code"} <= set(names)
    s, f = load_preset("straight"), load_preset("full_lap")
    assert (s.sigma_v, s.sigma_omega, f.sigma_v, f.sigma_omega) == (0.1, 1.5, 0.2, 2.0)
    for p in (s, f):
        assert (p.v_max, p.omega_max, p.v_ref, p.omega_ref, p.M_v, p.M_omega) == (
            0.25, 2.5, 0.2, 2.0, 11, 21)
        assert (p.d_scale, p.phi_scale, p.gamma_d, p.gamma_phi, p.gamma_c) == (
            0.105, 0.4, 7.0, 2.0, 2.5)
        assert (p.gamma_barrier, p.beta, p.d_th) == (20.0, 10.0, 0.8)
        assert (p.sigma_p, p.sigma_q) == (0.1, 0.1)
    assert Controller.from_preset("authors_code").M == 96
    assert Controller.from_preset("full_lap").M == 107


def test_overrides_and_clear_errors(tmp_path):
    c = Controller.from_preset("full_lap", sigma_v=0.5, M_v=5)
    assert c.params.sigma_v == 0.5 and c.params.M_v == 5
    with pytest.raises(ValueError, match=r"'sigmav'.*did you mean 'sigma_v'"):
        Controller.from_preset("full_lap", sigmav=0.5)
    with pytest.raises(ValueError, match="'sigma_v' must be positive"):
        Controller.from_preset("full_lap", sigma_v=-1.0)
    with pytest.raises(ValueError, match="'M_v' must be of type int"):
        Controller.from_preset("full_lap", M_v=2.5)
    with pytest.raises(ValueError, match="'expectation'"):
        Controller.from_preset("full_lap", expectation="mode")
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        Controller.from_preset("nope")
    with pytest.raises(ValueError, match="'pooling'"):
        Controller.from_preset("full_lap", pooling="median")
    with pytest.raises(ValueError, match="'trust'"):
        Controller.from_preset("full_lap", trust="blind")
    with pytest.raises(ValueError, match="trust_sigma_omega_min"):
        Controller.from_preset("full_lap", trust_sigma_omega_min=20.0)
    with pytest.raises(ValueError, match="trust_weight_min"):
        Controller.from_preset("full_lap", trust_weight_min=0.7)
    with pytest.raises(ValueError, match="preview"):
        Controller.from_preset("full_lap", preview=True, sampler="langevin")
    bad = tmp_path / "bad.toml"
    bad.write_text("sigma_v = 0.1\nwat = 3\n")
    with pytest.raises(ValueError, match="unknown parameter 'wat'"):
        Controller.from_preset(str(bad))


def test_params_round_trip_through_toml():
    p = load_preset("straight").replace(model="/tmp/x.npz", sampler="random")
    assert RoverParams.from_toml(p.to_toml()) == p


def test_quadratic_fast_path_equals_direct_evaluation():
    """The quadratic-form path (quadratic.py) against the direct loss terms, far states too."""
    from fepilot.rover.quadratic import QuadraticLoss, state_features

    for preset, overrides in [("full_lap", {}), ("straight", {"sigma_q": 0.2})]:
        ctrl = Controller.from_preset(preset, **overrides)
        p = ctrl.params
        ql = QuadraticLoss(ctrl.actions, p.dt, ctrl.generative_model, ctrl.cost, p.sigma_p,
                           p.sigma_q)
        rng = np.random.default_rng(0)
        xs = np.concatenate([np.column_stack([rng.uniform(-0.3, 0.3, 50),
                                              rng.uniform(-3.0, 3.0, 50)]),
                             [[5.0, 1.0], [-20.0, -2.0]]])
        _, _, terms = ctrl._loss_terms(xs)
        np.testing.assert_allclose(ql.loss(state_features(xs)), terms.loss, rtol=1e-9, atol=1e-12)


def test_progress_reward_is_the_documented_action_cost():
    prog = Controller.from_preset("full_lap_progress")
    assert prog.params.gamma_progress == 1.0
    v = prog.actions[:, 0]
    np.testing.assert_allclose(prog.action_cost_values, -np.minimum(v, 0.2) / 0.2, rtol=1e-12)
    plain = Controller(prog.params.replace(gamma_progress=0.0),
                       action_cost=lambda u: -np.minimum(u[:, 0], 0.2) / 0.2)
    x = np.array([0.01, -0.05])
    np.testing.assert_allclose(prog.policy(x, "R").probs, plain.policy(x, "R").probs, rtol=1e-12)
    # Without it the rejected Right stands still; with it the robot drives on at v_ref.
    assert Controller.from_preset("full_lap").act(np.zeros(2), "R") == (0.0, 0.0)
    assert prog.act(np.zeros(2), "R")[0] == 0.2
    assert prog.act(np.zeros(2), "F") == (0.2, 0.0)


def test_sample_on_the_grid_follows_the_policy():
    ctrl = Controller.from_preset("full_lap")
    x = np.array([0.03, -0.2])
    probs = ctrl.policy(x, "L").probs
    draws = ctrl.sample(x, "L", 100_000, rng=np.random.default_rng(0))
    assert draws.shape == (100_000, 2)
    # Map each draw back to its grid index and compare frequencies with pi*.
    idx = {tuple(a): i for i, a in enumerate(ctrl.actions)}
    freq = np.bincount([idx[tuple(d)] for d in draws], minlength=ctrl.M) / len(draws)
    assert 0.5 * np.abs(freq - probs).sum() < 0.02
    assert np.all(ctrl.sample(x, "S", 7) == 0.0)
    with pytest.raises(ValueError, match="sampler"):
        ctrl.sample(x, "F", 3, sampler="gibbs")
    with pytest.raises(ValueError, match="positive integer"):
        ctrl.sample(x, "F", 0)


def test_langevin_sampler_in_act_and_sample():
    ctrl = Controller.from_preset("full_lap", sampler="langevin")
    x = np.array([0.0, 0.0])
    u = ctrl.sample(x, "F", 1000, sampler="langevin", rng=np.random.default_rng(1))
    p = ctrl.params
    assert u.shape == (1000, 2)
    assert np.all((u[:, 0] >= 0) & (u[:, 0] <= p.v_max) & (np.abs(u[:, 1]) <= p.omega_max))
    again = ctrl.sample(x, "F", 1000, sampler="langevin", rng=np.random.default_rng(1))
    np.testing.assert_array_equal(u, again)
    # The mode of the continuous pi* under Forward at the lane centre is near u_ref = (0.2, 0).
    v, w = ctrl.act(x, "F", rng=np.random.default_rng(2))
    assert abs(v - 0.2) < 0.04 and abs(w) < 0.4
    assert ctrl.act(x, "S") == (0.0, 0.0)
    batch = ctrl.act_batch(np.zeros((3, 2)), ["F", "S", "L"], rng=np.random.default_rng(3))
    assert batch.shape == (3, 2) and tuple(batch[1]) == (0.0, 0.0)
    with pytest.raises(ValueError, match="langevin_pick"):
        Controller.from_preset("full_lap", langevin_pick="median")
