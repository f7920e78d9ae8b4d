"""The joint filter of the latent lane pose and the gains: its step against the unicycle and a
fine integration of the lane-frame ODE, its Jacobian against finite differences, its
predictive against Monte Carlo and the information form, and closed-loop identification of a
simulated robot seen through a noisy pose, where the regression of measured increments is
biased."""

import math

import numpy as np
import pytest

from fepilot.rover.actuation import actuation_taps
from fepilot.rover.env_filter import PARAMETERS, FilteredLaneModel, lane_step
from fepilot.rover.env_model import (
    EnvContext,
    LearnedLaneModel,
    LearnedLaneModelConfig,
    load_environment_model,
    make_environment_model,
)
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.model import write_npz_deterministic

DT = 0.2
TRUTH = np.array([0.7, 0.45, 0.7, -0.7])  # speed gain, turn gain, trim rate, curvature coupling
TOL = np.array([0.1, 0.1, 0.2, 0.2])


def _ode_step(x, u, kappa, theta, n=400):
    """The lane-frame unicycle d' = g_v v sin phi, phi' = g_w w + t v + c kappa v cos phi /
    (1 - kappa d) by midpoint integration over one period."""
    d, phi = x
    g_v, g_w, t, c = theta
    h = DT / n

    def rate(d, phi):
        return (g_v * u[0] * math.sin(phi),
                g_w * u[1] + t * u[0] + c * kappa * u[0] * math.cos(phi) / (1 - kappa * d))

    for _ in range(n):
        k1 = rate(d, phi)
        k2 = rate(d + 0.5 * h * k1[0], phi + 0.5 * h * k1[1])
        d, phi = d + h * k2[0], phi + h * k2[1]
    return np.array([d, phi])


def test_lane_step_is_the_unicycle_at_the_nominal_gains():
    rng = np.random.default_rng(0)
    x = rng.uniform([-0.1, -0.5], [0.1, 0.5], size=(6, 2))
    u = rng.uniform([0.0, -3.0], [0.3, 3.0], size=(5, 2))
    ours, _ = lane_step(x[:, None], u[None], 0.0, np.array([1.0, 1.0, 0.0, 0.0]), DT)
    np.testing.assert_allclose(ours, unicycle_lane_step(x, u, DT), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kappa", [0.0, 2.5, -3.3])
def test_lane_step_against_the_lane_frame_ode(kappa):
    rng = np.random.default_rng(1)
    for _ in range(8):
        x = rng.uniform([-0.08, -0.4], [0.08, 0.4])
        u = rng.uniform([0.05, -2.5], [0.3, 2.5])
        theta = TRUTH + rng.normal(size=4) * [0.1, 0.1, 0.2, 0.1]
        ours, _ = lane_step(x, u, kappa, theta, DT)
        # the curvature term is taken at the period's initial phi and d: first order in how
        # they change within the period (at most 0.4 rad of heading here)
        np.testing.assert_allclose(ours, _ode_step(x, u, kappa, theta), atol=5e-3)


def test_lane_step_jacobian_against_finite_differences():
    rng = np.random.default_rng(2)
    x = rng.uniform([-0.08, -0.4], [0.08, 0.4], size=(10, 2))
    u = rng.uniform([0.05, -2.5], [0.3, 2.5], size=(10, 2))
    u[0, 1] = 0.0  # the series branch of sinc near Delta phi = 0
    theta = TRUTH + rng.normal(size=(10, 4)) * 0.1
    for kappa in (0.0, 3.0):
        _, J = lane_step(x, u, kappa, theta, DT)
        xi = np.concatenate([x, theta], axis=1)
        num = np.empty_like(J)
        for j in range(6):
            e = np.zeros(6)
            e[j] = 1e-6
            hi, _ = lane_step((xi + e)[:, :2], u, kappa, (xi + e)[:, 2:], DT)
            lo, _ = lane_step((xi - e)[:, :2], u, kappa, (xi - e)[:, 2:], DT)
            num[..., j] = (hi - lo) / 2e-6
        np.testing.assert_allclose(J, num, rtol=1e-6, atol=1e-9)


def _one_model(**kw):
    return FilteredLaneModel(LearnedLaneModelConfig(delays=(0.0,), lags=(0.0,), **kw))


def test_predictive_against_monte_carlo_and_the_information_form():
    m = _one_model()
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4)) * 0.05
    P = A @ A.T + np.diag([0.01, 0.01, 0.02, 0.02])
    cov = np.zeros((m.bank.cov.shape[0], 6, 6))
    cov[:, :2, :2] = np.eye(2) * 1e-4
    cov[:, 2:, 2:] = P
    mean = np.tile([0.0, 0.0, *TRUTH], (cov.shape[0], 1))
    m.bank = type(m.bank)(mean, cov, 2)
    x, u = np.array([0.02, 0.1]), np.array([[0.2, 1.0], [0.25, -2.0]])
    ctx = EnvContext(kappa=2.0)
    mu, C = m.predict(x, u, ctx, held=True)
    Q, R = m.noise_cov()
    thetas = rng.multivariate_normal(TRUTH, P, size=200_000)
    for a in range(2):
        nxt, _ = lane_step(x, u[a], 2.0, thetas, DT)
        nxt = nxt + rng.normal(size=nxt.shape) * np.sqrt(Q)
        np.testing.assert_allclose(mu[a], nxt.mean(axis=0), atol=3e-4)
        mc = np.cov(nxt.T)  # linearized in theta: 5 % of the scale sqrt(C_dd C_phiphi)
        np.testing.assert_allclose(C[a], mc, rtol=0.05, atol=0.05 * math.sqrt(mc[0, 0] * mc[1, 1]))
    # I(theta; z') = 1/2 log det P - 1/2 log det P_post, P_post^-1 = P^-1 + J^T (Q+R)^-1 J
    ig = m.info_gain(x, u, ctx)
    _, J = lane_step(x, u, 2.0, TRUTH, DT)
    for a in range(2):
        Jt = J[a, :, 2:]
        post = np.linalg.inv(np.linalg.inv(P) + Jt.T @ np.diag(1 / (Q + R)) @ Jt)
        expected = 0.5 * (np.linalg.slogdet(P)[1] - np.linalg.slogdet(post)[1])
        assert ig[a] == pytest.approx(expected, rel=1e-9)


