"""Tests of the reflected ULA / MALA samplers against densities with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from fepilot.core.langevin import (
    LangevinConfig,
    initial_states,
    langevin_sample,
    reflect,
    reflected_gaussian_logpdf,
)


def gaussian(mean: np.ndarray, sigma: np.ndarray):  # type: ignore[no-untyped-def]
    """Phi and grad Phi of N(mean, diag(sigma)^2), vectorized over (..., C, m)."""

    def phi(u: np.ndarray) -> np.ndarray:
        return 0.5 * np.sum(((u - mean) / sigma) ** 2, axis=-1)

    def grad(u: np.ndarray) -> np.ndarray:
        return (u - mean) / sigma**2

    return phi, grad


# --- the reflected proposal ------------------------------------------------------------------
def test_reflect_folds_into_box_and_is_identity_inside() -> None:
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 2.0])
    z = np.array([[0.3, 0.5], [-0.2, 2.5], [1.7, -4.5], [3.4, 8.0]])
    y = reflect(z, lo, hi)
    # by hand: -0.2 -> 0.2, 2.5 -> 1.5, 1.7 -> 0.3, -4.5 -> period 6: -4.5 + 6 = 1.5,
    # 3.4 -> 3.4 - 2 = 1.4 -> 0.6, 8.0 -> 8 - 6 = 2.0
    np.testing.assert_allclose(y, [[0.3, 0.5], [0.2, 1.5], [0.3, 1.5], [0.6, 2.0]], atol=1e-12)


@pytest.mark.parametrize("scale", [0.05, 0.4, 3.0])
def test_reflected_density_integrates_to_one_and_matches_folded_draws(scale: float) -> None:
    rng = np.random.default_rng(3)
    lo, hi = np.array([0.0, -2.5]), np.array([0.25, 2.5])
    std = scale * (hi - lo)
    mean = np.array([0.02, 2.9])  # near one face, beyond the other
    n = 300
    fv = lo[0] + (hi[0] - lo[0]) * (np.arange(n) + 0.5) / n
    fw = lo[1] + (hi[1] - lo[1]) * (np.arange(n) + 0.5) / n
    V, W = np.meshgrid(fv, fw, indexing="ij")
    pts = np.stack([V.ravel(), W.ravel()], axis=-1)
    dens = np.exp(reflected_gaussian_logpdf(pts, np.broadcast_to(mean, pts.shape), std, lo, hi))
    assert dens.sum() * np.prod(hi - lo) / n**2 == pytest.approx(1.0, abs=2e-3)
    # Independent check: histogram of folded Gaussian draws against the integrated density.
    draws = reflect(mean + std * rng.standard_normal((400_000, 2)), lo, hi)
    H, _, _ = np.histogram2d(draws[:, 0], draws[:, 1], bins=(10, 10),
                             range=((lo[0], hi[0]), (lo[1], hi[1])))
    P = dens.reshape(10, 30, 10, 30).sum(axis=(1, 3)) * np.prod(hi - lo) / n**2
    assert 0.5 * np.abs(H / len(draws) - P).sum() < 0.01


# --- configuration ---------------------------------------------------------------------------
def test_config_validation_names_the_key() -> None:
    with pytest.raises(ValueError, match=r"'stepz'.*'step'"):
        LangevinConfig.from_mapping({"stepz": 0.1})
    with pytest.raises(ValueError, match="method"):
        LangevinConfig(method="hmc")
    with pytest.raises(ValueError, match="step"):
        LangevinConfig(step=0.0)
    with pytest.raises(ValueError, match="chains"):
        LangevinConfig(chains=0)
    with pytest.raises(ValueError, match="thin"):
        LangevinConfig(steps=3, thin=4)
    assert LangevinConfig.from_mapping({"steps": 10, "thin": 2}).kept == 5


def test_start_outside_box_or_non_finite_is_rejected() -> None:
    phi, grad = gaussian(np.zeros(1), np.ones(1))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="inside the box"):
        langevin_sample(phi, grad, [0.0], [1.0], rng, u0=np.full((4, 1), 2.0))

    def bad(u: np.ndarray) -> np.ndarray:
        return np.full(u.shape[:-1], np.nan)

    with pytest.raises(ValueError, match="finite"):
        langevin_sample(bad, grad, [0.0], [1.0], rng, u0=np.full((4, 1), 0.5))


# --- properties ------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["mala", "ula"])
def test_samples_stay_in_box_shapes_and_seed_determinism(method: str) -> None:
    phi, grad = gaussian(np.array([0.9, -0.8]), np.array([0.5, 0.7]))
    cfg = LangevinConfig(method=method, step=0.2, steps=12, burn_in=3, thin=4, chains=50)
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    a = langevin_sample(phi, grad, lo, hi, np.random.default_rng(7), cfg, batch_shape=(3,))
    b = langevin_sample(phi, grad, lo, hi, np.random.default_rng(7), cfg, batch_shape=(3,))
    assert a.samples.shape == (3, 3, 50, 2) and a.phi.shape == (3, 3, 50)
    assert a.final.shape == (3, 50, 2) and a.acceptance.shape == (3, 50)
    assert a.flat().shape == (3, 150, 2)
    assert np.all(a.samples >= lo) and np.all(a.samples <= hi)
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_allclose(a.phi, phi(a.samples))
    assert 0.0 < a.acceptance_rate <= 1.0
    if method == "ula":
        assert a.acceptance_rate == 1.0
    mode = a.mode()
    assert mode.shape == (3, 2)
    np.testing.assert_allclose(phi(mode), a.flat_phi().min(axis=-1))


def test_mala_never_enters_a_forbidden_region() -> None:
    base, grad = gaussian(np.array([0.5]), np.array([1.0]))

    def phi(u: np.ndarray) -> np.ndarray:
        return np.where(u[..., 0] > 0.7, np.inf, base(u))

    cfg = LangevinConfig(step=0.05, steps=50, thin=1, chains=200, init="uniform")
    u0 = np.full((200, 1), 0.3)
    res = langevin_sample(phi, grad, [0.0], [1.0], np.random.default_rng(1), cfg, u0=u0)
    assert np.all(res.samples <= 0.7)


# --- known answers ---------------------------------------------------------------------------
def test_mala_and_ula_on_a_wide_box_gaussian_with_exact_ula_bias() -> None:
    """On N(0, 1) in a box too wide to matter, ULA with step h is the AR(1) chain
    u' = (1 - h) u + sqrt(2h) xi whose stationary variance is 1 / (1 - h/2), exactly."""
    phi, grad = gaussian(np.zeros(1), np.ones(1))
    lo, hi = [-30.0], [30.0]
    rng = np.random.default_rng(11)
    u0 = rng.standard_normal((20_000, 1))  # start at the target
    variances = []
    for h in (0.4, 0.2, 0.1):
        cfg = LangevinConfig(method="ula", step=h, steps=40, burn_in=20, thin=10,
                             precondition=False)
        res = langevin_sample(phi, grad, lo, hi, rng, cfg, u0=u0)
        var = float(np.var(res.samples))
        assert var == pytest.approx(1.0 / (1.0 - h / 2.0), rel=0.02)
        variances.append(var)
    assert variances[0] > variances[1] > variances[2] > 1.0  # the bias shrinks with the step
    cfg = LangevinConfig(method="mala", step=0.4, steps=40, burn_in=20, thin=10,
                         precondition=False)
    res = langevin_sample(phi, grad, lo, hi, rng, cfg, u0=u0)
    assert float(np.var(res.samples)) == pytest.approx(1.0, rel=0.02)
    assert float(np.mean(res.samples)) == pytest.approx(0.0, abs=0.015)


