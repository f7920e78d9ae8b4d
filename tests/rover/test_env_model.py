"""The actuation-filter bank against the unicycle, hand-written references, independent MNIW
computations, Monte Carlo, a synthetic first-order-plus-dead-time robot in a closed loop, and its
file format."""

import math

import numpy as np
import pytest
from scipy import stats
from scipy.special import multigammaln

from fepilot.core.bayes import MNIWBank, MNIWPosterior
from fepilot.rover.actuation import actuation_taps
from fepilot.rover.env_model import (
    FEATURES,
    GAINS,
    EnvContext,
    LearnedLaneModel,
    LearnedLaneModelConfig,
    nominal_theta,
    nominal_theta_dict,
)
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.model import write_npz_deterministic

DT = 0.2
TRUTH = {"speed_gain": 0.7, "turn_gain": 0.45, "trim_rate": 0.7, "curvature_coupling": -0.7}
ACTIONS = np.array([[0.0, 0.0], [0.2, 0.0], [0.1, 2.5], [0.25, -1.3], [0.05, 1e-9]])
HIST = np.array([[0.2, 1.0], [0.15, -0.5], [0.1, 0.3], [0.05, 2.0]])  # u_{k-1}, ..., u_{k-4}
DELAYS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
LAGS = (0.0, 0.1, 0.2, 0.3, 0.4)

#: These tests exercise the regression at any speed (the operating region is tested apart).
ANY_SPEED = LearnedLaneModelConfig(min_speed=0.0)


def _fopdt_taps(delay, lag, H=16, n=4000):
    """The true robot's filter by numerical integration (midpoint rule), 16 periods long."""
    t = (np.arange(n) + 0.5) / n * DT

    def r(s):
        s = s - delay
        return np.where(s > 0, -np.expm1(-np.maximum(s, 0.0) / lag), 0.0)

    return np.array([np.mean(r(t + j * DT) - r(t + (j - 1) * DT)) for j in range(H + 1)])


def _closed_loop(seed, n, delay=0.15, lag=0.2, model=None):
    """n steps of a FOPDT robot (gains 0.7 / 0.45, trim 0.7 rad/m, curvature coupling -0.7) on
    curves kappa in {0, +-2.4} 1/m, driven by a lane controller on the *measured* pose (noise
    0.01 m, 0.05 rad) plus a smooth random excitation; every transition goes to ``observe``."""
    rng = np.random.default_rng(seed)
    model = model or LearnedLaneModel(ANY_SPEED)
    c = _fopdt_taps(delay, lag)
    hist = np.zeros((len(c) - 1, 2))  # u_{k-1}, u_{k-2}, ...
    noise = np.array([0.01, 0.05])
    x = np.zeros(2)
    meas = x + rng.normal(0, noise)
    kappa, seg, e = 0.0, 0, np.zeros(2)
    for _ in range(n):
        if seg <= 0:  # a new stretch of road
            kappa, seg = float(rng.choice([0.0, 2.4, -2.4])), int(rng.integers(15, 40))
        seg -= 1
        e = 0.6 * e + 0.8 * rng.normal(0, [0.05, 1.0])  # AR(1), stationary std (0.05, 1)
        v = float(np.clip(0.15 + e[0], 0.03, 0.25))
        w = float(np.clip(-4.0 * meas[0] - 2.5 * meas[1] + 1.5 * kappa * v + e[1], -2.5, 2.5))
        u = np.array([v, w])
        vb, wb = c[0] * u + c[1:] @ hist  # the mean body command over the period
        h = wb * DT / 2
        x_next = x + np.array([0.7 * vb * DT * np.sinc(h / np.pi) * np.sin(x[1] + h),
                               0.45 * wb * DT + 0.7 * vb * DT - 0.7 * kappa * vb * DT])
        meas_next = x_next + rng.normal(0, noise)
        assert model.observe(meas, u, EnvContext(hist, kappa), meas_next), model.last_rejection
        hist = np.vstack([u, hist[:-1]])
        x, meas = x_next, meas_next
    return model


