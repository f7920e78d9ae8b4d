"""The rover's cost-to-go for ``horizon = H`` > 1 (docs/horizon.md): the backward recursion of
fully probabilistic design (``fepilot.core.horizon``) on a (d, phi) grid.

The grid spans d in [-d_max, d_max] and phi in [-phi_max, phi_max] with ``n`` points each
(``horizon_grid``; defaults 0.25 m and 1.5 rad: beyond the lane and any heading the policy
steers back from). The environment model's mean next state of every (grid state, action) is
located on the grid and bilinearly interpolated (clamped at the border), which gives the
linear map E_p[V(X')] ≈ sum_k w_k V(grid_k). V_{H-1} (the free energy of the H - 1 steps after
the first) is computed once per preference (and, with ``preview``, per curvature preview of the
road ahead) and cached; a step then adds its interpolation at the next-state means of the
current pose to the loss: l_0(x, u) = l(x, u) + E_p[V_{H-1}(X')].
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fepilot.core.horizon import backward_recursion
from fepilot.rover.actuation import EnvContext

if TYPE_CHECKING:
    from fepilot.rover.controller import Controller
    from fepilot.rover.preferences import Preference

__all__ = ["CostToGo", "preview_distances"]

FloatArray = NDArray[np.float64]
D_MAX, PHI_MAX = 0.25, 1.5
#: Cached stage arrays (about 12 MB each on the default 41 x 41 grid) and value functions.
MAX_STAGES, MAX_VALUES = 12, 512
KAPPA_DECIMALS = 3  # previews equal to 1e-3 / m share a value function


class CostToGo:
    """V_{H-1} on the grid per preference (and curvature preview), and its interpolation at
    next-state means.

    Without ``preview`` every stage is the straight road and one V per preference is cached.
    With it, stage k = 1..H-1 of the recursion uses the road's curvature at the k-th step ahead
    (``EnvContext.kappa_ahead``; missing entries repeat the last known curvature): V is cached
    per (preference, rounded preview), the stage arrays per curvature value (docs/horizon.md).
    """

    def __init__(self, controller: Controller, horizon: int, n: int) -> None:
        if horizon < 2 or n < 2:
            raise ValueError(f"CostToGo needs horizon >= 2 and n >= 2, got {horizon}, {n}")
        self.controller = controller
        self.horizon = horizon
        self.preview = bool(controller.params.preview)
        self.d = np.linspace(-D_MAX, D_MAX, n)
        self.phi = np.linspace(-PHI_MAX, PHI_MAX, n)
        dd, pp = np.meshgrid(self.d, self.phi, indexing="ij")
        self.grid = np.stack([dd.ravel(), pp.ravel()], axis=-1)  # (S, 2), d-major
        self._cache: OrderedDict[tuple[Preference, tuple[float, ...]], FloatArray] = OrderedDict()
        self._stages: OrderedDict[tuple[Preference, float], _Stage] = OrderedDict()

    def _bilinear(self, pts: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
        """Grid corners (..., 4) and bilinear weights (..., 4) of points (..., 2), clamped."""
        n_d, n_p = len(self.d), len(self.phi)
        fd = np.clip((pts[..., 0] + D_MAX) / (2 * D_MAX) * (n_d - 1), 0, n_d - 1 - 1e-9)
        fp = np.clip((pts[..., 1] + PHI_MAX) / (2 * PHI_MAX) * (n_p - 1), 0, n_p - 1 - 1e-9)
        i, j = np.floor(fd).astype(np.intp), np.floor(fp).astype(np.intp)
        a, b = fd - i, fp - j
        index = np.stack([i * n_p + j, (i + 1) * n_p + j, i * n_p + j + 1,
                          (i + 1) * n_p + j + 1], axis=-1)
        weight = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=-1)
        return index, weight

    def _stage(self, preference: Preference, kappa: float) -> _Stage:
        """log q, the stage loss and the interpolation of one stage on a road of curvature
        ``kappa`` (cached, the least recently used dropped beyond ``MAX_STAGES``)."""
        key = (preference, kappa)
        if key in self._stages:
            self._stages.move_to_end(key)
            return self._stages[key]
        ctrl = self.controller
        ctx = EnvContext(kappa=kappa) if self.preview else None
        mu, _, terms = ctrl._loss_terms(self.grid, ctx)  # the stage loss l(x, u), (S, M)
        log_q, _ = ctrl._constrained(ctrl._log_q_u[preference], self.grid, ctx, mu)
        index, weight = self._bilinear(mu)  # E_p[V(X')] on the grid, (S, M, 4)
        stage = _Stage(np.asarray(log_q), terms.loss, index, weight)
        self._stages[key] = stage
        if len(self._stages) > MAX_STAGES:
            self._stages.popitem(last=False)
        return stage

    def _preview(self, context: EnvContext | None) -> tuple[float, ...]:
        """The curvature of stages 1..H-1, rounded (the cache key)."""
        if not self.preview or context is None:
            return (0.0,) * (self.horizon - 1)
        ahead = list(context.kappa_ahead[: self.horizon - 1])
        last = ahead[-1] if ahead else context.kappa
        ahead += [last] * (self.horizon - 1 - len(ahead))
        return tuple(round(k, KAPPA_DECIMALS) + 0.0 for k in ahead)

    def values(self, preference: Preference, context: EnvContext | None = None) -> FloatArray:
        """V_{H-1} on the grid (S,) for a preference and the context's curvature preview
        (computed once per distinct preview, then cached)."""
        key = (preference, self._preview(context))
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        if len(set(key[1])) == 1:  # one road for every stage: no per-stage arrays
            st = self._stage(preference, key[1][0])
            V, _ = backward_recursion(st.log_q, st.loss, st.index, st.weight,
                                      self.horizon - 1)  # (Eq. backward)
        else:
            stages = [self._stage(preference, k) for k in key[1]]  # stage 1..H-1
            V, _ = backward_recursion(  # (Eq. backward), stage by stage
                np.stack([s.log_q for s in stages]), np.stack([s.loss for s in stages]),
                np.stack([s.index for s in stages]), np.stack([s.weight for s in stages]),
                self.horizon - 1)
        self._cache[key] = V
        if len(self._cache) > MAX_VALUES:
            self._cache.popitem(last=False)
        return V

    def expected(self, x: FloatArray, preference: Preference,
                 context: EnvContext | None = None) -> FloatArray:
        """E_p[V_{H-1}(X')] for states x (N, 2) and every action, (N, M); X' on the road's
        current curvature (``context.kappa`` with the preview)."""
        ctx = context if self.preview else None
        mu = self.controller.environment_model.mean(x, self.controller.actions, ctx)  # (N, M, 2)
        index, weight = self._bilinear(mu)
        V = self.values(preference, ctx)
        return np.asarray(np.sum(weight * V[index], axis=-1), dtype=np.float64)


@dataclass(frozen=True)
class _Stage:
    log_q: FloatArray  # (S, M)
    loss: FloatArray  # (S, M)
    index: NDArray[np.intp]  # (S, M, 4)
    weight: FloatArray  # (S, M, 4)


def preview_distances(horizon: int, v_ref: float, dt: float) -> tuple[float, ...]:
    """Where along the road (m ahead) the stages 1..H-1 of the look-ahead start, at the cruise
    speed: k v_ref dt for k = 1..H-1 (what a pose source's curvature preview should report)."""
    return tuple(k * v_ref * dt for k in range(1, horizon))
