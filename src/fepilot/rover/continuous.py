"""The rover's integrated policy over continuous actions, and Langevin sampling of it.

On the box U = [0, v_max] x [-omega_max, omega_max] the integrated policy is the density
pi*(u|x) ∝ exp(-Phi(x, u)), Phi(x, u) = l~(x, u) - log q(u|x) (Remark on Langevin dynamics),
with q(u|x) the Gaussian N(u_ref, diag(sigma_v, sigma_omega)^2) truncated to the box: its
normalizer does not depend on u, so it is dropped (for ``none``, q is uniform and log q = 0).

grad_u Phi is analytic. With the exact unicycle mu_p(x, u) (``kinematics``), the affine
regression mu_q(x, u) = A_x x + A_u u + b (``model``) and D = mu_p - mu_q,
  l~ = KL + E_p[c(X')],  KL = |D|^2 / (2 sigma_q^2) + const,
  grad_u KL = (J_p - A_u)^T D / sigma_q^2,  grad_u E_p[c] = J_p^T E_p[grad c(X')],
  grad_u (-log q) = Sigma_u^-1 (u - u_ref),
where J_p = d mu_p / d u. With h = omega dt / 2 and d' = d + v dt sinc(h) sin(phi + h),
phi' = phi + omega dt:
  d d'/d v = dt sinc(h) sin(phi + h),
  d d'/d omega = v dt^2 / 2 (sinc'(h) sin(phi + h) + sinc(h) cos(phi + h)),
  d phi'/d v = 0,  d phi'/d omega = dt.

The progress action cost c_u = -gamma_progress min(v, v_ref) / v_ref of ``RoverParams`` is
included (gradient -gamma_progress / v_ref below v_ref, 0 above); a custom action cost, known on
the grid alone, is refused. The box contains actions the wheels cannot produce (the grid's
feasibility filter drops them); as the issue asks, this module samples the whole box U. The
models and parameters of a
:class:`~fepilot.rover.controller.Controller` are only read.

Shapes: x (2,) or (S, 2) states; u (..., C, 2) actions, C per state (chains or grid points).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit, logsumexp

from fepilot.core.langevin import LangevinConfig, LangevinResult, langevin_sample
from fepilot.rover.cost import LaneCost
from fepilot.rover.preferences import Preference, u_ref_of

if TYPE_CHECKING:
    from fepilot.rover.controller import Controller

FloatArray = NDArray[np.float64]
PICKS: tuple[str, ...] = ("mode", "sample")


def _sinc_and_derivative(h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """sinc(h) = sin(h)/h and its derivative (h cos h - sin h)/h^2, stable at h = 0."""
    small = np.abs(h) < 1e-2
    hs = np.where(small, 1.0, h)  # avoid 0/0 where the series is used
    exact = (hs * np.cos(hs) - np.sin(hs)) / (hs * hs)
    h2 = h * h  # (products, not float powers: those are slow)
    series = h * (-1.0 / 3.0 + h2 * (1.0 / 30.0 - h2 / 840.0))  # Taylor series of sinc'(h)
    return np.sinc(h / np.pi), np.where(small, series, exact)


def lane_cost_and_gradient(cost: LaneCost, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """c(x) and grad_x c(x) of the lane cost c = c_err + c_barrier, (..., 2) -> (...), (..., 2)."""
    d_bar = x[..., 0] / cost.d_scale
    phi_bar = x[..., 1] / cost.phi_scale
    # c_err = gamma_d d_bar^2 + gamma_phi phi_bar^2 + gamma_c d_bar phi_bar (Sec. IV-B)
    c = cost.gamma_d * d_bar * d_bar + cost.gamma_phi * phi_bar * phi_bar
    c = c + cost.gamma_c * d_bar * phi_bar
    dc_dd = (2.0 * cost.gamma_d * d_bar + cost.gamma_c * phi_bar) / cost.d_scale
    dc_dphi = (2.0 * cost.gamma_phi * phi_bar + cost.gamma_c * d_bar) / cost.phi_scale
    # c_barrier = gamma_b s^2, s = softplus(z) / beta, z = beta (|d_bar| - d_th); ds/dz = expit/beta
    z = cost.beta * (np.abs(d_bar) - cost.d_th)
    s = np.logaddexp(0.0, z) / cost.beta
    c = c + cost.gamma_barrier * s * s
    dc_dd = dc_dd + 2.0 * cost.gamma_barrier * s * expit(z) * np.sign(d_bar) / cost.d_scale
    return np.asarray(c, dtype=np.float64), np.stack([dc_dd, dc_dphi], axis=-1)


def lane_cost_gradient(cost: LaneCost, x: FloatArray) -> FloatArray:
    """grad_x c(x) of the lane cost, (..., 2) -> (..., 2)."""
    return lane_cost_and_gradient(cost, x)[1]


@lru_cache(maxsize=8)
def _standard_normal_rule(order: int) -> tuple[FloatArray, FloatArray]:
    """Tensor Gauss-Hermite nodes (K^2, 2) and weights (K^2,) for E over N(0, I_2)."""
    t, w = np.polynomial.hermite.hermgauss(order)
    nodes_1d, weights_1d = np.sqrt(2.0) * t, w / np.sqrt(np.pi)  # x = sqrt(2) t
    A, B = np.meshgrid(nodes_1d, nodes_1d, indexing="ij")
    WA, WB = np.meshgrid(weights_1d, weights_1d, indexing="ij")
    return np.stack([A.ravel(), B.ravel()], axis=-1), (WA * WB).ravel()


@dataclass(frozen=True)
class RoverPotential:
    """Phi(x, u) = l~(x, u) - log q(u|x) on the action box, for fixed state(s) and preference(s).

    Build it with :meth:`from_controller`. Attributes mirror the controller's parameters.
    ``prior_weight`` is 1 where q is the Gaussian around ``u_ref`` and 0 where it is uniform.
    """

    x: FloatArray  # (2,) or (S, 2) lane poses [d, phi]
    u_ref: FloatArray  # (2,) or (S, 2)
    prior_weight: FloatArray  # () or (S,)
    sigma_u: FloatArray  # (2,) = (sigma_v, sigma_omega)
    dt: float  # control period of mu_p, s
    sigma_p: float
    sigma_q: float
    A_x: FloatArray  # (2, 2) state part of the regression
    A_u: FloatArray  # (2, 2) action part of the regression
    b_q: FloatArray  # (2,) intercept plus the dt feature
    cost: LaneCost
    expectation: str
    gh_order: int
    lower: FloatArray  # (2,) = (0, -omega_max)
    upper: FloatArray  # (2,) = (v_max, omega_max)
    gamma_progress: float = 0.0  # action cost c_u = -gamma_progress min(v, v_ref) / v_ref
    v_ref: float = 0.2  # m/s, the cruise speed of that action cost

    @classmethod
    def from_controller(
        cls,
        controller: Controller,
        x: ArrayLike,
        preference: Preference | str | Sequence[Preference | str],
    ) -> RoverPotential:
        """Phi for state x (2,) or states (S, 2) and one preference or one per state."""
        p = controller.params
        xs = np.asarray(x, dtype=np.float64)
        if xs.shape[-1:] != (2,) or xs.ndim not in (1, 2) or not np.all(np.isfinite(xs)):
            raise ValueError(f"x must be a finite (2,) or (S, 2) array [d, phi], got {xs.shape}")
        if isinstance(preference, (str, Preference)):
            prefs = [Preference.parse(preference)] * (len(xs) if xs.ndim == 2 else 1)
        else:
            prefs = [Preference.parse(q) for q in preference]
            if xs.ndim != 2 or len(prefs) != len(xs):
                raise ValueError(f"got {len(prefs)} preferences for states of shape {xs.shape}")
        u_ref = np.array([u_ref_of(q, p.v_ref, p.omega_ref) for q in prefs])
        weight = np.array([0.0 if q is Preference.NONE else 1.0 for q in prefs])
        if xs.ndim == 1:
            u_ref, weight = u_ref[0], weight[0]
        gamma = float(getattr(p, "gamma_progress", 0.0))
        progress = -gamma * np.minimum(controller.actions[:, 0], p.v_ref) / p.v_ref
        if not np.allclose(controller.action_cost_values, progress, rtol=0.0, atol=1e-12):
            raise ValueError("continuous actions support the progress action cost c_u = "
                             "-gamma_progress min(v, v_ref) / v_ref only; a custom action cost "
                             "is known on the grid alone")
        cost = controller.cost
        if not isinstance(cost, LaneCost):
            raise ValueError(f"continuous actions need the LaneCost, got {type(cost).__name__}")
        gm = controller.generative_model
        coef = np.asarray(gm.coef, dtype=np.float64)
        return cls(
            x=xs, u_ref=u_ref, prior_weight=np.asarray(weight, dtype=np.float64),
            sigma_u=np.array([p.sigma_v, p.sigma_omega]), dt=controller.environment_model.dt,
            sigma_p=p.sigma_p, sigma_q=p.sigma_q, A_x=coef[:, 0:2], A_u=coef[:, 2:4],
            b_q=np.asarray(gm.dt * coef[:, 4] + gm.intercept, dtype=np.float64), cost=cost,
            expectation=p.expectation, gh_order=p.gh_order,
            lower=np.array([0.0, -p.omega_max]), upper=np.array([p.v_max, p.omega_max]),
            gamma_progress=gamma, v_ref=p.v_ref,
        )

    def _state(self) -> FloatArray:
        """x broadcastable against u (..., C, 2)."""
        return self.x[..., None, :] if self.x.ndim == 2 else self.x

    def _mu_p_parts(self, u: FloatArray) -> tuple[FloatArray, ...]:
        """d', phi' and the non-constant Jacobian entries d d'/d v, d d'/d omega."""
        x = self._state()
        d, phi = x[..., 0], x[..., 1]
        v, omega = u[..., 0], u[..., 1]
        h = 0.5 * omega * self.dt
        sc, dsc = _sinc_and_derivative(h)
        s, c = np.sin(phi + h), np.cos(phi + h)
        d_next = d + v * self.dt * sc * s  # d' = d + v dt sinc(h) sin(phi + h) (kinematics)
        phi_next = phi + omega * self.dt  # phi' = phi + omega dt
        dd_dv = self.dt * sc * s
        dd_dw = v * self.dt * (0.5 * self.dt) * (dsc * s + sc * c)
        return d_next, np.broadcast_to(phi_next, d_next.shape), dd_dv, dd_dw

    def mu_p(self, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The exact unicycle mean mu_p (..., C, 2) and its Jacobian d mu_p / d u (..., C, 2, 2)."""
        d_next, phi_next, dd_dv, dd_dw = self._mu_p_parts(np.asarray(u, dtype=np.float64))
        J = np.zeros((*d_next.shape, 2, 2))
        J[..., 0, 0], J[..., 0, 1], J[..., 1, 1] = dd_dv, dd_dw, self.dt  # d phi'/d v = 0
        return np.stack([d_next, phi_next], axis=-1), J

    def mu_q(self, u: ArrayLike) -> FloatArray:
        """The regression mean mu_q = A_x x + A_u u + b, (..., C, 2)."""
        u = np.asarray(u, dtype=np.float64)
        return np.asarray(self._state() @ self.A_x.T + u @ self.A_u.T + self.b_q, dtype=np.float64)

    def phi_and_grad(self, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Phi(x, u) (..., C) and grad_u Phi (..., C, 2)."""
        u = np.asarray(u, dtype=np.float64)
        d_next, phi_next, dd_dv, dd_dw = self._mu_p_parts(u)
        mu_p = np.stack([d_next, phi_next], axis=-1)
        D = mu_p - self.mu_q(u)
        D0, D1 = D[..., 0], D[..., 1]
        ratio = (self.sigma_p / self.sigma_q) ** 2
        # KL(N(mu_p, s_p^2 I) || N(mu_q, s_q^2 I)) = 0.5 [2 r + |D|^2 / s_q^2 - 2 - 2 log r]
        kl = 0.5 * (2.0 * ratio + (D0 * D0 + D1 * D1) / self.sigma_q**2 - 2.0 - 2.0 * np.log(ratio))
        A, dt, s2 = self.A_u, self.dt, self.sigma_q**2
        # grad KL = (J_p - A_u)^T D / s_q^2, J_p = [[dd_dv, dd_dw], [0, dt]]
        g_v = ((dd_dv - A[0, 0]) * D0 - A[1, 0] * D1) / s2
        g_w = ((dd_dw - A[0, 1]) * D0 + (dt - A[1, 1]) * D1) / s2
        if self.expectation == "mean":
            ec, g_c = lane_cost_and_gradient(self.cost, mu_p)  # c(mu_p), the authors' reading
        else:
            nodes, weights = _standard_normal_rule(self.gh_order)
            pts = mu_p[..., None, :] + self.sigma_p * nodes  # X' = mu_p + sigma_p z, (..., K^2, 2)
            c_k, g_k = lane_cost_and_gradient(self.cost, pts)
            ec = c_k @ weights  # E_p[c(X')] by Gauss-Hermite (Eq. twisted_cost)
            g_c = np.einsum("...kj,k->...j", g_k, weights)  # E_p[grad c(X')]
        # grad E_p[c] = J_p^T E_p[grad c], the chain rule through mu_p
        g_v = g_v + dd_dv * g_c[..., 0]
        g_w = g_w + dd_dw * g_c[..., 0] + dt * g_c[..., 1]
        w = self.prior_weight[..., None] if self.prior_weight.ndim else self.prior_weight
        ur = self.u_ref[..., None, :] if self.u_ref.ndim == 2 else self.u_ref
        zv = (u[..., 0] - ur[..., 0]) / self.sigma_u[0]
        zw = (u[..., 1] - ur[..., 1]) / self.sigma_u[1]
        neg_log_q = 0.5 * w * (zv * zv + zw * zw)  # -log q(u|x) + const (truncated Gaussian)
        g_v = g_v + w * zv / self.sigma_u[0]  # grad -log q = Sigma_u^-1 (u - u_ref)
        g_w = g_w + w * zw / self.sigma_u[1]
        if self.gamma_progress:
            slow = u[..., 0] < self.v_ref
            # c_u = -gamma_progress min(v, v_ref) / v_ref, the progress reward (a kink at v_ref)
            ec = ec - self.gamma_progress * np.minimum(u[..., 0], self.v_ref) / self.v_ref
            g_v = g_v - np.where(slow, self.gamma_progress / self.v_ref, 0.0)
        phi = kl + ec + neg_log_q  # Phi = l~ - log q (Remark on Langevin dynamics)
        return np.asarray(phi, dtype=np.float64), np.stack([g_v, g_w], axis=-1)

    def __call__(self, u: ArrayLike) -> FloatArray:
        """Phi(x, u), (..., C, 2) -> (..., C)."""
        return self.phi_and_grad(u)[0]

    def grad(self, u: ArrayLike) -> FloatArray:
        """grad_u Phi(x, u), (..., C, 2) -> (..., C, 2)."""
        return self.phi_and_grad(u)[1]

    # --- the exact density, by fine numerical integration ------------------------------------
    def cell_log_masses(self, n_v: int, n_omega: int, sub: int = 8) -> FloatArray:
        """log of the unnormalized mass of exp(-Phi) in each of n_v x n_omega equal cells.

        Midpoint rule on ``sub`` x ``sub`` points per cell; returns (..., n_v, n_omega).
        """
        lo, hi = self.lower, self.upper
        fv = lo[0] + (hi[0] - lo[0]) * (np.arange(n_v * sub) + 0.5) / (n_v * sub)
        fw = lo[1] + (hi[1] - lo[1]) * (np.arange(n_omega * sub) + 0.5) / (n_omega * sub)
        V, W = np.meshgrid(fv, fw, indexing="ij")
        pts = np.stack([V.ravel(), W.ravel()], axis=-1)
        if self.x.ndim == 2:
            pts = np.broadcast_to(pts, (len(self.x), *pts.shape))
        area = float(np.prod(hi - lo)) / (n_v * sub * n_omega * sub)
        logp = -self(pts).reshape(*pts.shape[:-2], n_v, sub, n_omega, sub) + math.log(area)
        return np.asarray(logsumexp(logp, axis=(-3, -1)), dtype=np.float64)

    def log_normalizer(self, resolution: int = 400) -> FloatArray:
        """log of the integral of exp(-Phi) over the box (midpoint rule), (...)."""
        cells = self.cell_log_masses(resolution, resolution, sub=1)
        return np.asarray(logsumexp(cells, axis=(-2, -1)), dtype=np.float64)

    def bin_probabilities(self, n_v: int, n_omega: int, sub: int = 8) -> FloatArray:
        """pi*(u|x) integrated over n_v x n_omega equal bins of the box, (..., n_v, n_omega)."""
        cells = self.cell_log_masses(n_v, n_omega, sub)
        total = logsumexp(cells, axis=(-2, -1), keepdims=True)
        return np.asarray(np.exp(cells - total), dtype=np.float64)

    def log_density(self, u: ArrayLike, resolution: int = 400) -> FloatArray:
        """The normalized log pi*(u|x) on the box, (..., C)."""
        log_Z = self.log_normalizer(resolution)
        return np.asarray(self(u) * -1.0 - (log_Z[..., None] if np.ndim(log_Z) else log_Z))

    def histogram(self, samples: ArrayLike, n_v: int, n_omega: int) -> FloatArray:
        """Empirical bin frequencies of samples (n, 2) on the same bins, (n_v, n_omega)."""
        s = np.asarray(samples, dtype=np.float64).reshape(-1, 2)
        H, _, _ = np.histogram2d(
            s[:, 0], s[:, 1], bins=(n_v, n_omega),
            range=((self.lower[0], self.upper[0]), (self.lower[1], self.upper[1])),
        )
        return np.asarray(H / max(len(s), 1), dtype=np.float64)


def langevin_config(controller: Controller) -> LangevinConfig:
    """The sampler settings of a controller's parameters.

    Reads the ``langevin_method, langevin_step, langevin_steps, langevin_burn_in,
    langevin_chains`` fields of ``RoverParams`` (the defaults of :class:`LangevinConfig` for any
    that a parameter set lacks); every chain keeps only its last state (``thin = steps``).
    """
    p = controller.params
    defaults = LangevinConfig()
    steps = getattr(p, "langevin_steps", defaults.steps)
    return LangevinConfig(
        method=getattr(p, "langevin_method", defaults.method),
        step=getattr(p, "langevin_step", defaults.step),
        steps=steps,
        burn_in=getattr(p, "langevin_burn_in", defaults.burn_in),
        thin=steps,
        chains=getattr(p, "langevin_chains", defaults.chains),
    )


def langevin_run(
    controller: Controller,
    x: ArrayLike,
    preference: Preference | str,
    rng: np.random.Generator,
    config: LangevinConfig | None = None,
    chains: int | None = None,
) -> LangevinResult:
    """Run the chains on pi*(u|x) of one state (Stop included: this is the policy, not the
    command). ``chains`` overrides ``config.chains``."""
    cfg = config if config is not None else langevin_config(controller)
    pot = RoverPotential.from_controller(controller, x, preference)
    if pot.x.ndim != 1:
        raise ValueError("langevin_run takes one state (2,)")
    n_chains = cfg.chains if chains is None else int(chains)
    if n_chains < 1:
        raise ValueError(f"chains must be >= 1, got {n_chains}")
    if n_chains != cfg.chains:
        cfg = dataclasses.replace(cfg, chains=n_chains)
    return langevin_sample(pot, None, pot.lower, pot.upper, rng, cfg, phi_and_grad=pot.phi_and_grad)


def langevin_actions(
    controller: Controller,
    x: ArrayLike,
    preference: Preference | str,
    n: int,
    rng: np.random.Generator,
    config: LangevinConfig | None = None,
) -> FloatArray:
    """n actions (n, 2) drawn from the continuous pi*(u|x) by Langevin chains.

    Runs ceil(n / K) chains (K = ``config.kept``, so ``config.chains`` is not used) and returns
    the first n of their kept states. Stop bypasses the policy: n rows of exactly (0, 0).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    pref = Preference.parse(preference)
    if pref is Preference.STOP:
        RoverPotential.from_controller(controller, x, pref)  # still validate the state
        return np.zeros((int(n), 2))
    cfg = config if config is not None else langevin_config(controller)
    res = langevin_run(controller, x, pref, rng, cfg, chains=-(-int(n) // cfg.kept))
    return np.asarray(res.flat()[: int(n)], dtype=np.float64)


def pick_action(result: LangevinResult, rule: str = "mode") -> tuple[float, float]:
    """The command from a run: ``"mode"`` = the kept sample of highest density (the continuous
    analogue of the paper's argmax), ``"sample"`` = the last state of the first chain (a draw
    from pi*)."""
    if rule == "mode":
        u = result.mode()
    elif rule == "sample":
        u = result.final[..., 0, :]
    else:
        raise ValueError(f"pick rule must be one of {PICKS}, got {rule!r}")
    return (float(u[0]), float(u[1]))


def langevin_act_batch(
    controller: Controller,
    states: ArrayLike,
    preferences: Preference | str | Sequence[Preference | str],
    rng: np.random.Generator,
    config: LangevinConfig | None = None,
    pick: str = "mode",
) -> FloatArray:
    """Commands (N, 2) for N states at once, every state's chains run in one batch.

    ``pick`` as in :func:`pick_action`; Stop rows are exactly (0, 0).
    """
    if pick not in PICKS:
        raise ValueError(f"pick rule must be one of {PICKS}, got {pick!r}")
    cfg = config if config is not None else langevin_config(controller)
    pot = RoverPotential.from_controller(controller, states, preferences)
    if pot.x.ndim != 2:
        raise ValueError("langevin_act_batch takes states (N, 2)")
    res = langevin_sample(pot, None, pot.lower, pot.upper, rng, cfg, batch_shape=(len(pot.x),),
                          phi_and_grad=pot.phi_and_grad)
    u = res.mode() if pick == "mode" else res.final[:, 0, :]
    if isinstance(preferences, (str, Preference)):
        stop = np.full(len(pot.x), Preference.parse(preferences) is Preference.STOP)
    else:
        stop = np.array([Preference.parse(q) is Preference.STOP for q in preferences])
    u = np.where(stop[:, None], 0.0, u)  # Stop bypasses the policy
    return np.asarray(u, dtype=np.float64)