def _grid_distance(model, delay, lag):
    a = model.actuation()
    di = abs(DELAYS.index(a["delay_map"]) - np.argmin(np.abs(np.array(DELAYS) - delay)))
    li = abs(LAGS.index(a["lag_map"]) - np.argmin(np.abs(np.array(LAGS) - lag)))
    return int(di), int(li)


def _gain_errors(model):
    return {k: model.gains()[k] - TRUTH[k] for k in TRUTH}


def _random_bank(rng, B=4, D=2, F=3):
    posts = []
    for _ in range(B):
        A = rng.normal(size=(F, F))
        P = rng.normal(size=(D, D))
        posts.append(MNIWPosterior(M=rng.normal(size=(D, F)), V=A @ A.T + 0.5 * np.eye(F),
                                   Psi=P @ P.T + 0.3 * np.eye(D), nu=rng.uniform(4, 9), n=0,
                                   trace_V_max=float(np.trace(A @ A.T)) + 2.0))
    return posts


# ---------------------------------------------------------------------- nominal and features


def test_no_delay_no_lag_at_the_prior_is_the_unicycle_bit_for_bit():
    single = LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.0, delays=(0.0,), lags=(0.0,)))
    bank = LearnedLaneModel(ANY_SPEED)
    xs = np.array([[0.05, 0.3], [-0.02, -0.4], [0.0, 3.0]])
    ctx = EnvContext(u_hist=HIST, kappa=2.0)  # the history has weight 0, kappa coefficient 0
    for c in (None, ctx):
        ref = unicycle_lane_step(xs, ACTIONS, DT)
        assert np.array_equal(single.mean(xs, ACTIONS, c), ref)
        assert np.array_equal(single.mean(xs[0], ACTIONS, c), ref[0])
        assert np.array_equal(bank.mean(xs, ACTIONS, c, held=True), ref)  # every model agrees
        assert np.array_equal(bank.predict(xs, ACTIONS, c, held=True)[0], ref)


def _reference_features(x, u, hist, kappa, taps):
    """phi(x, u_bar, ctx) for one model, state and action, written out with math."""
    v = taps[0] * u[0] + sum(taps[j] * hist[j - 1][0] for j in range(1, len(taps)))
    w = taps[0] * u[1] + sum(taps[j] * hist[j - 1][1] for j in range(1, len(taps)))
    h = w * DT / 2
    sinc = math.sin(h) / h if h != 0 else 1.0
    return np.array([v * DT * sinc * math.sin(x[1] + h), w * DT, v * DT, kappa * v * DT])


def test_features_match_the_reference_and_shapes():
    model = LearnedLaneModel(ANY_SPEED)
    xs = np.array([[0.05, 0.3], [-0.02, -0.4]])
    ctx = EnvContext(u_hist=HIST, kappa=-1.5)
    phi = model.features(xs, ACTIONS, ctx)
    B = len(DELAYS) * len(LAGS)
    assert phi.shape == (B, 2, len(ACTIONS), len(FEATURES)) and model.B == B
    hist = np.vstack([HIST, np.zeros((4, 2))])  # padded to history = 8
    for b in (0, 7, 18, B - 1):
        taps = actuation_taps(model.delays[b], model.lags[b], DT, 8)
        for i, x in enumerate(xs):
            for j, u in enumerate(ACTIONS):
                ref = _reference_features(x, u, hist, -1.5, taps)
                np.testing.assert_allclose(phi[b, i, j], ref, rtol=1e-12, atol=1e-15)
    held = model.features(xs, ACTIONS, ctx, held=True)
    for b in (0, B - 1):  # held: the taps sum to 1, so u_bar = u for every model
        ref = np.array([[_reference_features(x, u, hist, -1.5, np.eye(9)[0]) for u in ACTIONS]
                        for x in xs])
        np.testing.assert_allclose(held[b], ref, rtol=1e-12, atol=1e-15)
    assert model.features(xs[0], ACTIONS, ctx).shape == (B, len(ACTIONS), 4)
    mean, cov = model.predict(xs, ACTIONS, ctx)
    assert mean.shape == (2, 5, 2) and cov.shape == (2, 5, 2, 2)
    assert model.predict(xs[0], ACTIONS, ctx)[1].shape == (5, 2, 2)
    assert model.info_gain(xs, ACTIONS, ctx).shape == (2, 5)
    assert model.info_gain(xs[0], ACTIONS, ctx).shape == (5,)
    # at the prior every model has the same V: IG = log(1 + phi^T V0 phi) averaged over models
    V0 = model.prior.V
    ig = np.einsum("bnmf,fg,bnmg->bnm", phi, V0, phi)
    np.testing.assert_allclose(model.info_gain(xs, ACTIONS, ctx), np.log1p(ig).mean(axis=0))