def _closed_loop(model, seed, steps=700, delay_taps=None, theta_at=lambda k: TRUTH):
    """A robot of gains TRUTH on alternating straights and curves, seen through a noisy pose
    (0.01 m, 0.05 rad), steered by a feedback on that pose plus a slow excitation."""
    rng = np.random.default_rng(seed)
    x = np.array([0.0, 0.0])
    z = x + rng.normal(size=2) * [0.01, 0.05]
    hist = np.zeros((8, 2))
    for k in range(steps):
        kappa = 2.0 if (k // 40) % 2 else 0.0
        v = 0.2 + 0.05 * math.sin(0.07 * k)
        omega = (-4.0 * z[1] - 30.0 * z[0] + kappa * v / 0.45 * 0.7
                 + 0.8 * math.sin(0.31 * k) + 0.4 * rng.normal())
        u = np.array([v, omega])
        u_bar = u if delay_taps is None else delay_taps @ np.vstack([u, hist])
        x = _ode_step(x, u_bar, kappa, theta_at(k), n=20) + rng.normal(size=2) * [1e-4, 0.01]
        z_next = x + rng.normal(size=2) * [0.01, 0.05]
        model.observe(z, u, EnvContext(u_hist=hist.copy(), kappa=kappa), z_next)
        hist = np.vstack([u, hist[:-1]])
        z = z_next
    return np.array([model.gains()[n] for n in PARAMETERS])


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_identification_where_the_regression_is_biased(seed):
    cfg = LearnedLaneModelConfig(delays=(0.0,), lags=(0.0,))
    joint = _closed_loop(FilteredLaneModel(cfg), seed)
    assert np.all(np.abs(joint - TRUTH) < 0.5 * TOL), joint
    regression = _closed_loop(LearnedLaneModel(cfg), seed)
    # the command reacts to the pose's noise within its own period: the regression of the
    # measured increments overestimates the speed and turn gains (docs/learning.md)
    assert np.all(regression[:2] - TRUTH[:2] > 0.5 * TOL[:2]), regression


def test_forgetting_tracks_a_robot_that_changes():
    """The turn gain drops from 0.45 to 0.3 halfway (a motor wearing out): with forget = 0.97
    the filter follows it; exact Bayes (forget = 1) averages the two halves."""
    changed = TRUTH * [1.0, 0.3 / 0.45, 1.0, 1.0]

    def theta_at(k):
        return TRUTH if k < 500 else changed

    cfg = {"delays": (0.0,), "lags": (0.0,)}
    tracked = _closed_loop(FilteredLaneModel(LearnedLaneModelConfig(forget=0.97, **cfg)), 4,
                           steps=1000, theta_at=theta_at)
    exact = _closed_loop(FilteredLaneModel(LearnedLaneModelConfig(**cfg)), 4, steps=1000,
                         theta_at=theta_at)
    assert abs(tracked[1] - 0.3) < 0.05, tracked
    assert abs(exact[1] - 0.3) > 2 * abs(tracked[1] - 0.3), exact


def test_evidence_picks_the_delay_and_the_noise():
    delays = (0.0, 0.1, 0.2)
    model = FilteredLaneModel(LearnedLaneModelConfig(delays=delays, lags=(0.0,)))
    taps = actuation_taps(np.array([0.1]), np.array([0.0]), DT, 8)[0]
    gains = _closed_loop(model, seed=5, delay_taps=taps)
    act = model.actuation()
    assert act["delay_map"] == 0.1 and act["weight_map"] > 0.9
    assert np.all(np.abs(gains - TRUTH) < TOL), gains
    # the measurement noise's share: d is nearly all measurement noise, phi mostly
    rho_d, rho_phi = model.splits[model.noise_index]
    assert rho_d >= 0.95 and rho_phi >= 0.85  # truth: 2R / (Q + 2R) = 1.0 and 0.98
    _, R = model.noise_cov()
    np.testing.assert_allclose(np.sqrt(R), [0.01, 0.05], rtol=0.35)


def test_occams_window_drops_only_what_does_not_matter(tmp_path):
    """Dropping filters below 1e-12 of the MAP changes the predictions by less than 1e-9 (here
    on 400 closed-loop steps), the saved file keeps the dropped ones at weight 0."""
    cfg = {"delays": (0.0, 0.1, 0.2), "lags": (0.0, 0.2)}
    pruned = FilteredLaneModel(LearnedLaneModelConfig(**cfg))
    full = FilteredLaneModel(LearnedLaneModelConfig(prune_below=0.0, **cfg))
    _closed_loop(pruned, seed=6, steps=400)
    _closed_loop(full, seed=6, steps=400)
    dropped = int(np.sum(~np.isfinite(pruned.log_w_all)))
    assert dropped > pruned.log_w_all.size // 2 and np.all(np.isfinite(full.log_w_all))
    x, u = np.array([0.01, -0.1]), np.array([[0.2, 1.0], [0.1, -0.5], [0.25, 0.0]])
    ctx = EnvContext(u_hist=np.full((8, 2), 0.15), kappa=2.0)
    for a, b in zip(pruned.predict(x, u, ctx), full.predict(x, u, ctx), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    pruned.save(tmp_path / "m.npz")
    back = load_environment_model(tmp_path / "m.npz")
    assert int(np.sum(~np.isfinite(back.log_w_all))) == dropped
    np.testing.assert_array_equal(back.predict(x, u, ctx)[0], pruned.predict(x, u, ctx)[0])
    with pytest.raises(ValueError, match="prune_below"):
        LearnedLaneModelConfig(prune_below=1.0)


def test_refusals_skips_and_chains():
    m = _one_model()
    ctx = EnvContext(u_hist=np.full((8, 2), 0.2))
    x = np.array([0.0, 0.0])
    assert m.observe(x, [0.2, 0.0], ctx, [0.0, 0.01])
    assert not m.observe([0.0, 0.01], [np.nan, 0.0], ctx, [0.0, 0.02])
    assert m.rejected == 1 and "non-finite" in m.last_rejection
    before = m.bank
    assert not m.observe([0.0, 0.01], [0.02, 0.0], ctx, [0.0, 0.02])  # crawling
    assert m.skipped == 1 and m.bank is before
    assert not m.observe([0.0, 0.01], [0.2, 0.0], ctx, [5.0, 0.02])  # a 5 m jump: gated
    assert "gated" in m.last_rejection and m.bank is before
    m.observe([0.03, 0.2], [0.2, 0.0], ctx, [0.03, 0.21])  # a new chain starts at its x
    assert m.accepted == 2
    with pytest.raises(ValueError, match=r"shape|must be"):
        m.observe(np.zeros(3), [0.2, 0.0], ctx, np.zeros(2))
    with pytest.raises(ValueError, match="window"):
        FilteredLaneModel(LearnedLaneModelConfig(window=3))


def test_file_round_trip_and_errors(tmp_path):
    m = make_environment_model(LearnedLaneModelConfig(delays=(0.0, 0.1), lags=(0.0, 0.2)))
    assert isinstance(m, FilteredLaneModel)
    _closed_loop(m, seed=2, steps=60)
    path = tmp_path / "env_model.npz"
    m.save(path)
    back = load_environment_model(path)
    assert isinstance(back, FilteredLaneModel)
    x, u = np.array([0.01, -0.1]), np.array([[0.2, 1.0], [0.1, -0.5]])
    ctx = EnvContext(u_hist=np.full((8, 2), 0.1), kappa=1.0)
    for a, b in zip(m.predict(x, u, ctx), back.predict(x, u, ctx), strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.gains() == m.gains() and back.accepted == m.accepted > 0
    m.save(tmp_path / "again.npz")
    assert (tmp_path / "again.npz").read_bytes() == path.read_bytes()
    with pytest.raises(ValueError, match="joint-filter file"):
        LearnedLaneModel.load(path)
    regression = LearnedLaneModel(LearnedLaneModelConfig())
    regression.save(tmp_path / "regression.npz")
    assert isinstance(load_environment_model(tmp_path / "regression.npz"), LearnedLaneModel)
    with pytest.raises(ValueError, match="not valid"):
        FilteredLaneModel.load(tmp_path / "regression.npz")
    with pytest.raises(ValueError, match="dt"):
        FilteredLaneModel.load(path, LearnedLaneModelConfig(dt=0.1))
    with np.load(path) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["log_w"] = arrays["log_w"] + 1.0
    write_npz_deterministic(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="log-probability"):
        load_environment_model(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not valid"):
        load_environment_model(tmp_path / "junk.npz")
    with pytest.raises(FileNotFoundError):
        load_environment_model(tmp_path / "missing.npz")
