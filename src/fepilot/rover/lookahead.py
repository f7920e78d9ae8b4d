"""The rover's cost-to-go for ``horizon = H`` > 1 (docs/horizon.md): the backward recursion of
fully probabilistic design (``fepilot.core.horizon``) on a (d, phi) grid.

The grid spans d in [-d_max, d_max] and phi in [-phi_max, phi_max] with ``n`` points each
(``horizon_grid``; defaults 0.25 m and 1.5 rad: beyond the lane and any heading the policy
steers back from). The environment model's mean next state of every (grid state, action) is
located on the grid and bilinearly interpolated (clamped at the border), which gives the
linear map E_p[V(X')] ≈ sum_k w_k V(grid_k). V_{H-1} (the free energy of the H - 1 steps after
the first) is computed once per preference and cached; a step then adds its interpolation at
the next-state means of the current pose to the loss: l_0(x, u) = l(x, u) + E_p[V_{H-1}(X')].
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fepilot.core.horizon import backward_recursion

if TYPE_CHECKING:
    from fepilot.rover.controller import Controller
    from fepilot.rover.preferences import Preference

__all__ = ["CostToGo"]

FloatArray = NDArray[np.float64]
D_MAX, PHI_MAX = 0.25, 1.5


class CostToGo:
    """V_{H-1} on the grid per preference, and its interpolation at next-state means."""

    def __init__(self, controller: Controller, horizon: int, n: int) -> None:
        if horizon < 2 or n < 2:
            raise ValueError(f"CostToGo needs horizon >= 2 and n >= 2, got {horizon}, {n}")
        self.controller = controller
        self.horizon = horizon
        self.d = np.linspace(-D_MAX, D_MAX, n)
        self.phi = np.linspace(-PHI_MAX, PHI_MAX, n)
        dd, pp = np.meshgrid(self.d, self.phi, indexing="ij")
        self.grid = np.stack([dd.ravel(), pp.ravel()], axis=-1)  # (S, 2), d-major
        self._cache: dict[Preference, FloatArray] = {}
        mu = controller.environment_model.mean(self.grid, controller.actions)  # (S, M, 2)
        self._index, self._weight = self._bilinear(mu)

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

    def values(self, preference: Preference) -> FloatArray:
        """V_{H-1} on the grid (S,) for a preference (computed once, then cached)."""
        if preference not in self._cache:
            ctrl = self.controller
            _, _, terms = ctrl._loss_terms(self.grid)  # the stage loss l(x, u), (S, M)
            log_q, _ = ctrl._constrained(ctrl._log_q_u[preference], self.grid, None)
            V, _ = backward_recursion(log_q, terms.loss, self._index, self._weight,
                                      self.horizon - 1)  # (Eq. backward)
            self._cache[preference] = V
        return self._cache[preference]

    def expected(self, x: FloatArray, preference: Preference) -> FloatArray:
        """E_p[V_{H-1}(X')] for states x (N, 2) and every action, (N, M)."""
        mu = self.controller.environment_model.mean(x, self.controller.actions)  # (N, M, 2)
        index, weight = self._bilinear(mu)
        V = self.values(preference)
        return np.asarray(np.sum(weight * V[index], axis=-1), dtype=np.float64)
