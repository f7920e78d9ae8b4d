"""The learnable environment model against the unicycle, hand-written features, synthetic and
physically simulated robots, and its file format."""

import math

import numpy as np
import pytest
from scipy import stats

from fepilot.core.gaussian import kl_gaussian_2d
from fepilot.rover.env_model import (
    FEATURES,
    EnvContext,
    LearnedLaneModel,
    LearnedLaneModelConfig,
    nominal_theta_dict,
)
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.model import write_npz_deterministic

DT = 0.2
TRUTH = {"speed_gain": 0.7, "turn_gain": 0.45, "trim_rate": 0.3, "curvature_coupling": -0.7}
# The synthetic robot: each gain split between the current and the previous command (a lag).
THETA_TRUE = np.zeros((2, 8))
THETA_TRUE[0, :2] = (0.55, 0.15)  # speed gain 0.7
THETA_TRUE[1, 2:4] = (0.35, 0.10)  # turn gain 0.45
THETA_TRUE[1, 4:6] = (0.25, 0.05)  # trim 0.3 rad/m
THETA_TRUE[1, 6:8] = (-0.55, -0.15)  # curvature coupling -0.7
ACTIONS = np.array([[0.0, 0.0], [0.2, 0.0], [0.1, 2.5], [0.25, -1.3], [0.05, 1e-9]])


def _reference_features(x, u, u_prev, kappa):
    """phi(x, u, ctx) for one state and action, written out with math (the slow reference)."""
    heading, (v, w), (vp, wp) = x[1], u, u_prev

    def S(v_, w_):
        h = w_ * DT / 2
        sinc = math.sin(h) / h if h != 0 else 1.0
        return v_ * DT * sinc * math.sin(heading + h)

    return np.array([S(v, w), S(vp, wp), w * DT, wp * DT, v * DT, vp * DT,
                     kappa * v * DT, kappa * vp * DT])


def _synthetic_run(seed, n, model=None):
    """n transitions of the synthetic robot (noise 0.01 m, 0.05 rad), fed to ``observe``."""
    rng = np.random.default_rng(seed)
    model = model or LearnedLaneModel()
    for _ in range(n):
        x = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.6, 0.6)])
        u = np.array([rng.uniform(0.0, 0.25), rng.uniform(-2.5, 2.5)])
        u_prev = np.array([rng.uniform(0.0, 0.25), rng.uniform(-2.5, 2.5)])
        kappa = rng.uniform(-3.0, 3.0)
        y = THETA_TRUE @ _reference_features(x, u, u_prev, kappa)
        x_next = x + y + rng.normal(0.0, [0.01, 0.05])
        assert model.observe(x, u, EnvContext(u_prev, kappa), x_next)
    return model


def test_prior_mean_is_the_unicycle_bit_for_bit():
    model = LearnedLaneModel()
    xs = np.array([[0.05, 0.3], [-0.02, -0.4], [0.0, 3.0]])
    ctx = EnvContext(u_prev=(0.2, -1.0), kappa=2.0)  # the context enters with zero weight
    for c in (None, ctx):
        assert np.array_equal(model.mean(xs, ACTIONS, c), unicycle_lane_step(xs, ACTIONS, DT))
        assert np.array_equal(model.mean(xs[0], ACTIONS, c), unicycle_lane_step(xs[0], ACTIONS, DT))


def test_features_match_the_reference_and_shapes():
    model = LearnedLaneModel()
    xs = np.array([[0.05, 0.3], [-0.02, -0.4]])
    ctx = EnvContext(u_prev=np.array([0.15, 0.8]), kappa=-1.5)
    phi = model.features(xs, ACTIONS, ctx)
    assert phi.shape == (2, len(ACTIONS), len(FEATURES))
    for i, x in enumerate(xs):
        for j, u in enumerate(ACTIONS):
            np.testing.assert_allclose(phi[i, j], _reference_features(x, u, (0.15, 0.8), -1.5),
                                       rtol=1e-12, atol=1e-15)
    assert model.features(xs[0], ACTIONS, ctx).shape == (len(ACTIONS), 8)
    mean, cov = model.predict(xs, ACTIONS, ctx)
    assert mean.shape == (2, 5, 2) and cov.shape == (2, 5, 2, 2)
    assert model.info_gain(xs, ACTIONS, ctx).shape == (2, 5)
    c = 1.0 + np.einsum("nmf,fg,nmg->nm", phi, model.posterior.V, phi)
    np.testing.assert_allclose(cov, c[..., None, None] * model.posterior.expected_sigma())
    np.testing.assert_allclose(model.info_gain(xs, ACTIONS, ctx), np.log(c))  # D/2 = 1


