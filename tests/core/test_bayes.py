"""MNIW regression against closed forms, least squares and Monte Carlo draws of the posterior."""

import dataclasses

import numpy as np
import pytest
from scipy import stats

from fepilot.core.bayes import MNIWPosterior, RejectedUpdate
from fepilot.core.gaussian import kl_gaussian

D, F = 2, 4


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.5 * np.eye(n))


def _prior(seed=0, nu0=5.0):
    rng = np.random.default_rng(seed)
    return MNIWPosterior.prior(rng.normal(size=(D, F)), _spd(rng, F), _spd(rng, D, 0.1), nu0)


def _data(seed, T, theta=None, noise=0.3):
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=(D, F)) if theta is None else theta
    Phi = rng.normal(size=(T, F))
    return Phi, Phi @ theta.T + noise * rng.normal(size=(T, D))


def _recursive(post, Phi, Y, forget=1.0):
    for phi, y in zip(Phi, Y, strict=True):
        post = post.update(phi, y, forget=forget)
    return post


def test_recursive_equals_batch_and_the_ridge_closed_form():
    prior = _prior()
    Phi, Y = _data(1, 60)
    rec, bat = _recursive(prior, Phi, Y), prior.update_batch(Phi, Y)
    for name in ("M", "V", "Psi"):
        np.testing.assert_allclose(getattr(rec, name), getattr(bat, name), rtol=1e-9, atol=1e-12)
    assert rec.nu == bat.nu == prior.nu + 60 and rec.n == bat.n == 60
    # Ridge towards M0: least squares on [Phi; L0^T] B = [Y; L0^T M0^T], Lambda0 = L0 L0^T.
    L0 = np.linalg.cholesky(np.linalg.inv(prior.V))
    A = np.vstack([Phi, L0.T])
    b = np.vstack([Y, L0.T @ prior.M.T])
    B, *_ = np.linalg.lstsq(A, b, rcond=None)
    np.testing.assert_allclose(rec.M, B.T, rtol=1e-9, atol=1e-12)
    # The literal formula of Eq. batch for Psi_n, with explicit inverses.
    Lam0, Lam_n = np.linalg.inv(prior.V), np.linalg.inv(bat.V)
    Psi_n = prior.Psi + Y.T @ Y + prior.M @ Lam0 @ prior.M.T - bat.M @ Lam_n @ bat.M.T
    np.testing.assert_allclose(bat.Psi, Psi_n, rtol=1e-8, atol=1e-10)


