"""The agent's state cost c(x) = c_err(x) + c_barrier(x) (Sec. "Control Pipeline")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LaneCost:
    """Lane-keeping cost with a soft barrier on the lateral deviation.

    Attributes
    ----------
    d_scale : float
        Lateral deviation scale, m (half a lane).
    phi_scale : float
        Heading error scale, rad.
    gamma_d, gamma_phi, gamma_c : float
        Weights of d_bar^2, phi_bar^2 and the cross term d_bar phi_bar.
    gamma_barrier : float
        Barrier gain.
    beta : float
        Barrier sharpness.
    d_th : float
        Barrier threshold on |d_bar| (normalized lateral deviation).
    """

    d_scale: float = 0.105
    phi_scale: float = 0.4
    gamma_d: float = 7.0
    gamma_phi: float = 2.0
    gamma_c: float = 2.5
    gamma_barrier: float = 20.0
    beta: float = 10.0
    d_th: float = 0.8

    def error(self, x: FloatArray) -> FloatArray:
        """c_err = gamma_d d_bar^2 + gamma_phi phi_bar^2 + gamma_c d_bar phi_bar (Sec. IV-B)."""
        d_bar = x[..., 0] / self.d_scale
        phi_bar = x[..., 1] / self.phi_scale
        return np.asarray(
            self.gamma_d * d_bar**2 + self.gamma_phi * phi_bar**2 + self.gamma_c * d_bar * phi_bar,
            dtype=np.float64,
        )

    def barrier(self, x: FloatArray) -> FloatArray:
        """c_barrier = gamma_barrier ((1/beta) log(1 + exp(beta(|d_bar| - d_th))))^2."""
        d_bar = x[..., 0] / self.d_scale
        # log(1 + e^z) as logaddexp(0, z): exact and overflow-free.
        softplus = np.logaddexp(0.0, self.beta * (np.abs(d_bar) - self.d_th)) / self.beta
        return np.asarray(self.gamma_barrier * softplus**2, dtype=np.float64)

    def __call__(self, x: FloatArray) -> FloatArray:
        """c(x) = c_err(x) + c_barrier(x), vectorized over leading axes."""
        return np.asarray(self.error(x) + self.barrier(x), dtype=np.float64)

    def barrier_active(self, x: FloatArray) -> NDArray[np.bool_]:
        """The authors' barrier flag: |d_bar| > d_th."""
        return np.asarray(np.abs(x[..., 0] / self.d_scale) > self.d_th, dtype=np.bool_)