def test_context_and_config_validation():
    assert EnvContext(kappa=float("nan")).kappa == 0.0
    with pytest.raises(ValueError, match="u_prev"):
        EnvContext(u_prev=(np.nan, 0.0))
    with pytest.raises(ValueError, match=r"unknown LearnedLaneModelConfig key 'forgett'"):
        LearnedLaneModelConfig.from_dict({"forgett": 0.9})
    assert LearnedLaneModelConfig.from_dict({"forget": 0.9, "gate": None}).gate is None
    for bad in ({"forget": 0.6}, {"nu0": 3.0}, {"sigma_d": 0.0}, {"gate": -1.0}):
        with pytest.raises(ValueError):
            LearnedLaneModelConfig(**bad)


def test_prior_mapping_gives_the_documented_stds_and_noise():
    cfg = LearnedLaneModelConfig()
    model = LearnedLaneModel(cfg)
    np.testing.assert_allclose(model.posterior.expected_sigma(), np.diag([0.02**2, 0.08**2]))
    std = model.posterior.theta_std()
    home = np.zeros((2, 8), dtype=bool)
    home[0, :2], home[1, 2:] = True, True
    np.testing.assert_allclose(std[home], cfg.prior_std)  # every coefficient in its home row
    np.testing.assert_allclose(std[1, :2], cfg.prior_std * 0.08 / 0.02)
    np.testing.assert_allclose(std[0, 2:], cfg.prior_std * 0.02 / 0.08)
    assert model.sigma == pytest.approx(math.sqrt((0.02**2 + 0.08**2) / 2))
    assert model.gains() == {"speed_gain": 1.0, "turn_gain": 1.0, "trim_rate": 0.0,
                             "curvature_coupling": 0.0}
    assert set(model.theta_dict()) == {f"theta_{r}_{f}" for r in ("d", "phi") for f in FEATURES}
    assert model.theta_dict() == nominal_theta_dict()
    assert nominal_theta_dict()["theta_d_S"] == 1.0 and nominal_theta_dict()["theta_phi_w"] == 1.0
    assert sum(nominal_theta_dict().values()) == 2.0


def test_gains_converge_on_synthetic_data():
    model = _synthetic_run(0, 300)
    gains, std = model.gains(), model.gain_std()
    for name, truth in TRUTH.items():
        assert abs(gains[name] - truth) < 3 * std[name], (name, gains[name], std[name])
    # Three of the four are pinned to 0.1 by 300 observations. The trim rate's posterior std
    # is still ~0.1 rad/m (v <= 0.25 m/s against 0.05 rad heading noise): 2000 are needed.
    for name in ("speed_gain", "turn_gain", "curvature_coupling"):
        assert abs(gains[name] - TRUTH[name]) < 0.1
    assert 0.08 < std["trim_rate"] < 0.13
    long = _synthetic_run(1, 2000)
    for name, truth in TRUTH.items():
        assert abs(long.gains()[name] - truth) < min(0.1, 3 * long.gain_std()[name])


def test_gain_std_is_calibrated_over_seeds():
    z = np.array([[(m.gains()[k] - TRUTH[k]) / m.gain_std()[k] for k in TRUTH]
                  for m in (_synthetic_run(seed, 300) for seed in range(100, 120))])
    # 20 z^2 per gain: mean 1 with sd sqrt(2/20) ~ 0.32 (chi-square); the bounds are ~2 sd.
    assert np.all((z**2).mean(axis=0) > 0.4) and np.all((z**2).mean(axis=0) < 1.8)
    assert np.max(np.abs(z)) < 4.0