def test_mala_matches_a_truncated_gaussian_where_reflection_matters() -> None:
    """N(0.2, 0.4^2) on [0, 1]: most mass near the lower face; compare with scipy's truncnorm."""
    mu, sd = 0.2, 0.4
    phi, grad = gaussian(np.array([mu]), np.array([sd]))
    cfg = LangevinConfig(step=0.3, steps=24, burn_in=10, thin=6, chains=50_000, init="uniform")
    res = langevin_sample(phi, grad, [0.0], [1.0], np.random.default_rng(5), cfg)
    s = res.flat()[..., 0]
    law = stats.truncnorm((0.0 - mu) / sd, (1.0 - mu) / sd, loc=mu, scale=sd)
    edges = np.linspace(0.0, 1.0, 21)
    P = np.diff(law.cdf(edges))
    H = np.histogram(s, bins=edges)[0] / len(s)
    # (a proposal density that ignores the reflection gives TV 0.014 and a mean 0.007 low)
    assert 0.5 * np.abs(H - P).sum() < 0.008
    assert float(np.mean(s)) == pytest.approx(float(law.mean()), abs=0.003)
    assert 0.3 < res.acceptance_rate < 0.95


def test_mala_on_a_correlated_2d_gaussian_in_a_box_against_quadrature() -> None:
    """A correlated Gaussian cut by the box (one corner heavy), binned against the exact density."""
    cov = np.array([[0.3, 0.2], [0.2, 0.5]])
    P_inv = np.linalg.inv(cov)
    mean = np.array([0.9, 0.1])

    def phi(u: np.ndarray) -> np.ndarray:
        z = u - mean
        return 0.5 * np.einsum("...i,ij,...j->...", z, P_inv, z)

    def grad(u: np.ndarray) -> np.ndarray:
        return (u - mean) @ P_inv

    lo, hi = np.array([0.0, 0.0]), np.array([1.0, 2.0])
    cfg = LangevinConfig(step=0.1, steps=20, burn_in=10, thin=5, chains=40_000)
    res = langevin_sample(phi, grad, lo, hi, np.random.default_rng(9), cfg)
    n = 160  # exact bin masses by a midpoint rule, 16 x 16 points per bin
    fx = (np.arange(n) + 0.5) / n * 1.0
    fy = (np.arange(n) + 0.5) / n * 2.0
    X, Y = np.meshgrid(fx, fy, indexing="ij")
    w = np.exp(-phi(np.stack([X, Y], axis=-1)))
    P = w.reshape(10, 16, 10, 16).sum(axis=(1, 3))
    P /= P.sum()
    s = res.flat()
    H = np.histogram2d(s[:, 0], s[:, 1], bins=(10, 10), range=((0, 1), (0, 2)))[0] / len(s)
    assert 0.5 * np.abs(H - P).sum() < 0.015


def test_cells_start_draws_from_the_piecewise_constant_target() -> None:
    phi, _ = gaussian(np.array([0.25]), np.array([0.1]))
    u = initial_states(phi, [0.0], [1.0], 100_000, np.random.default_rng(2), init="cells",
                       cells=50)
    assert u.shape == (100_000, 1) and np.all((u >= 0.0) & (u <= 1.0))
    assert float(np.mean(u)) == pytest.approx(0.25, abs=0.003)
    assert float(np.std(u)) == pytest.approx(0.1, rel=0.02)