def test_context_config_and_prior():
    with pytest.raises(ValueError, match=r"unknown LearnedLaneModelConfig key 'forgett'"):
        LearnedLaneModelConfig.from_dict({"forgett": 0.9})
    cfg = LearnedLaneModelConfig.from_dict({"forget": 0.9, "gate": None, "delays": [0, 0.1]})
    assert cfg.gate is None and cfg.delays == (0.0, 0.1)
    for bad in ({"forget": 0.6}, {"nu0": 3.0}, {"sigma_d": 0.0}, {"gate": -1.0}, {"history": 0},
                {"delays": ()}, {"lags": (0.1, -0.1)}, {"delays": (0.1, 0.1)}):
        with pytest.raises(ValueError):
            LearnedLaneModelConfig(**bad)
    model = LearnedLaneModel(ANY_SPEED)
    std = np.sqrt(model.bank.theta_var()[0])
    np.testing.assert_allclose(std[0, 0], 0.5)  # S in its home row d
    np.testing.assert_allclose(std[1, 1:], 0.5)  # w, s, k in their home row phi
    np.testing.assert_allclose(model.weights, 1 / model.B)
    assert model.sigma == pytest.approx(math.sqrt((0.02**2 + 0.08**2) / 2))
    assert model.gains() == {"speed_gain": 1.0, "turn_gain": 1.0, "trim_rate": 0.0,
                             "curvature_coupling": 0.0}
    assert set(GAINS) == set(TRUTH)
    td = model.theta_dict()
    assert set(td) == {f"theta_{r}_{f}" for r in ("d", "phi") for f in FEATURES} | {
        "theta_delay", "theta_lag"}
    assert td["theta_delay"] == pytest.approx(np.mean(DELAYS))
    assert td["theta_lag"] == pytest.approx(np.mean(LAGS))
    nominal = nominal_theta_dict()
    assert set(nominal) == set(td) and nominal["theta_delay"] == nominal["theta_lag"] == 0.0
    assert nominal["theta_d_S"] == nominal["theta_phi_w"] == 1.0 and sum(nominal.values()) == 2
    assert np.array_equal(model.theta, nominal_theta())


# ---------------------------------------------------------------------- the batched Bayes


def test_batched_update_equals_independent_updates():
    rng = np.random.default_rng(0)
    posts = _random_bank(rng)
    bank = MNIWBank.stack(posts)
    for step in range(30):
        phi = rng.normal(size=(4, 3)) * (0.0 if step % 7 == 6 else 1.0)  # some unexcited steps
        y = rng.normal(size=2)
        forget = 0.8 if step % 2 else 1.0  # forgetting and the windup guard, per model
        bank = bank.update(phi, y, forget)
        posts = [p.update(f, y, forget) for p, f in zip(posts, phi, strict=True)]
    for b, p in enumerate(posts):
        q = bank[b]
        for name in ("M", "V", "Psi"):
            np.testing.assert_allclose(getattr(q, name), getattr(p, name), rtol=1e-11, atol=1e-13)
        assert q.nu == pytest.approx(p.nu, rel=1e-13) and q.n == p.n == 30
    phis = rng.normal(size=(4, 5, 3))
    mean, cov = bank.predictive(phis)
    ig = bank.information_gain(phis)
    for b, p in enumerate(posts):
        m_b, c_b = p.predictive(phis[b])
        np.testing.assert_allclose(mean[b], m_b, rtol=1e-12)
        np.testing.assert_allclose(cov[b], c_b, rtol=1e-12)
        np.testing.assert_allclose(ig[b], p.information_gain(phis[b]), rtol=1e-12)


