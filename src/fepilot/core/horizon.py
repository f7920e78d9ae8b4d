"""A cost-to-go by the backward recursion of fully probabilistic design (the paper's Remark on
connections: "the cost can capture a cost-to-go obtained via a backward recursion"),
model-agnostic, over a discretized state space.

With S grid states, M actions and a stage loss l(x, u) = KL(p || q) + E_p[c(X')] + c_u(u)
(Eq. twisted_cost), the recursion for a horizon H is

    V_H(x) = 0,
    l_k(x, u) = l(x, u) + E_p[V_{k+1}(X')],
    V_k(x) = -log sum_u q(u|x) exp(-l_k(x, u))            (Eq. backward),

so V_k is the free energy (Lemma 1 iii) of the remaining H - k steps, and the first-step policy
is pi*(u|x) ∝ q(u|x) exp(-l_0(x, u)). E_p[V(X')] is a linear map of the grid values: the
environment model and the interpolation give, for every (state, action), K grid states and
weights (e.g. the 4 corners of a bilinear cell, or Gauss-Hermite nodes times corners).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.policy import logsumexp

__all__ = ["backward_recursion"]

FloatArray = NDArray[np.float64]


def backward_recursion(log_q: ArrayLike, loss: ArrayLike, index: ArrayLike, weight: ArrayLike,
                       horizon: int) -> tuple[FloatArray, FloatArray]:
    """V_0 and l_0 of Eq. backward, vectorized over states and actions.

    Parameters
    ----------
    log_q : array (S, M) or (M,), or (horizon, S, M)
        log q(u|x) on the grid (per stage when the leading axis is given).
    loss : array (S, M), or (horizon, S, M)
        The stage loss l(x, u); with a leading axis, stage k = 0..H-1 uses ``loss[k]`` (a
        time-varying problem: e.g. the road's curvature ahead).
    index, weight : arrays (S, M, K), or (horizon, S, M, K)
        E_p[V(X')] = sum_k weight[s, m, k] V[index[s, m, k]] (weights sum to one), per stage
        with the leading axis.
    horizon : int
        H >= 1; H = 1 is the paper's one-step policy (V_1 = 0).

    Returns
    -------
    V0 : array (S,)
        The free energy of the H-step problem at each grid state.
    loss0 : array (S, M)
        l_0(x, u), the loss whose twisting gives the first-step policy.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    stage = np.asarray(loss, dtype=np.float64)
    idx = np.asarray(index)
    w = np.asarray(weight, dtype=np.float64)
    stage = np.broadcast_to(stage, (horizon, *stage.shape)) if stage.ndim == 2 else stage
    if idx.ndim == 3:
        idx = np.broadcast_to(idx, (horizon, *idx.shape))
        w = np.broadcast_to(w, (horizon, *w.shape))
    if stage.ndim != 3 or stage.shape[0] != horizon:
        raise ValueError(f"loss must be (S, M) or ({horizon}, S, M), got {stage.shape}")
    _, S, M = stage.shape
    if idx.shape[:3] != (horizon, S, M) or w.shape != idx.shape:
        raise ValueError(f"index and weight must be ({S}, {M}, K) or ({horizon}, {S}, {M}, K), "
                         f"got {idx.shape}, {w.shape}")
    lq = np.asarray(log_q, dtype=np.float64)
    lq = np.broadcast_to(lq, (horizon, S, M)) if lq.ndim < 3 else lq
    if lq.shape != (horizon, S, M):
        raise ValueError(f"log_q must be (M,), (S, M) or ({horizon}, S, M), got {lq.shape}")
    V = np.zeros(S)
    total = stage[0]
    for k in range(horizon - 1, -1, -1):  # a loop over the horizon, not over states or actions
        total = stage[k] + np.sum(w[k] * V[idx[k]], axis=-1)  # l_k + E_p[V_{k+1}] (Eq. backward)
        V = -logsumexp(lq[k] - total)  # V_k = -log sum_u q exp(-l_k) (Eq. backward)
    return np.asarray(V, dtype=np.float64), np.asarray(total, dtype=np.float64)
