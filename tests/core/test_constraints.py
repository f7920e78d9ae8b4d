"""Hard constraints on the action set: enumeration, Monte Carlo, and the fallback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot.core.constraints import (
    cbf_satisfied,
    constrain_log_prior,
    gaussian_interval_probability,
)
from fepilot.core.policy import integrated_policy


def test_cbf_condition_against_enumeration() -> None:
    rng = np.random.default_rng(0)
    h_next, h_now = rng.uniform(-1, 1, (5, 7)), rng.uniform(-1, 1, 5)
    for alpha in (0.1, 0.5, 1.0):
        got = cbf_satisfied(h_next, h_now, alpha)
        for i in range(5):
            for j in range(7):
                assert got[i, j] == (h_next[i, j] >= (1 - alpha) * h_now[i])
    with pytest.raises(ValueError, match="alpha"):
        cbf_satisfied(h_next, h_now, 0.0)


def test_interval_probability_against_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    mu, std = np.array([0.0, 0.05, -0.08]), np.array([0.01, 0.03, 0.02])
    lo, hi = -0.07, 0.07
    draws = mu + std * rng.standard_normal((200_000, 3))
    mc = np.mean((draws >= lo) & (draws <= hi), axis=0)
    np.testing.assert_allclose(gaussian_interval_probability(mu, std, lo, hi), mc, atol=4e-3)
    assert gaussian_interval_probability(0.0, 0.0, -1.0, 1.0) == 1.0  # no spread: indicator
    assert gaussian_interval_probability(2.0, 0.0, -1.0, 1.0) == 0.0


def test_excluded_actions_get_zero_probability_and_the_rest_keep_their_ratios() -> None:
    log_q = np.log(np.array([0.1, 0.2, 0.3, 0.4]))
    loss = np.array([[0.5, 0.1, 0.9, 0.3]])
    allowed = np.array([[True, False, True, False]])
    masked, fallback = constrain_log_prior(log_q, allowed, np.zeros((1, 4)))
    assert not fallback[0]
    pi = integrated_policy(masked, loss).probs[0]
    assert pi[1] == 0.0 and pi[3] == 0.0
    w = np.array([0.1, 0.3]) * np.exp(-loss[0, [0, 2]])  # q exp(-l~) on the allowed actions
    np.testing.assert_allclose(pi[[0, 2]], w / w.sum(), rtol=1e-12)


def test_no_feasible_action_keeps_the_safest_and_flags() -> None:
    log_q = np.array([0.0, -math.inf, -1.0])
    allowed = np.zeros((2, 3), dtype=bool)
    allowed[1, 2] = True
    score = np.array([[0.1, 0.9, 0.5], [0.0, 0.0, 0.0]])
    masked, fallback = constrain_log_prior(log_q, allowed, score)
    assert fallback.tolist() == [True, False]
    assert np.isfinite(masked[0]).tolist() == [False, True, False]  # the safest, even if q = 0
    assert np.isfinite(masked[1]).tolist() == [False, False, True]