def test_predictive_density_is_the_student_t_and_the_evidence_is_the_marginal_likelihood():
    rng = np.random.default_rng(1)
    posts = _random_bank(rng, B=3)
    bank = MNIWBank.stack(posts)
    phi, y = rng.normal(size=(3, 3)), rng.normal(size=2)
    log_p, m2 = bank.predictive_stats(phi, y)
    for b, p in enumerate(posts):
        k = p.nu - 1.0  # nu - D + 1
        c = 1.0 + phi[b] @ p.V @ phi[b]
        t = stats.multivariate_t(loc=p.M @ phi[b], shape=c * p.Psi / k, df=k)
        assert log_p[b] == pytest.approx(t.logpdf(y), rel=1e-12)
        assert m2[b] == pytest.approx(p.mahalanobis2(phi[b], y), rel=1e-12)
    # the sum of one-step log predictives is the closed-form MNIW evidence log p(Y | Phi)
    prior = posts[0]
    T, D = 25, 2
    Phi, Y = rng.normal(size=(T, 3)), rng.normal(size=(T, D))
    one = MNIWBank.stack([prior])
    total = 0.0
    for t_ in range(T):
        total += float(one.predictive_stats(Phi[t_][None], Y[t_])[0][0])
        one = one.update(Phi[t_][None], Y[t_])
    post = prior.update_batch(Phi, Y)
    logdet = lambda A: np.linalg.slogdet(A)[1]  # noqa: E731
    evidence = (-T * D / 2 * math.log(math.pi) + multigammaln(post.nu / 2, D)
                - multigammaln(prior.nu / 2, D) + prior.nu / 2 * logdet(prior.Psi)
                - post.nu / 2 * logdet(post.Psi) + D / 2 * (logdet(post.V) - logdet(prior.V)))
    assert total == pytest.approx(evidence, rel=1e-10)


def test_mixture_predictive_equals_monte_carlo_over_model_theta_sigma():
    model = _closed_loop(3, 12)  # weights still spread over the bank
    w = model.weights
    assert w.max() < 0.9 and np.sum(w > 1e-3) > 3
    x = np.array([0.03, -0.2])
    ctx = EnvContext(u_hist=HIST, kappa=2.4)
    u = ACTIONS[2:4]
    mean, cov = model.predict(x, u, ctx)
    phi = model.features(x, u, ctx)  # (B, M, F)
    rng = np.random.default_rng(2)
    n = 200_000
    b = rng.choice(model.B, size=n, p=w / w.sum())
    bank = model.bank
    Sig = np.empty((n, 2, 2))
    for k in np.unique(b):  # Sigma ~ IW(Psi_b, nu_b)
        idx = np.flatnonzero(b == k)
        Sig[idx] = stats.invwishart(df=bank.nu[k], scale=bank.Psi[k]).rvs(len(idx), rng)
    L_sig, L_v = np.linalg.cholesky(Sig), np.linalg.cholesky(bank.V[b])
    Theta = bank.M[b] + L_sig @ rng.standard_normal((n, 2, 4)) @ np.swapaxes(L_v, 1, 2)
    for j in range(len(u)):
        y = np.einsum("ndf,nf->nd", Theta, phi[b, j]) + np.einsum(
            "nde,ne->nd", L_sig, rng.standard_normal((n, 2)))
        se = y.std(axis=0) / math.sqrt(n)
        assert np.all(np.abs(x + y.mean(axis=0) - mean[j]) < 5 * se)
        np.testing.assert_allclose(np.cov(y.T), cov[j], rtol=0.04)


