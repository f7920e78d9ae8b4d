"""Full-covariance Gaussian blocks: the explicit 2-D KL, Gauss-Hermite with a Cholesky map,
and the full-covariance combined loss, against the general code, moments and Monte Carlo."""

import dataclasses

import numpy as np
import pytest
from scipy import stats

from fepilot.core.gaussian import (
    gauss_hermite_expectation,
    gauss_hermite_expectation_cov,
    kl_gaussian,
    kl_gaussian_2d,
)
from fepilot.core.loss import combined_loss, combined_loss_cov


def _spd_batch(rng, shape, n=2):
    A = rng.normal(size=(*shape, n, n))
    return A @ np.swapaxes(A, -1, -2) / n + 0.1 * np.eye(n)


def test_kl_2d_equals_the_general_kl_with_broadcasting():
    rng = np.random.default_rng(0)
    mu_p, mu_q = rng.normal(size=(4, 5, 2)), rng.normal(size=(4, 5, 2))
    cov_p = _spd_batch(rng, (4, 5))
    for cov_q in (_spd_batch(rng, (4, 5)), _spd_batch(rng, ())):  # per element or shared
        np.testing.assert_allclose(
            kl_gaussian_2d(mu_p, cov_p, mu_q, cov_q), kl_gaussian(mu_p, cov_p, mu_q, cov_q),
            rtol=1e-10, atol=1e-12,
        )
    assert kl_gaussian_2d(mu_p, cov_p, mu_p, cov_p) == pytest.approx(0.0, abs=1e-12)


def test_kl_2d_against_monte_carlo():
    mu_p, mu_q = np.array([0.1, -0.3]), np.array([0.4, 0.2])
    S_p = np.array([[0.3, 0.12], [0.12, 0.2]])
    S_q = np.array([[0.5, -0.1], [-0.1, 0.4]])
    p, q = stats.multivariate_normal(mu_p, S_p), stats.multivariate_normal(mu_q, S_q)
    x = p.rvs(size=200_000, random_state=np.random.default_rng(1))
    terms = p.logpdf(x) - q.logpdf(x)  # E_p[log p - log q]
    se = terms.std() / np.sqrt(len(terms))
    assert abs(kl_gaussian_2d(mu_p, S_p, mu_q, S_q) - terms.mean()) < 5 * se


def test_kl_2d_errors_are_clear():
    with pytest.raises(ValueError, match="not positive definite"):
        kl_gaussian_2d(np.zeros(2), -np.eye(2), np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\) means"):
        kl_gaussian_2d(np.zeros(3), np.eye(3), np.zeros(3), np.eye(3))


@pytest.mark.parametrize("dim", [2, 3])
def test_gauss_hermite_cov_is_exact_for_quadratic_forms_and_batched(dim):
    rng = np.random.default_rng(2)
    mu = rng.normal(size=(3, 4, dim))
    cov = _spd_batch(rng, (3, 4), dim)
    A = rng.normal(size=(dim, dim))

    def quad(x):
        return np.einsum("...i,ij,...j->...", x, A, x)

    got = gauss_hermite_expectation_cov(quad, mu, cov, order=3)
    want = np.einsum("ij,...ji->...", A, cov) + np.einsum("...i,ij,...j->...", mu, A, mu)
    np.testing.assert_allclose(got, want, rtol=1e-11)  # E[x^T A x] = tr(A cov) + mu^T A mu
    shared = gauss_hermite_expectation_cov(quad, mu, cov[0, 0], order=3)  # one (D, D) for all
    want_shared = np.einsum("ij,ji->", A, cov[0, 0]) + np.einsum("...i,ij,...j->...", mu, A, mu)
    np.testing.assert_allclose(shared, want_shared, rtol=1e-11)


