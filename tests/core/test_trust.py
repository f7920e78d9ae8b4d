"""Trust by free energy: the running window against a direct sum, and the grid minimizer
against a continuous numerical minimization of the accumulated free energy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from fepilot.core.trust import WindowedFreeEnergy, evidence_weights, free_energies


def test_window_sum_equals_a_direct_sum_of_the_last_steps() -> None:
    rng = np.random.default_rng(0)
    acc = WindowedFreeEnergy(4, window=7)
    history = []
    for _ in range(30):
        f = rng.normal(size=4)
        acc.add(f)
        history.append(f)
        np.testing.assert_allclose(acc.total, np.sum(history[-7:], axis=0), atol=1e-12)
    assert acc.count == 7
    with pytest.raises(ValueError, match="finite"):
        acc.add([0.0, np.nan, 0.0, 0.0])
    np.testing.assert_allclose(acc.total, np.sum(history[-7:], axis=0), atol=1e-12)


def _log_q(u: np.ndarray, u_ref: float, sigma: float) -> np.ndarray:
    lq = -0.5 * ((u - u_ref) / sigma) ** 2
    return lq - np.log(np.exp(lq).sum())


def test_grid_minimizer_matches_continuous_minimization() -> None:
    """A person whose u_ref disagrees with the cost's optimum: the free energy prefers a spread
    that explains the gap; the grid finds the continuous minimizer to its resolution."""
    u = np.linspace(-2, 2, 81)
    rng = np.random.default_rng(1)
    steps = [(rng.normal(1.0, 0.3), (u - rng.normal(-0.5, 0.2)) ** 2 * 2.0) for _ in range(40)]

    def total(sigma: float) -> float:
        return float(sum(free_energies(_log_q(u, r, sigma)[None], loss)[0]
                         for r, loss in steps))

    best = minimize_scalar(lambda s: total(np.exp(s)), bounds=(np.log(0.05), np.log(5.0)),
                           method="bounded").x
    grid = np.exp(np.linspace(np.log(0.05), np.log(5.0), 41))
    acc = WindowedFreeEnergy(len(grid), window=len(steps))
    for r, loss in steps:
        acc.add(free_energies(np.stack([_log_q(u, r, s) for s in grid]), loss))
    step = np.log(grid[1] / grid[0])
    assert abs(np.log(grid[acc.best()]) - best) <= step  # within one grid step
    assert grid[acc.best()] > 0.3  # conflict with the cost: a wider spread, less trust


def test_agreement_gains_trust_and_conflict_loses_it() -> None:
    u = np.linspace(-2, 2, 81)
    grid = np.exp(np.linspace(np.log(0.05), np.log(5.0), 41))
    rng = np.random.default_rng(2)
    best = {}
    for name, gap in (("agrees", 0.0), ("conflicts", 1.5)):
        acc = WindowedFreeEnergy(len(grid), window=30)
        for _ in range(30):
            opt = rng.normal(0.0, 0.2)  # where the agent's cost wants the action
            loss = (u - opt) ** 2 * 2.0
            r = opt + gap + rng.normal(0.0, 0.05)
            acc.add(free_energies(np.stack([_log_q(u, r, s) for s in grid]), loss))
        best[name] = grid[acc.best()]
    assert best["agrees"] < best["conflicts"]


def test_batched_windows_equal_independent_ones() -> None:
    """S people updated on different steps: each slot is its own sliding window."""
    rng = np.random.default_rng(2)
    batch = WindowedFreeEnergy(3, window=5, slots=4)
    single = [WindowedFreeEnergy(3, window=5) for _ in range(4)]
    for _ in range(40):
        rows = np.flatnonzero(rng.random(4) < 0.6)
        f = rng.normal(size=(len(rows), 3))
        batch.add(f, rows=rows)
        for r, fr in zip(rows, f, strict=True):
            single[r].add(fr)
        np.testing.assert_allclose(batch.total, [s.total for s in single], atol=1e-12)
        assert list(batch.count) == [s.count for s in single]
        assert list(batch.best()) == [s.best() for s in single]
    with pytest.raises(ValueError, match="distinct"):
        batch.add(np.zeros((2, 3)), rows=[1, 1])
    batch.reset([0])
    assert batch.count[0] == 0 and np.all(batch.total[0] == 0)


def test_evidence_weights_are_the_bayes_posterior_floored() -> None:
    """Uniform prior over K models, evidence exp(-n Fbar_i): Bayes' rule by hand."""
    fbar = np.array([0.10, 0.25, 0.40])
    n = 7
    evidence = np.exp(-n * fbar)
    posterior = evidence / evidence.sum()
    np.testing.assert_allclose(evidence_weights(fbar, n), posterior, rtol=1e-12)
    w = evidence_weights(fbar, 500, w_min=0.05)  # overwhelming evidence: the floor holds
    np.testing.assert_allclose(w.sum(), 1.0)
    assert np.all(w >= 0.05 - 1e-12) and w[0] == pytest.approx(0.9)
    np.testing.assert_allclose(evidence_weights([0.3, 0.3], 9, 0.1), [0.5, 0.5])
    with pytest.raises(ValueError):
        evidence_weights([0.1, 0.2, 0.3], 5, w_min=0.5)  # K w_min > 1
    with pytest.raises(ValueError):
        evidence_weights([0.1, np.nan], 5)
