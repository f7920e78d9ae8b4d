"""The joint state-parameter filter against the exact Gaussian posterior and evidence of a
linear state-space model written out as one joint Gaussian, and the noise split against a
simulated random walk seen through white noise."""

import numpy as np
import pytest
from scipy import stats

from fepilot.core.bayes import RejectedUpdate
from fepilot.core.kalman import FilterBank, _inverse, noise_split


def _linear_system(T=12, seed=0):
    """x_{k+1} = x_k + G_k theta + w_k (D = 2, P = 2), z_k = x_k + n_k, for k = 0..T."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(T, 2, 2)) * 0.3
    Q = np.diag([0.02, 0.05]) ** 2
    R = np.diag([0.1, 0.07]) ** 2
    m0 = np.array([0.1, -0.2, 1.0, 0.5])  # prior of (x_0, theta)
    P0 = np.diag([0.05, 0.08, 0.4, 0.3]) ** 2
    xi = rng.multivariate_normal(m0, P0)
    x, theta = xi[:2], xi[2:]
    zs = [x + rng.multivariate_normal(np.zeros(2), R)]
    for k in range(T):
        x = x + G[k] @ theta + rng.multivariate_normal(np.zeros(2), Q)
        zs.append(x + rng.multivariate_normal(np.zeros(2), R))
    return G, Q, R, m0, P0, np.array(zs)


def _dense_joint(G, Q, R, m0, P0):
    """Mean and covariance of (theta, z_0..z_T) as one Gaussian, from the linear maps."""
    T = len(G)
    # latent variables: (x_0, theta, w_0..w_{T-1}); x_k = x_0 + sum_j<k (G_j theta + w_j)
    nv = 4 + 2 * T
    mean_v = np.concatenate([m0, np.zeros(2 * T)])
    cov_v = np.zeros((nv, nv))
    cov_v[:4, :4] = P0
    for j in range(T):
        cov_v[4 + 2 * j:6 + 2 * j, 4 + 2 * j:6 + 2 * j] = Q
    A = np.zeros((2 * (T + 1) + 2, nv))  # rows: z_0..z_T (without n), then theta
    for k in range(T + 1):
        rows = slice(2 * k, 2 * k + 2)
        A[rows, 0:2] = np.eye(2)
        for j in range(k):
            A[rows, 2:4] += G[j]
            A[rows, 4 + 2 * j:6 + 2 * j] = np.eye(2)
    A[-2:, 2:4] = np.eye(2)
    mean = A @ mean_v
    cov = A @ cov_v @ A.T
    cov[: 2 * (T + 1), : 2 * (T + 1)] += np.kron(np.eye(T + 1), R)
    return mean, cov


def _run_filter(G, Q, R, m0, P0, zs):
    bank = FilterBank.repeat(m0, P0, 1, 2)
    bank, log_p0, _ = bank.correct((zs[0] - bank.mean[:, :2]), R)  # z_0
    total = float(log_p0[0])
    for k, Gk in enumerate(G):
        J = np.concatenate([np.eye(2), Gk], axis=1)[None]  # d x' / d (x, theta)
        x_pred = bank.mean[:, :2] + bank.mean[:, 2:] @ Gk.T
        bank = bank.predict(x_pred, J, Q)
        bank, log_p, _ = bank.correct(zs[k + 1] - x_pred, R)
        total += float(log_p[0])
    return bank, total


def test_filter_equals_the_exact_gaussian_posterior_and_evidence():
    G, Q, R, m0, P0, zs = _linear_system()
    bank, log_evidence = _run_filter(G, Q, R, m0, P0, zs)
    mean, cov = _dense_joint(G, Q, R, m0, P0)
    nz = zs.size
    # theta | z by Gaussian conditioning of the joint
    S_zz, S_tz = cov[:nz, :nz], cov[nz:, :nz]
    gain = np.linalg.solve(S_zz, S_tz.T).T
    post_mean = mean[nz:] + gain @ (zs.reshape(-1) - mean[:nz])
    post_cov = cov[nz:, nz:] - gain @ S_tz.T
    np.testing.assert_allclose(bank.mean[0, 2:], post_mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bank.cov[0, 2:, 2:], post_cov, rtol=1e-8, atol=1e-14)
    # the product of the innovations' densities is the marginal likelihood p(z_0..z_T)
    exact = stats.multivariate_normal(mean[:nz], S_zz).logpdf(zs.reshape(-1))
    assert log_evidence == pytest.approx(exact, rel=1e-10)


def test_a_bank_runs_its_models_independently():
    G, Q, R, m0, P0, zs = _linear_system(seed=3)
    one, _ = _run_filter(G, Q, R, m0, P0, zs)
    bank = FilterBank(np.stack([m0, m0 + 0.1]), np.stack([P0, 2 * P0]), 2)
    for k, Gk in enumerate([None, *G]):
        if Gk is not None:
            J = np.broadcast_to(np.concatenate([np.eye(2), Gk], axis=1), (2, 2, 4))
            x_pred = bank.mean[:, :2] + bank.mean[:, 2:] @ Gk.T
            bank = bank.predict(x_pred, J, np.stack([Q, Q]))
        bank, _, _ = bank.correct(zs[k] - bank.mean[:, :2], np.stack([R, R]))
    np.testing.assert_allclose(bank.mean[0], one.mean[0], rtol=1e-12)
    np.testing.assert_allclose(bank.cov[0], one.cov[0], rtol=1e-10, atol=1e-16)
    assert not np.allclose(bank.mean[1], one.mean[0])


def test_mahalanobis_and_density_against_scipy():
    rng = np.random.default_rng(1)
    P = np.stack([np.diag([0.2, 0.3, 1.0]), np.array([[0.5, 0.1, 0.0], [0.1, 0.4, 0.2],
                                                      [0.0, 0.2, 1.0]])])
    bank = FilterBank(rng.normal(size=(2, 3)), P, 2)
    R = np.diag([0.1, 0.05])
    e = rng.normal(size=(2, 2))
    _, log_p, m2 = bank.correct(e, R)
    for b in range(2):
        S = P[b, :2, :2] + R
        assert log_p[b] == pytest.approx(stats.multivariate_normal(np.zeros(2), S).logpdf(e[b]))
        assert m2[b] == pytest.approx(e[b] @ np.linalg.solve(S, e[b]))


def test_bad_updates_are_refused():
    bank = FilterBank.repeat(np.zeros(3), np.eye(3), 2, 2)
    with pytest.raises(RejectedUpdate, match="non-finite"):
        bank.correct(np.array([[np.nan, 0.0], [0.0, 0.0]]), np.eye(2))
    with pytest.raises(RejectedUpdate, match="not positive definite"):
        bank.correct(np.zeros((2, 2)), -3.0 * np.eye(2))
    huge = FilterBank.repeat(np.zeros(3), np.diag([1.0, 1.0, 1e308]), 1, 2)
    huge = FilterBank(huge.mean, huge.cov + np.array([[0, 0, 1e154], [0, 0, 0], [1e154, 0, 0]]),
                      2)
    with pytest.raises(RejectedUpdate, match=r"non-finite|positive definite"):
        huge.correct(np.full((1, 2), 1e300), np.eye(2))  # the gain times e overflows
    with pytest.raises(ValueError, match="shape"):
        bank.correct(np.zeros((3, 2)), np.eye(2))


def test_reset_and_forgetting():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(5, 5))
    P = A @ A.T + np.eye(5)
    bank = FilterBank(rng.normal(size=(1, 5)), P[None], 2)
    reset = bank.reset_observed(np.array([0.3, -0.1]), np.diag([0.01, 0.02]))
    np.testing.assert_array_equal(reset.mean[0, :2], [0.3, -0.1])
    np.testing.assert_array_equal(reset.mean[0, 2:], bank.mean[0, 2:])
    np.testing.assert_array_equal(reset.cov[0, :2, 2:], 0.0)
    np.testing.assert_array_equal(reset.cov[0, 2:, 2:], P[2:, 2:])
    np.testing.assert_array_equal(reset.cov[0, :2, :2], np.diag([0.01, 0.02]))
    f = bank.forget_parameters(0.8, np.inf)
    np.testing.assert_allclose(f.cov[0, 2:, 2:], P[2:, 2:] / 0.8)
    np.testing.assert_allclose(f.cov[0, :2, 2:], P[:2, 2:] / np.sqrt(0.8))
    np.testing.assert_array_equal(f.cov[0, :2, :2], P[:2, :2])
    np.linalg.cholesky(f.cov[0])
    capped = bank.forget_parameters(0.8, float(np.trace(P[2:, 2:])))  # would exceed the bound
    np.testing.assert_array_equal(capped.cov, bank.cov)


@pytest.mark.parametrize("D", [1, 2, 3])
def test_closed_form_inverse(D):
    rng = np.random.default_rng(D)
    A = rng.normal(size=(4, D, D))
    S = A @ np.swapaxes(A, 1, 2) + np.eye(D)
    inv, det = _inverse(S)
    np.testing.assert_allclose(inv, np.linalg.inv(S), rtol=1e-10)
    np.testing.assert_allclose(det, np.linalg.det(S), rtol=1e-10)


def test_noise_split_against_a_simulated_random_walk():
    rng = np.random.default_rng(4)
    Q, R = noise_split(np.array([2e-4, 3e-3]), np.array([0.9, 0.6]))
    n = 400_000
    x = np.cumsum(rng.normal(size=(n, 2)) * np.sqrt(Q), axis=0)
    z = x + rng.normal(size=(n, 2)) * np.sqrt(R)
    r = np.diff(z, axis=0)
    np.testing.assert_allclose(np.mean(r**2, axis=0), [2e-4, 3e-3], rtol=0.02)
    np.testing.assert_allclose(np.mean(r[1:] * r[:-1], axis=0), -R, rtol=0.05)
    with pytest.raises(ValueError, match="rho"):
        noise_split(1.0, 1.0)