def test_moment_matched_gaussian_changes_the_kl_by_a_constant_only():
    """For one model, KL(t || q) - KL(p_hat || q) is the same for every action (docs)."""
    from fepilot.core.gaussian import kl_gaussian_2d

    model = _closed_loop(5, 6, model=LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.0,
        delays=(0.15,), lags=(0.2,))))  # nu = 11: the t has 10 dof, finite fourth moments
    post, x = model.map_posterior, np.array([0.02, 0.1])
    ctx = EnvContext(u_hist=HIST)
    mean, cov = model.predict(x, ACTIONS[:4], ctx, held=True)  # as the policy sees them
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
    c = cov[:, 1, 1] / post.expected_sigma()[1, 1]  # the actions' predictive spreads differ
    assert c.min() == pytest.approx(1.0, abs=0.05) and c.max() > 2.0


# ---------------------------------------------------------------------- learning the robot


def test_closed_loop_fopdt_robot_selects_its_actuation_and_gains():
    model = _closed_loop(0, 300)
    di, li = _grid_distance(model, 0.15, 0.2)
    assert di <= 1 and li <= 1, model.actuation()
    errors = _gain_errors(model)
    assert all(abs(e) < 0.1 for e in errors.values()), errors
    std = model.gain_std()
    assert all(abs(errors[k]) < 3 * std[k] for k in TRUTH), (errors, std)
    a = model.actuation()
    assert abs(a["delay_mean"] + a["lag_mean"] - 0.35) < 0.1  # the mean dead time delta + tau
    assert model.weights.sum() == pytest.approx(1.0) and model.accepted == 300


@pytest.mark.parametrize("seed, delay, lag", [(1, 0.15, 0.2), (2, 0.15, 0.2), (0, 0.12, 0.27)])
def test_held_out_seeds_and_an_off_grid_robot(seed, delay, lag):
    """Gains within 0.1 and the mean dead time delta + tau within 0.1 s; the MAP may slide
    along the delta-tau ridge (docs: what is identifiable)."""
    model = _closed_loop(seed, 300, delay, lag)
    errors = _gain_errors(model)
    a = model.actuation()
    print(f"seed {seed} truth ({delay}, {lag}): MAP ({a['delay_map']}, {a['lag_map']}) "
          f"mean ({a['delay_mean']:.3f}, {a['lag_mean']:.3f}) gain errors "
          + ", ".join(f"{k} {v:+.3f}" for k, v in errors.items()))
    assert all(abs(e) < 0.1 for e in errors.values()), errors
    assert abs(a["delay_map"] + a["lag_map"] - (delay + lag)) <= 0.1 + 1e-9
    assert max(_grid_distance(model, delay, lag)) <= 2


def test_gain_std_is_the_mixture_std():
    model = _closed_loop(4, 40)
    w, bank = model.weights, model.bank
    for name, (row, feat) in GAINS.items():
        i, j = ("d", "phi").index(row), FEATURES.index(feat)
        m = np.array([bank[b].M[i, j] for b in range(model.B)])
        v = np.array([bank[b].theta_std()[i, j] ** 2 for b in range(model.B)])
        mean = w @ m
        assert model.gains()[name] == pytest.approx(mean, rel=1e-12)
        assert model.gain_std()[name] == pytest.approx(math.sqrt(w @ (v + (m - mean) ** 2)))


# ---------------------------------------------------------------------- gating and errors


def test_gate_rejects_a_gross_outlier_and_opens_after_patience():
    model = _closed_loop(7, 50)
    before, log_w = model.bank, model.log_w.copy()
    x, u, ctx = np.array([0.0, 0.1]), np.array([0.2, 0.5]), EnvContext(HIST)
    assert not model.observe(x, u, ctx, x + np.array([1.0, 0.0]))  # a 1 m jump
    assert model.bank is before and np.array_equal(model.log_w, log_w)
    assert "gated" in model.last_rejection and (model.accepted, model.rejected) == (50, 1)
    for _ in range(4):
        assert not model.observe(x, u, ctx, x + np.array([1.0, 0.0]))
    assert model.observe(x, u, ctx, x + np.array([1.0, 0.0]))  # 5 gated in a row: opens
    assert model.bank is not before and model.last_rejection is None
    off = LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.0, gate=None))
    assert off.observe(x, u, ctx, x + np.array([1.0, 0.0]))