def test_gain_std_against_posterior_draws():
    post = _synthetic_run(2, 100).posterior
    rng = np.random.default_rng(3)
    n = 20_000
    Sig = stats.invwishart(df=post.nu, scale=post.Psi).rvs(size=n, random_state=rng)
    L_sig, L_v = np.linalg.cholesky(Sig), np.linalg.cholesky(post.V)
    Theta = post.M + L_sig @ rng.standard_normal((n, 2, 8)) @ L_v.T  # matrix-normal draws
    model = LearnedLaneModel()
    model.posterior = post
    sums = {
        "speed_gain": Theta[:, 0, 0] + Theta[:, 0, 1],
        "turn_gain": Theta[:, 1, 2] + Theta[:, 1, 3],
        "trim_rate": Theta[:, 1, 4] + Theta[:, 1, 5],
        "curvature_coupling": Theta[:, 1, 6] + Theta[:, 1, 7],
    }
    for name, draws in sums.items():  # relative standard error of a sample std ~ 0.5 %
        assert draws.std() == pytest.approx(model.gain_std()[name], rel=0.03)


def _lane_rhs(s, v, w, kappa):
    """Lane coordinates on a curve: d' = v sin phi, phi' = w - kappa v cos phi / (1 - kappa d)."""
    d, heading = s[..., 0], s[..., 1]
    return np.stack([v * np.sin(heading), w - kappa * v * np.cos(heading) / (1 - kappa * d)], -1)


def test_a_physically_simulated_robot_on_curves():
    """Speed gain 0.7 on curves (RK4 of the lane ODE): the curvature coupling is -0.7 cos phi."""
    rng = np.random.default_rng(4)
    T = 300
    x = np.stack([rng.uniform(-0.1, 0.1, T), rng.uniform(-0.6, 0.6, T)], -1)
    u = np.stack([rng.uniform(0, 0.25, T), rng.uniform(-2.5, 2.5, T)], -1)
    u_prev = np.stack([rng.uniform(0, 0.25, T), rng.uniform(-2.5, 2.5, T)], -1)
    kappa = rng.uniform(-3, 3, T)
    s, h = x.copy(), DT / 40
    for _ in range(40):
        args = (0.7 * u[:, 0], u[:, 1], kappa)
        k1 = _lane_rhs(s, *args)
        k2 = _lane_rhs(s + h / 2 * k1, *args)
        k3 = _lane_rhs(s + h / 2 * k2, *args)
        k4 = _lane_rhs(s + h * k3, *args)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    x_next = s + rng.normal(0, [0.002, 0.01], (T, 2))
    model = LearnedLaneModel()
    for t in range(T):
        assert model.observe(x[t], u[t], EnvContext(u_prev[t], kappa[t]), x_next[t])
    g = model.gains()
    assert abs(g["speed_gain"] - 0.7) < 0.05 and abs(g["turn_gain"] - 1.0) < 0.02
    assert abs(g["trim_rate"]) < 0.1
    assert abs(g["curvature_coupling"] + 0.7 * np.mean(np.cos(x[:, 1]))) < 0.05


def test_moment_matched_gaussian_changes_the_kl_by_a_constant_only():
    """KL(t || q) - KL(p_hat || q) is the same for every action (docs: the predictive)."""
    model = _synthetic_run(5, 6)  # nu = 11: the t has 10 dof, finite fourth moments
    post, x = model.posterior, np.array([0.02, 0.1])
    mean, cov = model.predict(x, ACTIONS[:4])  # (0, 0) has c = 1 exactly
    mu_q, s_q = mean + np.array([0.01, -0.05]), 0.1
    dof = post.nu - 1.0  # nu - D + 1
    rng = np.random.default_rng(6)
    diffs, ses = [], []
    for m, C, mq in zip(mean, cov, mu_q, strict=True):
        t = stats.multivariate_t(loc=m, shape=C * (dof - 2) / dof, df=dof)
        y = t.rvs(size=200_000, random_state=rng)
        neg_log_q = -stats.multivariate_normal(mq, s_q**2).logpdf(y)
        kl_t = neg_log_q.mean() - t.entropy()  # cross-entropy (Monte Carlo) - entropy
        diffs.append(kl_t - kl_gaussian_2d(m, C, mq, s_q**2 * np.eye(2)))
        ses.append(neg_log_q.std() / np.sqrt(len(y)))
    assert np.ptp(diffs) < 5 * max(ses)
    c = cov[:, 1, 1] / post.expected_sigma()[1, 1]
    assert c.min() == 1.0 and c.max() > 2.0  # the actions' predictive spreads differ