def test_gauss_hermite_cov_fourth_moment_and_diagonal_case():
    mu = np.array([0.4, -1.0])
    cov = np.array([[0.09, 0.05], [0.05, 0.25]])
    got = gauss_hermite_expectation_cov(lambda x: x[..., 0] ** 4, mu, cov, order=3)
    m, v = mu[0], cov[0, 0]
    np.testing.assert_allclose(got, m**4 + 6 * m**2 * v + 3 * v**2, rtol=1e-12)
    # A diagonal covariance gives the existing per-coordinate rule.
    sigma = np.array([0.3, 0.5])

    def f(x):
        return np.cos(3 * x[..., 0]) * np.exp(x[..., 1])

    np.testing.assert_allclose(
        gauss_hermite_expectation_cov(f, mu, np.diag(sigma**2), order=9),
        gauss_hermite_expectation(f, mu, sigma, order=9), rtol=1e-13,
    )


def test_gauss_hermite_cov_against_monte_carlo():
    def f(x):  # smooth, non-polynomial, like the barrier cost
        return np.logaddexp(0.0, 10 * (np.abs(x[..., 0]) - 0.5)) ** 2 + np.cos(x[..., 1])

    mu = np.array([[0.3, 0.2], [-0.6, 1.0]])
    cov = np.array([[[0.01, 0.012], [0.012, 0.04]], [[0.02, -0.01], [-0.01, 0.03]]])
    gh = gauss_hermite_expectation_cov(f, mu, cov, order=20)
    rng = np.random.default_rng(3)
    L = np.linalg.cholesky(cov)
    samples = mu[:, None, :] + np.einsum("bij,bnj->bni", L, rng.standard_normal((2, 400_000, 2)))
    vals = f(samples)
    se = vals.std(axis=1) / np.sqrt(vals.shape[1])
    assert np.all(np.abs(gh - vals.mean(axis=1)) < 5 * se + 1e-9)


@pytest.mark.parametrize("expectation", ["mean", "gauss-hermite"])
def test_combined_loss_cov_with_isotropic_cov_equals_combined_loss(expectation):
    def cost(x):
        return 3 * x[..., 0] ** 2 + np.abs(x[..., 1]) ** 3

    rng = np.random.default_rng(4)
    mu_p, mu_q = rng.normal(size=(3, 6, 2)), rng.normal(size=(3, 6, 2))
    action_cost = rng.uniform(size=6)
    s_p, s_q = 0.2, 0.1
    iso = combined_loss(mu_p, s_p, mu_q, s_q, cost, action_cost, expectation, order=7)
    full = combined_loss_cov(
        mu_p, s_p**2 * np.eye(2), mu_q, s_q, cost, action_cost, expectation, order=7
    )
    for name in ("kl", "expected_cost", "action_cost", "loss"):
        np.testing.assert_allclose(getattr(full, name), getattr(iso, name), rtol=1e-10)
    assert full.kl.shape == (3, 6)


def test_combined_loss_cov_general_dimension_and_errors():
    rng = np.random.default_rng(5)
    mu_p, mu_q = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    cov_p = _spd_batch(rng, (4,), 3)
    terms = combined_loss_cov(mu_p, cov_p, mu_q, 0.5, lambda x: x[..., 0])
    np.testing.assert_allclose(terms.kl, kl_gaussian(mu_p, cov_p, mu_q, 0.25 * np.eye(3)))
    np.testing.assert_allclose(terms.expected_cost, mu_p[:, 0])
    with pytest.raises(ValueError, match="unknown expectation"):
        combined_loss_cov(mu_p, cov_p, mu_q, 0.5, lambda x: x[..., 0], expectation="mode")


def test_exploration_term_defaults_to_zero_and_enters_the_loss():
    rng = np.random.default_rng(6)
    mu_p, mu_q = rng.normal(size=(2, 5, 2)), rng.normal(size=(2, 5, 2))
    terms = combined_loss_cov(mu_p, 0.04 * np.eye(2), mu_q, 0.1, lambda x: x[..., 0] ** 2)
    assert terms.exploration.shape == (2, 5) and not np.any(terms.exploration)
    assert np.array_equal(terms.loss, terms.kl + terms.expected_cost + terms.action_cost)
    bonus = -0.5 * rng.uniform(size=(2, 5))  # -explore * IG(x, u)
    explored = dataclasses.replace(terms, exploration=bonus)
    np.testing.assert_allclose(explored.loss, terms.loss + bonus, rtol=1e-15)