def test_invalid_observations_are_rejected_and_keep_the_bank():
    model = _closed_loop(8, 10)
    before = model.bank
    x, u = np.array([0.0, 0.1]), np.array([0.2, 0.5])
    assert not model.observe(x, u, None, np.array([np.nan, 0.1]))
    assert "non-finite y" in model.last_rejection
    assert not model.observe(np.array([0.0, np.inf]), u, None, x)
    assert "non-finite phi" in model.last_rejection
    assert model.bank is before and model.rejected == 2
    with pytest.raises(ValueError):
        model.observe(x, np.zeros(3), None, x)
    model.reset()
    assert model.accepted == 0 and np.array_equal(model.bank.M[0], model.prior.M)
    np.testing.assert_allclose(model.weights, 1 / model.B)


def test_heading_difference_is_wrapped():
    model = LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.0, gate=None, delays=(0.0,),
                                                    lags=(0.0,)))
    x, u = np.array([0.0, math.pi - 0.01]), np.array([0.0, 0.1])
    model.observe(x, u, None, np.array([0.0, -math.pi + 0.01]))  # a 0.02 rad turn, not -2 pi
    assert abs(model.gains()["turn_gain"] - 1.0) < 0.1


# ---------------------------------------------------------------------- file format


def test_save_load_round_trip_is_bit_identical(tmp_path):
    model = _closed_loop(9, 40)
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    model.save(a)
    loaded = LearnedLaneModel.load(a)
    loaded.save(b)
    assert a.read_bytes() == b.read_bytes()
    for name in ("M", "V", "Psi", "nu", "trace_V_max"):
        assert np.array_equal(getattr(loaded.bank, name), getattr(model.bank, name))
    assert np.array_equal(loaded.log_w, model.log_w) and loaded.bank.n == 40
    assert loaded.gains() == model.gains() and loaded.sigma == model.sigma
    assert loaded.theta_dict() == model.theta_dict()
    small = LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.0, delays=(0.0, 0.1),
                                                    lags=(0.2,), history=4))
    small.save(a)
    other = LearnedLaneModel.load(a, LearnedLaneModelConfig(forget=0.95))  # the file's grid wins
    assert other.B == 2 and other.history == 4 and other.config.forget == 0.95
    loaded.reset()
    assert np.array_equal(loaded.bank.M[3], model.prior.M)


def test_load_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        LearnedLaneModel.load(tmp_path / "missing.npz")
    good = tmp_path / "good.npz"
    LearnedLaneModel(ANY_SPEED).save(good)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(ValueError, match="not valid"):
        LearnedLaneModel.load(corrupt)
    with np.load(good) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    v1 = tmp_path / "v1.npz"
    write_npz_deterministic(v1, M=np.zeros((2, 8)), features=np.array(["S"] * 8),
                            version=np.array(1))
    with pytest.raises(ValueError, match="version-1 file"):
        LearnedLaneModel.load(v1)
    other = tmp_path / "other.npz"
    write_npz_deterministic(other, **{**arrays, "features": np.array(["a"] * 4)})
    with pytest.raises(ValueError, match="feature set mismatch"):
        LearnedLaneModel.load(other)
    broken = tmp_path / "broken.npz"
    write_npz_deterministic(broken, **{**arrays, "V": -arrays["V"]})
    with pytest.raises(ValueError, match="V is not positive definite"):
        LearnedLaneModel.load(broken)
    weights = tmp_path / "weights.npz"
    write_npz_deterministic(weights, **{**arrays, "log_w": arrays["log_w"] + 1.0})
    with pytest.raises(ValueError, match="log_w"):
        LearnedLaneModel.load(weights)
    with pytest.raises(ValueError, match="dt"):
        LearnedLaneModel.load(good, LearnedLaneModelConfig(dt=0.1))


