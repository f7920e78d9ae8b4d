"""Pooling preference models: each rule against a brute-force minimization of its KL objective."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from fepilot.core.pooling import pool, pool_arithmetic, pool_geometric


def _random_log_q(rng: np.random.Generator, K: int, M: int) -> np.ndarray:
    logits = rng.normal(0, 1.5, (K, M))
    return logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))


def _brute_force(objective, M: int) -> np.ndarray:
    """argmin over q on the simplex (softmax parametrization), from several starts."""
    best = None
    for seed in range(3):
        z0 = np.random.default_rng(seed).normal(0, 0.1, M)
        res = minimize(lambda z: objective(z - np.log(np.exp(z).sum())), z0, method="BFGS",
                       options={"gtol": 1e-10, "maxiter": 5000})
        if best is None or res.fun < best.fun:
            best = res
    z = best.x
    return z - np.log(np.exp(z).sum())


def _reverse_kl(log_q: np.ndarray, log_qi: np.ndarray, wn: np.ndarray) -> float:
    """sum_i w_i KL(q || q_i), minimized by geometric pooling."""
    q = np.exp(log_q)
    return float(sum(w * np.sum(q * (log_q - lqi)) for w, lqi in zip(wn, log_qi, strict=True)))


def _forward_kl(log_q: np.ndarray, log_qi: np.ndarray, wn: np.ndarray) -> float:
    """sum_i w_i KL(q_i || q), minimized by arithmetic pooling."""
    return float(sum(w * np.sum(np.exp(lqi) * (lqi - log_q))
                     for w, lqi in zip(wn, log_qi, strict=True)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("rule", "objective"), [(pool_geometric, _reverse_kl),
                                                 (pool_arithmetic, _forward_kl)])
def test_each_pool_minimizes_its_weighted_kl(seed: int, rule, objective) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    K, M = 3, 6
    log_qi = _random_log_q(rng, K, M)
    w = rng.uniform(0.1, 1.0, K)
    wn = w / w.sum()
    best = _brute_force(lambda lq: objective(lq, log_qi, wn), M)
    np.testing.assert_allclose(rule(log_qi, w), best, atol=1e-5)


def test_pools_are_normalized_batched_and_keep_exclusions() -> None:
    rng = np.random.default_rng(4)
    log_qi = np.stack([_random_log_q(rng, 2, 5) for _ in range(4)], axis=1)  # (K=2, N=4, M=5)
    log_qi[0, :, 0] = -math.inf  # person 0 excludes action 0 (and is normalized again)
    log_qi[0] -= np.log(np.exp(log_qi[0]).sum(axis=-1, keepdims=True))
    for name in ("geometric", "arithmetic"):
        out = pool(log_qi, [0.3, 0.7], name)
        assert out.shape == (4, 5)
        np.testing.assert_allclose(np.exp(out).sum(axis=-1), 1.0, rtol=1e-12)
    assert np.all(np.isneginf(pool(log_qi, [0.3, 0.7], "geometric")[:, 0]))  # a veto
    assert np.all(np.isfinite(pool(log_qi, [0.3, 0.7], "arithmetic")[:, 0]))  # a mixture
    np.testing.assert_allclose(pool(log_qi, [1.0, 0.0], "geometric"), log_qi[0])  # one voice
    with pytest.raises(ValueError, match="weights"):
        pool(log_qi, [0.0, 0.0])
    with pytest.raises(ValueError, match="pooling"):
        pool(log_qi, [1.0, 1.0], "median")
