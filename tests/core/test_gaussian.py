"""Gaussian KL and Gauss-Hermite expectations against numerical integration and Monte Carlo."""

import numpy as np
import pytest
from scipy import integrate, stats

from fepilot.core import gauss_hermite_expectation, kl_gaussian, kl_isotropic
from fepilot.core.loss import combined_loss


def test_kl_1d_against_numerical_integration():
    mu_p, s_p, mu_q, s_q = 0.3, 0.7, -0.2, 1.3
    p = stats.norm(mu_p, s_p)
    q = stats.norm(mu_q, s_q)
    val, _ = integrate.quad(lambda x: p.pdf(x) * (p.logpdf(x) - q.logpdf(x)), -15, 15)
    ours = kl_gaussian([mu_p], [[s_p**2]], [mu_q], [[s_q**2]])
    np.testing.assert_allclose(ours, val, rtol=1e-8)
    np.testing.assert_allclose(kl_isotropic([mu_p], [mu_q], s_p, s_q), val, rtol=1e-8)


def test_kl_2d_full_covariance_against_numerical_integration():
    mu_p, mu_q = np.array([0.1, -0.2]), np.array([0.3, 0.1])
    S_p = np.array([[0.5, 0.2], [0.2, 0.4]])
    S_q = np.array([[0.8, -0.1], [-0.1, 0.6]])
    p = stats.multivariate_normal(mu_p, S_p)
    q = stats.multivariate_normal(mu_q, S_q)
    val, _ = integrate.dblquad(
        lambda y, x: p.pdf([x, y]) * (p.logpdf([x, y]) - q.logpdf([x, y])), -6, 6, -6, 6,
        epsabs=1e-10,
    )
    np.testing.assert_allclose(kl_gaussian(mu_p, S_p, mu_q, S_q), val, rtol=1e-6)


def test_kl_batched_and_isotropic_path_agree():
    rng = np.random.default_rng(0)
    mu_p = rng.normal(size=(4, 3, 2))
    mu_q = rng.normal(size=(4, 3, 2))
    full = kl_gaussian(mu_p, 0.01 * np.eye(2), mu_q, 0.01 * np.eye(2))
    iso = kl_isotropic(mu_p, mu_q, 0.1)
    np.testing.assert_allclose(full, iso, rtol=1e-10)
    # The paper's expression: ||mu_p - mu_q||^2 / (2 sigma^2).
    np.testing.assert_allclose(iso, np.sum((mu_p - mu_q) ** 2, -1) / (2 * 0.01), rtol=1e-12)
    assert full.shape == (4, 3)


def test_kl_shape_errors_are_clear():
    with pytest.raises(ValueError, match="shape mismatch"):
        kl_gaussian(np.zeros(2), np.eye(3), np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match="positive"):
        kl_isotropic(np.zeros(2), np.zeros(2), 0.0)


def test_gauss_hermite_against_monte_carlo():
    def f(x):  # smooth, non-polynomial, like the barrier cost
        return np.logaddexp(0.0, 10 * (np.abs(x[..., 0]) - 0.5)) ** 2 + np.cos(x[..., 1])

    mu = np.array([[0.3, 0.2], [-0.6, 1.0]])
    sigma = np.array([0.1, 0.2])
    gh = gauss_hermite_expectation(f, mu, sigma, order=20)
    rng = np.random.default_rng(0)
    samples = mu[:, None, :] + sigma * rng.standard_normal((2, 400_000, 2))
    mc = f(samples).mean(axis=1)
    se = f(samples).std(axis=1) / np.sqrt(400_000)
    assert np.all(np.abs(gh - mc) < 5 * se + 1e-9)


def test_gauss_hermite_exact_for_polynomials():
    mu, s = np.array([0.4, -1.0]), np.array([0.3, 0.5])
    got = gauss_hermite_expectation(lambda x: x[..., 0] ** 4 + x[..., 0] * x[..., 1], mu, s, 3)
    m, v = mu[0], s[0] ** 2
    want = m**4 + 6 * m**2 * v + 3 * v**2 + mu[0] * mu[1]  # Gaussian moments
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_combined_loss_selects_the_expectation():
    def cost(x):
        return x[..., 0] ** 2

    mu = np.array([[[0.2, 0.0]]])
    at_mean = combined_loss(mu, 0.1, mu, 0.1, cost, expectation="mean")
    expected = combined_loss(mu, 0.1, mu, 0.1, cost, expectation="gauss-hermite")
    np.testing.assert_allclose(at_mean.loss, 0.04)
    np.testing.assert_allclose(expected.loss, 0.04 + 0.01)  # E[X^2] = mu^2 + sigma^2
    with pytest.raises(ValueError, match="expectation"):
        combined_loss(mu, 0.1, mu, 0.1, cost, expectation="median")  # type: ignore[arg-type]
