"""The rover's combined loss as a quadratic form in five state features (a fast, exact path).

With h = omega dt / 2 and r(u) = v dt sinc(h), the exact unicycle (kinematics.py) is
    d'   = d + r sin(phi + h) = d + r cos(h) sin(phi) + r sin(h) cos(phi),
    phi' = phi + omega dt,
so mu_p, mu_q (affine regression) and their difference are *linear* in the features
f(x) = [1, d, phi, sin phi, cos phi] with per-action coefficients. The KL term
||mu_p - mu_q||^2 / (2 sigma_q^2) (+ a constant) and c_err(mu_p) are then quadratic forms in f:
    KL + c_err = g(x) . W[:, u],   g(x) = [f_i f_j for i <= j]  (15 features),
and d'/d_scale = g(x) . A[:, u] (g contains f itself, since f_0 = 1). One state costs a single
(15,) x (15, 2M) product; N states a single (N, 15) x (15, 2M) matrix product. Only the barrier
term, non-polynomial, is evaluated elementwise. This is algebra, not an approximation: the
results equal the direct evaluation up to floating-point rounding.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fepilot.rover.cost import LaneCost
from fepilot.rover.model import LinearStateModel

FloatArray = NDArray[np.float64]

_I, _J = np.triu_indices(5)
#: The index pairs (i, j), i <= j, of the 15 features, in the order of ``state_features``.
PAIRS: tuple[tuple[int, int], ...] = tuple(zip(_I.tolist(), _J.tolist(), strict=True))


def state_features(x: FloatArray) -> FloatArray:
    """g(x), (N, 2) -> (N, 15): products f_i f_j (i <= j) of f = [1, d, phi, sin phi, cos phi]."""
    d, phi = x[..., 0], x[..., 1]
    f = np.stack([np.ones_like(d), d, phi, np.sin(phi), np.cos(phi)], axis=-1)
    return np.asarray(f[..., _I] * f[..., _J], dtype=np.float64)


class QuadraticLoss:
    """Precomputed per-action coefficients of KL + c_err and of d'/d_scale.

    Parameters
    ----------
    actions : array (M, 2)
    dt : float
    model : LinearStateModel
        The generative state model (mu_q).
    cost : LaneCost
    sigma_p, sigma_q : float
        Standard deviations of p and q.
    """

    def __init__(
        self,
        actions: FloatArray,
        dt: float,
        model: LinearStateModel,
        cost: LaneCost,
        sigma_p: float,
        sigma_q: float,
    ) -> None:
        v, omega = actions[:, 0], actions[:, 1]
        M = len(actions)
        h = 0.5 * omega * dt
        r = v * dt * np.sinc(h / np.pi)
        zeros, ones = np.zeros(M), np.ones(M)
        # Rows: coefficients of f = [1, d, phi, sin phi, cos phi], one column per action.
        a = np.stack([zeros, ones, zeros, r * np.cos(h), r * np.sin(h)])  # d' (exact unicycle)
        b = np.stack([omega * dt, zeros, ones, zeros, zeros])  # phi' = phi + omega dt
        A_x, A_u, a_dt = model.coef[:, 0:2], model.coef[:, 2:4], model.coef[:, 4]
        from_u = actions @ A_u.T + (dt * a_dt + model.intercept)  # (M, 2)
        q_d = np.stack([from_u[:, 0], A_x[0, 0] * ones, A_x[0, 1] * ones, zeros, zeros])
        q_phi = np.stack([from_u[:, 1], A_x[1, 0] * ones, A_x[1, 1] * ones, zeros, zeros])
        e_d, e_phi = a - q_d, b - q_phi  # mu_p - mu_q, linear in f
        ds, ps = cost.d_scale, cost.phi_scale

        def outer(p: FloatArray, q: FloatArray) -> FloatArray:  # (5, M) x (5, M) -> (5, 5, M)
            return np.asarray(p[:, None, :] * q[None, :, :], dtype=np.float64)

        Q = (outer(e_d, e_d) + outer(e_phi, e_phi)) / (2.0 * sigma_q**2)  # KL, isotropic
        Q += cost.gamma_d / ds**2 * outer(a, a) + cost.gamma_phi / ps**2 * outer(b, b)
        cross = outer(a, b)
        Q += cost.gamma_c / (ds * ps) * 0.5 * (cross + cross.transpose(1, 0, 2))  # c_err(mu_p)
        # Fold the symmetric 5x5 form onto the 15 products f_i f_j, i <= j.
        W = Q[_I, _J] * np.where(_I == _J, 1.0, 2.0)[:, None]
        ratio = (sigma_p / sigma_q) ** 2
        W[0] += 0.5 * (2 * ratio - 2 - 2 * np.log(ratio))  # the KL constant (0 if sigmas equal)
        # d'/d_scale is linear in f; g holds f in the columns (0, j) since f_0 = 1.
        A = np.zeros((15, M))
        A[:5] = a * (cost.beta / ds)  # beta d'/d_scale: the barrier's argument, scaled
        self.M = M
        self.coef = np.ascontiguousarray(np.concatenate([W, A], axis=1))  # (15, 2M)
        self.cost = cost

    def loss(self, g: FloatArray) -> FloatArray:
        """l~ at the predicted mean for features g (..., 15) -> (..., M)."""
        out = g @ self.coef
        quad, beta_d_bar = out[..., : self.M], out[..., self.M :]
        c = self.cost
        z = np.abs(beta_d_bar)
        z -= c.beta * c.d_th  # z = beta (|d_bar| - d_th)
        if z.size <= 4096:  # one state: a single ufunc call is cheapest
            np.logaddexp(0.0, z, out=z)  # softplus, overflow-free
        else:  # many states: the SIMD-friendly form is faster per element
            # softplus(z) = max(z, 0) + log(1 + exp(-|z|)); absolute error <= 1e-16.
            t = np.abs(z)
            np.negative(t, out=t)
            np.exp(t, out=t)
            t += 1.0
            np.log(t, out=t)
            np.maximum(z, 0.0, out=z)
            z += t
        z *= z
        z *= c.gamma_barrier / c.beta**2
        z += quad
        return z