def test_gate_rejects_a_gross_outlier_and_opens_after_patience():
    model = _synthetic_run(7, 50)
    before = model.posterior
    x, u, ctx = np.array([0.0, 0.1]), np.array([0.2, 0.5]), EnvContext((0.2, 0.5))
    assert not model.observe(x, u, ctx, x + np.array([1.0, 0.0]))  # a 1 m jump
    assert model.posterior is before and "gated" in model.last_rejection
    assert (model.accepted, model.rejected) == (50, 1)
    for _ in range(4):
        assert not model.observe(x, u, ctx, x + np.array([1.0, 0.0]))
    assert model.observe(x, u, ctx, x + np.array([1.0, 0.0]))  # 5 gated in a row: opens
    assert model.posterior is not before and model.last_rejection is None
    off = LearnedLaneModel(LearnedLaneModelConfig(gate=None))
    assert off.observe(x, u, ctx, x + np.array([1.0, 0.0]))


def test_invalid_observations_are_rejected_and_keep_the_posterior():
    model = _synthetic_run(8, 10)
    before = model.posterior
    x, u = np.array([0.0, 0.1]), np.array([0.2, 0.5])
    assert not model.observe(x, u, None, np.array([np.nan, 0.1]))
    assert "non-finite y" in model.last_rejection
    assert not model.observe(np.array([0.0, np.inf]), u, None, x)
    assert "non-finite phi" in model.last_rejection
    assert model.posterior is before and model.rejected == 2
    model.reset()
    assert model.posterior is model.prior and model.accepted == 0


def test_heading_difference_is_wrapped():
    model = LearnedLaneModel(LearnedLaneModelConfig(gate=None))
    x, u = np.array([0.0, math.pi - 0.01]), np.array([0.0, 0.1])
    model.observe(x, u, None, np.array([0.0, -math.pi + 0.01]))  # a 0.02 rad turn, not -2 pi
    assert abs(model.posterior.M[1, FEATURES.index("w")] - 1.0) < 0.1


def test_save_load_round_trip_is_bit_identical(tmp_path):
    model = _synthetic_run(9, 40)
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    model.save(a)
    loaded = LearnedLaneModel.load(a)
    loaded.save(b)
    assert a.read_bytes() == b.read_bytes()
    for name in ("M", "V", "Psi"):
        assert np.array_equal(getattr(loaded.posterior, name), getattr(model.posterior, name))
        assert np.array_equal(getattr(loaded.prior, name), getattr(model.prior, name))
    assert loaded.posterior.nu == model.posterior.nu and loaded.posterior.n == 40
    assert loaded.gains() == model.gains() and loaded.sigma == model.sigma
    loaded.reset()
    assert np.array_equal(loaded.posterior.M, model.prior.M)


def test_load_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        LearnedLaneModel.load(tmp_path / "missing.npz")
    good = tmp_path / "good.npz"
    LearnedLaneModel().save(good)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(ValueError, match="not valid"):
        LearnedLaneModel.load(corrupt)
    with np.load(good) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    other = tmp_path / "other.npz"
    write_npz_deterministic(other, **{**arrays, "features": np.array(["a"] * 8)})
    with pytest.raises(ValueError, match="feature set mismatch"):
        LearnedLaneModel.load(other)
    broken = tmp_path / "broken.npz"
    write_npz_deterministic(broken, **{**arrays, "V": -arrays["V"]})
    with pytest.raises(ValueError, match="V is not positive definite"):
        LearnedLaneModel.load(broken)
    with pytest.raises(ValueError, match="dt"):
        LearnedLaneModel.load(good, LearnedLaneModelConfig(dt=0.1))
