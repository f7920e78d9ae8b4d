"""The backward recursion against a plain-Python one on a tiny grid, and its H = 1 limit."""

from __future__ import annotations

import math

import numpy as np

from fepilot.core.horizon import backward_recursion


def _plain(log_q, loss, index, weight, H):
    S, M = len(loss), len(loss[0])
    V = [0.0] * S
    total = [[0.0] * M for _ in range(S)]
    for _ in range(H):
        total = [[loss[s][m] + sum(weight[s][m][k] * V[index[s][m][k]]
                                   for k in range(len(index[s][m]))) for m in range(M)]
                 for s in range(S)]
        V = [-math.log(sum(math.exp(log_q[s][m] - total[s][m]) for m in range(M)))
             for s in range(S)]
    return V, total


def test_matches_a_plain_python_recursion() -> None:
    rng = np.random.default_rng(0)
    S, M, K = 5, 3, 2
    log_q = np.log(rng.dirichlet(np.ones(M), size=S))
    loss = rng.uniform(0, 2, (S, M))
    index = rng.integers(0, S, (S, M, K))
    weight = rng.dirichlet(np.ones(K), size=(S, M))
    for H in (1, 2, 5):
        V, total = backward_recursion(log_q, loss, index, weight, H)
        V_ref, total_ref = _plain(log_q.tolist(), loss.tolist(), index.tolist(),
                                  weight.tolist(), H)
        np.testing.assert_allclose(V, V_ref, rtol=1e-12)
        np.testing.assert_allclose(total, total_ref, rtol=1e-12)


def test_horizon_one_is_the_one_step_free_energy() -> None:
    rng = np.random.default_rng(1)
    log_q = np.log(rng.dirichlet(np.ones(4), size=3))
    loss = rng.uniform(0, 1, (3, 4))
    idx = np.zeros((3, 4, 1), dtype=int)
    V, total = backward_recursion(log_q, loss, idx, np.ones((3, 4, 1)), 1)
    np.testing.assert_array_equal(total, loss)
    np.testing.assert_allclose(V, -np.log(np.sum(np.exp(log_q - loss), axis=1)), rtol=1e-12)


def test_a_trap_state_is_avoided_with_look_ahead() -> None:
    """Two states: 0 is safe, 1 costs 10 per step and cannot be left. Action 0 stays in 0 with
    a small loss 0.5; action 1 has no loss now but leads to 1. One step ahead prefers action 1;
    three steps ahead, action 0."""
    log_q = np.log(np.full((2, 2), 0.5))
    loss = np.array([[0.5, 0.0], [10.0, 10.0]])
    index = np.array([[[0], [1]], [[1], [1]]])
    weight = np.ones((2, 2, 1))
    _, l1 = backward_recursion(log_q, loss, index, weight, 1)
    _, l3 = backward_recursion(log_q, loss, index, weight, 3)
    assert np.argmin(l1[0]) == 1 and np.argmin(l3[0]) == 0


def _plain_varying(log_q, loss, index, weight):
    """Plain Python, stage k with its own arrays, from the last stage back."""
    H, S, M = len(loss), len(loss[0]), len(loss[0][0])
    V = [0.0] * S
    total = None
    for k in reversed(range(H)):
        total = [[loss[k][s][m] + sum(weight[k][s][m][j] * V[index[k][s][m][j]]
                                      for j in range(len(index[k][s][m]))) for m in range(M)]
                 for s in range(S)]
        V = [-math.log(sum(math.exp(log_q[k][s][m] - total[s][m]) for m in range(M)))
             for s in range(S)]
    return V, total


def test_time_varying_stages_match_a_plain_recursion() -> None:
    """Stage k = 0..H-1 with its own log q, loss and transition (a road that changes ahead)."""
    rng = np.random.default_rng(3)
    H, S, M, K = 4, 5, 3, 2
    log_q = np.log(rng.dirichlet(np.ones(M), size=(H, S)))
    loss = rng.uniform(0, 2, (H, S, M))
    index = rng.integers(0, S, (H, S, M, K))
    weight = rng.dirichlet(np.ones(K), size=(H, S, M))
    V, total = backward_recursion(log_q, loss, index, weight, H)
    V_ref, total_ref = _plain_varying(log_q.tolist(), loss.tolist(), index.tolist(),
                                      weight.tolist())
    np.testing.assert_allclose(V, V_ref, rtol=1e-12)
    np.testing.assert_allclose(total, total_ref, rtol=1e-12)
    same = backward_recursion(log_q[0], loss[0], index[0], weight[0], H)  # one stage repeated
    rep = backward_recursion(np.stack([log_q[0]] * H), np.stack([loss[0]] * H),
                             np.stack([index[0]] * H), np.stack([weight[0]] * H), H)
    np.testing.assert_allclose(same[0], rep[0], rtol=1e-12)