def test_learning_skips_crawling_and_turning_in_place() -> None:
    """Below ``min_speed`` the motors' deadband rules: such transitions are not learned."""
    model = LearnedLaneModel(LearnedLaneModelConfig(min_speed=0.1))
    x = np.array([0.0, 0.1])
    hist = EnvContext(u_hist=np.tile([0.2, 0.0], (8, 1)))
    assert not model.observe(x, np.array([0.0, 2.0]), hist, x)  # turning in place
    assert not model.observe(x, np.array([0.2, 0.0]), EnvContext(), x)  # starting from rest
    assert model.skipped == 2 and model.accepted == 0 and model.bank.n == 0
    assert "min_speed" in (model.last_rejection or "")
    assert model.observe(x, np.array([0.2, 0.0]), hist, x + np.array([0.0056, 0.0]))
    assert model.accepted == 1


def test_a_window_of_transitions_is_one_update_with_summed_features() -> None:
    """window = W: W chained transitions give the same bank as one update of the increment
    x_{k+W} - x_k with the sum of the per-step features (Eq. window); a broken chain restarts."""
    cfg = LearnedLaneModelConfig(min_speed=0.0, gate=None, window=3)
    model = LearnedLaneModel(cfg)
    rng = np.random.default_rng(3)
    xs = np.cumsum(rng.normal(0.0, [0.003, 0.03], (4, 2)), axis=0)
    us = np.c_[rng.uniform(0.1, 0.25, 3), rng.uniform(-2, 2, 3)]
    hist = np.zeros((cfg.history, 2))
    ctxs, phis = [], []
    for k in range(3):
        ctxs.append(EnvContext(u_hist=hist, kappa=0.5 * k))
        phis.append(model.features(xs[k], us[k][None], ctxs[k])[:, 0])
        hist = np.vstack([us[k][None], hist[:-1]])
    for k in range(2):
        assert model.observe(xs[k], us[k], ctxs[k], xs[k + 1])
        assert model.bank.n == 0 and model.pending == k + 1  # waiting for the window
    assert model.observe(xs[2], us[2], ctxs[2], xs[3])
    y = xs[3] - xs[0]
    want = LearnedLaneModel(cfg).bank.update(phis[0] + phis[1] + phis[2], y)
    np.testing.assert_allclose(model.bank.M, want.M, rtol=1e-12, atol=1e-15)
    assert model.accepted == 3 and model.pending == 0
    # a transition that does not start where the last one ended starts a new chain
    assert model.observe(xs[0], us[0], ctxs[0], xs[1])
    assert model.observe(xs[2], us[2], ctxs[2], xs[3])  # gap: restarts, nothing learned
    assert model.pending == 1 and model.accepted == 3


def test_the_evidence_window_scores_models_on_a_multi_step_prediction() -> None:
    """evidence_window = E: the parameters learn every increment, the weights change once per
    E increments by each model's predictive density of x_{k+E} - x_k under the bank of E
    increments ago (Eq. evidence_window), computed here with MNIWBank directly."""
    cfg = LearnedLaneModelConfig(min_speed=0.0, gate=None, evidence_window=3,
                                 delays=(0.0, 0.15), lags=(0.0, 0.2))
    model = LearnedLaneModel(cfg)
    rng = np.random.default_rng(8)
    xs = np.cumsum(rng.normal(0.0, [0.003, 0.03], (4, 2)), axis=0)
    us = np.c_[rng.uniform(0.1, 0.25, 3), rng.uniform(-2, 2, 3)]
    hist = np.zeros((cfg.history, 2))
    bank0, log_w0 = model.bank, model.log_w.copy()
    phi_sum = 0.0
    for k in range(3):
        ctx = EnvContext(u_hist=hist, kappa=0.0)
        phi_sum = phi_sum + model.features(xs[k], us[k][None], ctx)[:, 0]
        assert model.observe(xs[k], us[k], ctx, xs[k + 1])
        if k < 2:
            np.testing.assert_array_equal(model.log_w, log_w0)  # weights wait for the window
        hist = np.vstack([us[k][None], hist[:-1]])
    assert model.bank.n == 3  # the parameters learned every step
    log_p, _ = bank0.predictive_stats(phi_sum, xs[3] - xs[0])
    want = log_w0 + log_p
    want -= np.log(np.sum(np.exp(want - want.max()))) + want.max()
    np.testing.assert_allclose(model.log_w, want, atol=1e-12)