def test_forgetting_equals_the_exponentially_weighted_closed_form():
    lam, T = 0.9, 40
    prior = dataclasses.replace(_prior(2), trace_V_max=np.inf)  # no windup guard here
    Phi, Y = _data(3, T)
    post = _recursive(prior, Phi, Y, forget=lam)
    w = lam ** np.arange(T - 1, -1, -1)  # weight of observation t after the last step
    Lam0 = np.linalg.inv(prior.V)
    Lam = lam**T * Lam0 + (Phi * w[:, None]).T @ Phi
    Bstat = lam**T * prior.M @ Lam0 + (Y * w[:, None]).T @ Phi
    M = Bstat @ np.linalg.inv(Lam)
    C = lam**T * (prior.Psi + prior.M @ Lam0 @ prior.M.T) + (Y * w[:, None]).T @ Y
    np.testing.assert_allclose(post.V, np.linalg.inv(Lam), rtol=1e-8)
    np.testing.assert_allclose(post.M, M, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(post.Psi, C - M @ Lam @ M.T, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(post.nu, lam**T * prior.nu + w.sum(), rtol=1e-12)
    # lambda = 1 is the default and exact Bayes, bit for bit the same object state.
    a, b = _recursive(prior, Phi, Y, 1.0), _recursive(prior, Phi, Y)
    assert np.array_equal(a.M, b.M) and np.array_equal(a.V, b.V)


def test_forgetting_tracks_a_parameter_that_changes_midway():
    rng = np.random.default_rng(4)
    theta_a, theta_b = rng.normal(size=(D, F)), rng.normal(size=(D, F))
    Phi1, Y1 = _data(5, 300, theta_a, noise=0.1)
    Phi2, Y2 = _data(6, 300, theta_b, noise=0.1)
    prior = _prior(4)
    forgetful = _recursive(_recursive(prior, Phi1, Y1, 0.95), Phi2, Y2, 0.95)
    exact = _recursive(_recursive(prior, Phi1, Y1), Phi2, Y2)
    assert np.max(np.abs(forgetful.M - theta_b)) < 0.05  # memory ~20 steps: the new value
    assert np.max(np.abs(exact.M - theta_b)) > 0.2  # exact Bayes averages both halves
    assert forgetful.nu < 25  # nu -> 1 / (1 - lambda) = 20 (+ the fading prior)


@pytest.mark.parametrize("excited", [None, 0])
def test_windup_guard_bounds_trace_V_without_excitation(excited):
    prior = _prior(7)
    rng = np.random.default_rng(8)
    guarded, free = prior, dataclasses.replace(prior, trace_V_max=np.inf)
    for _ in range(200):
        phi = np.zeros(F)
        if excited is not None:
            phi[excited] = rng.normal()
        y = 0.1 * rng.normal(size=D)
        guarded, free = guarded.update(phi, y, 0.9), free.update(phi, y, 0.9)
        assert np.trace(guarded.V) <= np.trace(prior.V) * (1 + 1e-12)
    assert np.trace(free.V) > 1e6 * np.trace(prior.V)  # the windup the guard prevents


def test_windup_guard_lets_forgetting_act_under_excitation():
    prior = _prior(9)
    Phi, Y = _data(10, 200)
    post = _recursive(prior, Phi, Y, 0.9)
    assert post.nu < 11  # forgetting applied: nu -> 10, not nu0 + 200


def test_rejections_raise_and_keep_the_posterior():
    prior = _prior(11)
    M, V = prior.M.copy(), prior.V.copy()
    cases = [
        (np.full(F, np.nan), np.zeros(D), "non-finite phi"),
        (np.zeros(F), np.array([np.inf, 0.0]), "non-finite y"),
        (np.full(F, 1e200), np.zeros(D), "not finite and positive"),  # phi^T V phi overflows
        (np.ones(F), np.full(D, 1e200), "Psi contains NaN or inf"),  # e e^T overflows
    ]
    for phi, y, message in cases:
        with pytest.raises(RejectedUpdate, match=message):
            prior.update(phi, y)
    assert np.array_equal(prior.M, M) and np.array_equal(prior.V, V) and prior.n == 0
    with pytest.raises(ValueError):  # read-only arrays: the posterior cannot be mutated
        prior.M[0, 0] = 1.0
    with pytest.raises(RejectedUpdate):
        prior.update_batch(np.full((2, F), np.nan), np.zeros((2, D)))
    with pytest.raises(ValueError, match="forget"):
        prior.update(np.ones(F), np.ones(D), forget=0.0)


def test_validation_names_the_problem():
    good = _prior(12)
    with pytest.raises(ValueError, match="V is not symmetric"):
        dataclasses.replace(good, V=good.V + np.triu(np.ones((F, F)), 1))
    with pytest.raises(ValueError, match="Psi is not positive definite"):
        dataclasses.replace(good, Psi=-good.Psi)
    with pytest.raises(ValueError, match="nu must be"):
        dataclasses.replace(good, nu=D - 1.0)
    with pytest.raises(ValueError, match=r"V must have shape \(4, 4\)"):
        dataclasses.replace(good, V=np.eye(3))
    with pytest.raises(ValueError, match="exceed D \\+ 1"):
        dataclasses.replace(good, nu=D + 0.5).predictive(np.ones(F))


def _posterior_draws(post, phi, n, rng):
    """Draws Sigma ~ IW(Psi, nu), Theta ~ MN(M, Sigma, V), y ~ N(Theta phi, Sigma)."""
    Sig = stats.invwishart(df=post.nu, scale=post.Psi).rvs(size=n, random_state=rng)
    A = np.linalg.cholesky(Sig)  # (n, D, D)
    B = np.linalg.cholesky(post.V)
    Z = rng.standard_normal((n, D, F))
    Theta = post.M + A @ Z @ B.T  # matrix normal: cov vec = V kron Sigma
    y = np.einsum("ndf,f->nd", Theta, phi) + np.einsum("nij,nj->ni", A, rng.standard_normal((n, D)))
    return Sig, Theta, y


def test_predictive_and_moments_against_monte_carlo():
    post = _prior(13).update_batch(*_data(14, 30))  # nu = 35: finite fourth moments
    phi = np.array([0.5, -1.0, 0.3, 0.8])
    n = 20_000
    Sig, Theta, y = _posterior_draws(post, phi, n, np.random.default_rng(15))
    mean, cov = post.predictive(phi)
    # Tolerances: 5 Monte Carlo standard errors, estimated from the same draws.
    assert np.all(np.abs(y.mean(0) - mean) < 5 * y.std(0) / np.sqrt(n))
    yc = y - y.mean(0)
    prods = yc[:, :, None] * yc[:, None, :]
    assert np.all(np.abs(prods.mean(0) - cov) < 5 * prods.std(0) / np.sqrt(n))
    assert np.all(np.abs(Sig.mean(0) - post.expected_sigma()) < 5 * Sig.std(0) / np.sqrt(n))
    # Sample std: relative standard error ~ sqrt((kurtosis - 1) / 4n) ~ 0.5 %; allow 3 %.
    np.testing.assert_allclose(Theta.std(0), post.theta_std(), rtol=0.03)


def test_predictive_and_information_gain_are_batched():
    post = _prior(16).update_batch(*_data(17, 10))
    phi = np.random.default_rng(18).normal(size=(3, 5, F))
    mean, cov = post.predictive(phi)
    ig = post.information_gain(phi)
    assert mean.shape == (3, 5, D) and cov.shape == (3, 5, D, D) and ig.shape == (3, 5)
    for i in range(3):
        for j in range(5):  # the slow, obvious reference
            c = 1.0 + phi[i, j] @ post.V @ phi[i, j]
            np.testing.assert_allclose(mean[i, j], post.M @ phi[i, j], rtol=1e-12)
            np.testing.assert_allclose(cov[i, j], c * post.Psi / (post.nu - D - 1), rtol=1e-12)
            np.testing.assert_allclose(ig[i, j], 0.5 * D * np.log(c), rtol=1e-12)


def test_information_gain_is_the_entropy_difference_and_the_expected_kl():
    post = _prior(19).update_batch(*_data(20, 8))
    phi = np.array([0.4, 1.2, -0.7, 0.1])
    Sigma = post.expected_sigma()  # any fixed Sigma: the mutual information does not depend on it
    c = 1.0 + phi @ post.V @ phi
    # I(y; Theta | Sigma) = H(y | Sigma) - H(y | Theta, Sigma), Gaussian entropies by scipy.
    h_y = stats.multivariate_normal(post.M @ phi, c * Sigma).entropy()
    h_noise = stats.multivariate_normal(np.zeros(D), Sigma).entropy()
    np.testing.assert_allclose(post.information_gain(phi), h_y - h_noise, rtol=1e-12)
    # Monte Carlo: E_y KL(p(Theta | y, Sigma) || p(Theta | Sigma)) over vec Theta (D F dims).
    rng = np.random.default_rng(21)
    ys = rng.multivariate_normal(post.M @ phi, c * Sigma, size=2000)
    cov0 = np.kron(post.V, Sigma)  # cov of vec(Theta), column stacking
    kls = []
    for y in ys:
        new = post.update(phi, y)
        kls.append(kl_gaussian(new.M.T.ravel(), np.kron(new.V, Sigma), post.M.T.ravel(), cov0))
    kls = np.asarray(kls)
    assert abs(kls.mean() - post.information_gain(phi)) < 5 * kls.std() / np.sqrt(len(kls))


def test_mahalanobis_of_the_predictive():
    post = _prior(22).update_batch(*_data(23, 12))
    phi, y = np.array([1.0, 0.0, -0.5, 0.2]), np.array([0.3, -0.4])
    mean, cov = post.predictive(phi)
    want = (y - mean) @ np.linalg.inv(cov) @ (y - mean)
    np.testing.assert_allclose(post.mahalanobis2(phi, y), want, rtol=1e-10)
