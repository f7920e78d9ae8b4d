"""The integrated controller of the lane-following rover.

Ties the rover's models to the core: for a lane pose x = (d, phi) and a preference, it builds
q(u|x) (preference model), mu_p (unicycle), mu_q (learned regression), the combined loss
l~(x, u) (Eq. twisted_cost) and the integrated policy pi*(u|x) (Eq. optimal_integrated_policy),
then picks an action (argmax, as in the paper, or a random draw).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.constraints import (
    cbf_satisfied,
    constrain_log_prior,
    gaussian_interval_probability,
)
from fepilot.core.loss import LossTerms, combined_loss, combined_loss_cov
from fepilot.core.policy import integrated_policy
from fepilot.core.protocols import ActionCost
from fepilot.core.sampling import argmax_index, sample_index
from fepilot.rover.continuous import (
    langevin_act_batch,
    langevin_actions,
    langevin_config,
    langevin_run,
    pick_action,
)
from fepilot.rover.cost import LaneCost
from fepilot.rover.env_model import EnvContext, LearnableLaneModel
from fepilot.rover.gap import GapCost, Obstacle
from fepilot.rover.grid import DiffDriveLimits, action_grid
from fepilot.rover.kinematics import UnicycleLaneModel
from fepilot.rover.lookahead import CostToGo
from fepilot.rover.model import LinearStateModel
from fepilot.rover.params import RoverParams, load_preset
from fepilot.rover.preference_model import TruncatedGaussianPreference
from fepilot.rover.preferences import Preference, u_ref_of
from fepilot.rover.quadratic import PAIRS, QuadraticLoss, state_features

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RoverPolicy:
    """pi*(u|x) for one state and preference, with every term that built it.

    Attributes
    ----------
    actions : array (M, 2)
        The action set (v, omega).
    log_q_u : array (M,)
        log q(u|x).
    mu_p, mu_q : array (M, 2)
        Means of the environment and generative state models.
    kl, expected_cost, action_cost, loss : array (M,)
        The terms of l~(x, u) and their sum.
    log_probs : array (M,)
        log pi*(u|x).
    log_Z : float
        log of the normalizer; the free energy is -log Z (Lemma 1 iii).
    index : int
        Index of the chosen action (-1 when Stop bypassed the policy).
    chosen : (float, float)
        The command (v, omega) sent to the robot.
    barrier : bool
        The authors' barrier flag for the next state predicted under u_ref.
    u_ref : array (2,)
    preference : Preference
    bypassed : bool
        True for Stop: the policy is computed for display but (0, 0) is sent.
    cbf_fallback : bool
        With a hard safety constraint: no action satisfied it, the safest one was kept.
    """

    actions: FloatArray
    log_q_u: FloatArray
    mu_p: FloatArray
    mu_q: FloatArray
    kl: FloatArray
    expected_cost: FloatArray
    action_cost: FloatArray
    loss: FloatArray
    log_probs: FloatArray
    log_Z: float
    index: int
    chosen: tuple[float, float]
    barrier: bool
    u_ref: FloatArray
    preference: Preference
    bypassed: bool
    cbf_fallback: bool = False

    @property
    def probs(self) -> FloatArray:
        """pi*(u|x), (M,)."""
        return np.asarray(np.exp(self.log_probs), dtype=np.float64)

    @property
    def M(self) -> int:
        """Number of actions."""
        return int(self.actions.shape[0])

    @property
    def Z(self) -> float:
        """The normalizer Z = E_q[exp(-l~)]."""
        return float(np.exp(self.log_Z))

    @property
    def free_energy(self) -> float:
        """The optimal value -log Z of Problem 1 (Lemma 1 iii)."""
        return float(-self.log_Z)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (the ``fepilot policy --json`` layout)."""
        probs = self.probs
        return {
            "preference": self.preference.value,
            "u_ref": {"v": float(self.u_ref[0]), "omega": float(self.u_ref[1])},
            "M": self.M,
            "Z": self.Z,
            "log_Z": self.log_Z,
            "free_energy": self.free_energy,
            "bypassed": self.bypassed,
            "barrier": self.barrier,
            "chosen": {"v": self.chosen[0], "omega": self.chosen[1]},
            "actions": [
                {
                    "v": float(self.actions[i, 0]),
                    "omega": float(self.actions[i, 1]),
                    "prob": float(probs[i]),
                    "log_q_u": (float(self.log_q_u[i]) if math.isfinite(self.log_q_u[i])
                                else None),  # None: excluded by a hard constraint
                    "mu_p": [float(self.mu_p[i, 0]), float(self.mu_p[i, 1])],
                    "mu_q": [float(self.mu_q[i, 0]), float(self.mu_q[i, 1])],
                    "kl": float(self.kl[i]),
                    "expected_cost": float(self.expected_cost[i]),
                    "action_cost": float(self.action_cost[i]),
                    "loss": float(self.loss[i]),
                }
                for i in range(self.M)
            ],
        }


def _check_states(x: ArrayLike, batch: bool) -> FloatArray:
    if not batch and type(x) is np.ndarray and x.shape == (2,) and x.dtype == np.float64:
        if math.isfinite(x[0]) and math.isfinite(x[1]):  # the common case, kept cheap
            return x
    arr = np.asarray(x, dtype=np.float64)
    want = "(N, 2)" if batch else "(2,)"
    if (batch and (arr.ndim != 2 or arr.shape[1] != 2)) or (not batch and arr.shape != (2,)):
        raise ValueError(f"state must have shape {want} = [d, phi], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"state must be finite, got {arr.tolist()}")
    return arr


class Controller:
    """The free-energy integrated controller of the rover.

    Parameters
    ----------
    params : RoverParams
        The configuration (see the presets).
    model : LinearStateModel, optional
        The generative state model; default: the file named by ``params.model``.
    action_cost : callable, optional
        c_u(u): (M, 2) -> (M,); zero when omitted (as in the paper's experiments). It is added
        to the progress reward -gamma_progress min(v, v_ref) / v_ref (zero by default).
    seed : int, optional
        Seed of the generator used by ``sampler="random"`` when ``act`` gets no ``rng``.
    environment_model : UnicycleLaneModel or LearnableLaneModel, optional
        p(x'|x,u). Default: the exact unicycle with isotropic ``sigma_p`` (the paper). A
        :class:`~fepilot.rover.env_model.LearnableLaneModel` brings its predictive mean and full
        covariance, and the exploration term ``-explore * IG`` (docs/learning.md); the policy
        then also depends on the context (previous command, road curvature) passed to
        :meth:`act` and :meth:`policy`.
    """

    def __init__(
        self,
        params: RoverParams,
        model: LinearStateModel | None = None,
        action_cost: ActionCost | None = None,
        seed: int | None = None,
        environment_model: UnicycleLaneModel | LearnableLaneModel | None = None,
    ) -> None:
        self.params = params
        p = params
        limits = (
            DiffDriveLimits(p.wheel_base, p.wheel_speed_max, p.wheel_deadband,
                            p.wheel_limit_inclusive)
            if p.feasibility_filter
            else None
        )
        self.actions: FloatArray = action_grid(
            p.v_max, p.omega_max, p.M_v, p.M_omega, p.grid_endpoint, limits
        )
        self.environment_model: UnicycleLaneModel | LearnableLaneModel = (
            environment_model if environment_model is not None
            else UnicycleLaneModel(p.dt, p.sigma_p, curvature=p.preview))
        #: Whether p(x'|x,u) is learnable (a predictive covariance, a context).
        self.learnable = isinstance(self.environment_model, LearnableLaneModel)
        if self.learnable and p.sampler == "langevin":
            raise ValueError("sampler = 'langevin' works with the fixed unicycle model only; "
                             "use 'argmax' or 'random' with a learned environment model")
        if abs(float(self.environment_model.dt) - p.dt) > 1e-12:
            raise ValueError(f"environment model dt {self.environment_model.dt} s differs from "
                             f"the controller's dt {p.dt} s")
        self.generative_model = (
            model if model is not None else LinearStateModel.load(p.model or None, p.dt, p.sigma_q)
        )
        if p.horizon > 1 and (p.sampler == "langevin" or isinstance(environment_model,
                                                                    LearnableLaneModel)):
            raise ValueError("horizon > 1 works with the fixed environment model and the grid "
                             "samplers (argmax, random)")
        if p.preview and p.sampler == "langevin":
            raise ValueError("preview = true works with the grid samplers (argmax, random)")
        if p.safety != "soft" and p.sampler == "langevin":
            raise ValueError("safety = 'cbf' or 'both' constrains the action grid: use sampler "
                             "'argmax' or 'random'")
        self.cost = LaneCost(  # safety = "cbf": the hard constraint replaces the soft barrier
            p.d_scale, p.phi_scale, p.gamma_d, p.gamma_phi, p.gamma_c,
            0.0 if p.safety == "cbf" else p.gamma_barrier, p.beta, p.d_th,
        )
        self.preference_model = TruncatedGaussianPreference(p.sigma_v, p.sigma_omega)
        #: The gap's cost c_gap(g') (docs/fleet.md), used when a front sensor's reading is given.
        self.gap_cost = GapCost(p.gamma_gap, p.gamma_gap_barrier, p.gap_safe, p.gap_min, p.beta)
        c_u = np.zeros(len(self.actions)) if action_cost is None else action_cost(self.actions)
        progress = np.minimum(self.actions[:, 0], p.v_ref) / p.v_ref
        c_u = c_u - p.gamma_progress * progress  # c_u = -gamma_progress min(v, v_ref) / v_ref
        self.action_cost_values: FloatArray = np.asarray(c_u, dtype=np.float64)
        if self.action_cost_values.shape != (len(self.actions),) or not np.all(
            np.isfinite(self.action_cost_values)
        ):
            raise ValueError("action_cost must map the (M, 2) actions to M finite values")
        self._rng = np.random.default_rng(seed)
        # log q(u|x) does not depend on x: one array per preference, computed once.
        self._log_q_u = {
            pref: self.preference_model.log_q_u(
                self.actions, None if pref is Preference.NONE else self.u_ref(pref)
            )
            for pref in Preference
        }
        # Exact fast path for the cost at the mean: l~ as a quadratic form in state features.
        self._quadratic = (
            QuadraticLoss(self.actions, p.dt, self.generative_model, self.cost, p.sigma_p,
                          p.sigma_q)
            if p.expectation == "mean" and not self.learnable and p.safety == "soft"
            and p.horizon == 1 and not p.preview else None
        )
        self._prior_logits = {  # log q(u|x) - c_u(u), the state-independent part of the logits
            pref: lq - self.action_cost_values for pref, lq in self._log_q_u.items()
        }
        # H > 1: the cost-to-go on a grid, V_{H-1} per preference, cached (docs/horizon.md)
        self._lookahead = CostToGo(self, p.horizon, p.horizon_grid) if p.horizon > 1 else None

    @classmethod
    def from_preset(cls, name: str, seed: int | None = None, **overrides: Any) -> Controller:
        """A controller from a shipped preset (``"straight"``, ``"full_lap"``, ...) or TOML path.

        Any :class:`RoverParams` field can be overridden by keyword; unknown names raise
        ``ValueError``.
        """
        return cls(load_preset(name, **overrides), seed=seed)

    # --- the policy ---------------------------------------------------------------------------
    @property
    def M(self) -> int:
        """Number of feasible actions."""
        return int(self.actions.shape[0])

    def u_ref(self, preference: Preference | str) -> FloatArray:
        """The desired input of a preference, [v, omega]."""
        return u_ref_of(Preference.parse(preference), self.params.v_ref, self.params.omega_ref)

    def _loss_terms(
        self, x: FloatArray, context: EnvContext | None = None
    ) -> tuple[FloatArray, FloatArray, LossTerms]:
        """mu_p, mu_q and the loss terms for states (N, 2): arrays (N, M, ...)."""
        p = self.params
        env = self.environment_model
        mu_q = self.generative_model.mean(x, self.actions)  # mu_q: learned regression
        if not isinstance(env, LearnableLaneModel):
            mu_p = env.mean(x, self.actions, context)  # mu_p: exact unicycle (road curvature)
            terms = combined_loss(  # l~ = KL(p || q) + E_p[c] + c_u (Eq. twisted_cost)
                mu_p, p.sigma_p, mu_q, p.sigma_q, self.cost, self.action_cost_values,
                expectation=p.expectation,  # type: ignore[arg-type]
                order=p.gh_order,
            )
            return mu_p, mu_q, terms
        # the posterior predictive of p for each action held (docs/learning.md)
        mu_p, cov_p = env.predict(x, self.actions, context, held=True)
        if p.generative_state == "environment":  # q's state model follows the learned p
            mu_q = mu_p
        terms = combined_loss_cov(  # l~ with the full predictive covariance (docs/learning.md)
            mu_p, cov_p, mu_q, p.sigma_q, self.cost, self.action_cost_values,
            expectation=p.expectation,  # type: ignore[arg-type]
            order=p.gh_order,
        )
        if p.explore > 0:  # l~ - explore IG(x, u): the dual-control term (docs/learning.md)
            bonus = -p.explore * env.info_gain(x, self.actions, context)
            terms = dataclasses.replace(terms, exploration=np.asarray(bonus, dtype=np.float64))
        return mu_p, mu_q, terms

    def policy(self, x: ArrayLike, preference: Preference | str,
               context: EnvContext | None = None,
               log_q_u: ArrayLike | None = None,
               obstacle: Obstacle | None = None) -> RoverPolicy:
        """pi*(u|x) with all its terms, for one state x = [d, phi] and a preference.

        ``context`` (previous command, road curvature) matters only to a learned environment
        model. ``log_q_u`` (M,), a normalized log q(u|x) over the action set (several operators
        pooled, docs/pooling.md), replaces the preference's; the preference still gives u_ref,
        the barrier flag and the Stop bypass. ``obstacle``: the front sensor's gap to the robot
        ahead; its cost c_gap(g') joins the loss (reported in ``action_cost``; docs/fleet.md).
        """
        xs = _check_states(x, batch=False)
        pref = Preference.parse(preference)
        prior = self._log_q_u[pref]
        if log_q_u is not None:
            prior = np.asarray(log_q_u, dtype=np.float64)
            if prior.shape != (self.M,) or np.any(np.isnan(prior)):
                raise ValueError(f"log_q_u must be {self.M} numbers (no NaN), got shape "
                                 f"{prior.shape}")
            if self._lookahead is not None:
                raise ValueError("horizon > 1 caches the cost-to-go per preference: a pooled "
                                 "q(u|x) needs horizon = 1")
        mu_p, mu_q, terms = self._loss_terms(xs[None, :], context)
        if self._lookahead is not None:  # + E_p[V_{H-1}(X')] (Eq. backward)
            terms = dataclasses.replace(terms, expected_cost=terms.expected_cost
                                        + self._lookahead.expected(xs[None, :], pref, context))
        constrained, fallback = self._constrained(prior, xs[None, :], context, mu_p)
        lq = constrained[0]
        gap = (np.zeros(self.M) if obstacle is None
               else self.gap_loss(xs[None, :], obstacle)[0])  # (Eq. gap_cost)
        loss = terms.loss[0] + gap
        pi = integrated_policy(lq, loss)  # pi* = q exp(-l~)/Z (Eq. optimal_integrated_policy)
        # The same argmax as ``act`` (which may take the fast path), ties included.
        index = (self._argmax_index(xs, pref)
                 if self._quadratic and log_q_u is None and obstacle is None
                 else int(argmax_index(pi.log_probs)))
        bypassed = pref is Preference.STOP
        chosen = (0.0, 0.0) if bypassed else (
            float(self.actions[index, 0]), float(self.actions[index, 1]))
        return RoverPolicy(
            actions=self.actions, log_q_u=lq, mu_p=mu_p[0], mu_q=mu_q[0],
            kl=terms.kl[0], expected_cost=terms.expected_cost[0],
            action_cost=terms.action_cost[0] + terms.exploration[0] + gap, loss=loss,
            log_probs=pi.log_probs, log_Z=float(pi.log_Z), index=-1 if bypassed else index,
            chosen=chosen, barrier=self.barrier(xs, pref, chosen, context),
            u_ref=self.u_ref(pref), preference=pref,
            bypassed=bypassed, cbf_fallback=bool(fallback[0]),
        )

    def _prefs(
        self, preferences: Preference | str | Sequence[Preference | str], n: int
    ) -> list[Preference]:
        if isinstance(preferences, (str, Preference)):
            return [Preference.parse(preferences)] * n
        prefs = [Preference.parse(p) for p in preferences]
        if len(prefs) != n:
            raise ValueError(f"got {len(prefs)} preferences for {n} states")
        return prefs

    def gap_loss(self, xs: FloatArray, obstacle: Obstacle) -> FloatArray:
        """c_gap(g') of every state's robot for every action, (N, M) (docs/fleet.md)."""
        if len(obstacle.gap) != len(xs):
            raise ValueError(f"got {len(obstacle.gap)} gaps for {len(xs)} states")
        return self.gap_cost.loss(obstacle, xs[:, 1], self.actions[:, 0], self.params.dt)

    def log_policy_batch(
        self,
        states: ArrayLike,
        preferences: Preference | str | Sequence[Preference | str],
        context: EnvContext | None = None,
        obstacle: Obstacle | None = None,
    ) -> FloatArray:
        """log pi*(u|x) for N states at once, (N, M); one preference or one per state.

        ``obstacle``: the front sensor's gap to the robot ahead of each state's robot; its cost
        c_gap(g') joins the loss (docs/fleet.md).
        """
        xs = _check_states(states, batch=True)
        prefs = self._prefs(preferences, len(xs))
        gap = 0.0 if obstacle is None else self.gap_loss(xs, obstacle)  # (Eq. gap_cost)
        if self._quadratic is not None:  # exact fast path: one matrix product for all states
            prior = self._prior_rows(prefs)
            return integrated_policy(prior, self._quadratic.loss(state_features(xs))
                                     + gap).log_probs
        mu_p, _, terms = self._loss_terms(xs, context)
        log_q_u = np.stack([self._log_q_u[p] for p in prefs]) if len(set(prefs)) > 1 else (
            self._log_q_u[prefs[0]] if prefs else np.zeros(self.M))
        log_q_u, _ = self._constrained(log_q_u, xs, context, mu_p)
        loss = terms.loss
        if self._lookahead is not None:  # + E_p[V_{H-1}(X')], per preference (Eq. backward)
            ahead = np.zeros_like(loss)
            for pref in set(prefs):  # a loop over the (at most five) preferences
                rows = np.array([q is pref for q in prefs])
                ahead[rows] = self._lookahead.expected(xs[rows], pref, context)
            loss = loss + ahead
        return integrated_policy(log_q_u, loss + gap).log_probs

    def _constrained(self, log_q_u: FloatArray, xs: FloatArray, context: EnvContext | None,
                     mu_p: FloatArray | None = None) -> tuple[FloatArray, NDArray[np.bool_]]:
        """log q(u|x) without the actions that break the CBF constraint (docs/safety.md),
        (N, M), and the states where none satisfied it (the safest action kept), (N,).

        ``mu_p`` (N, M, 2), the policy's next-state means when already computed, spares their
        recomputation where the constraint needs no covariance from the model.
        """
        p = self.params
        N = xs.shape[0]
        if p.safety == "soft":
            return np.broadcast_to(log_q_u, (N, self.M)), np.zeros(N, dtype=bool)
        env = self.environment_model
        if isinstance(env, LearnableLaneModel) and p.cbf_epsilon > 0:
            mu, cov = env.predict(xs, self.actions, context, held=True)
            var_d = cov[..., 0, 0]
        else:  # the mean of p (held, for a learned model), as the policy's mu_p
            if mu_p is None:
                mu_p = (env.mean(xs, self.actions, context, held=True)
                        if isinstance(env, LearnableLaneModel)
                        else env.mean(xs, self.actions, context))
            mu, var_d = mu_p, np.full((N, self.M), p.cbf_sigma_d**2)
        d_next = mu[..., 0]  # (N, M)
        h_now = 1.0 - (xs[:, 0] / p.cbf_d_max) ** 2  # h(x) = 1 - (d / d_max)^2 (Eq. lane_h)
        if p.cbf_epsilon == 0.0:  # on the predicted mean (Eq. cbf)
            score = 1.0 - (d_next / p.cbf_d_max) ** 2
            ok = cbf_satisfied(score, h_now, p.cbf_alpha)
        else:  # P(h(X') >= (1 - alpha) h(x)) = P(|D'| <= r) >= 1 - eps (Eq. cbf_chance)
            r = p.cbf_d_max * np.sqrt(1.0 - (1.0 - p.cbf_alpha) * h_now)[:, None]
            score = gaussian_interval_probability(d_next, np.sqrt(var_d), -r, r)
            ok = score >= 1.0 - p.cbf_epsilon
        return constrain_log_prior(log_q_u, ok, score)

    def _prior_rows(self, prefs: list[Preference]) -> FloatArray:
        if len(set(prefs)) == 1:
            return self._prior_logits[prefs[0]]
        return np.stack([self._prior_logits[p] for p in prefs])

    def _argmax_index(self, x: FloatArray, pref: Preference,
                      context: EnvContext | None = None) -> int:
        """argmax_u pi*(u|x) = argmax_u [log q(u|x) - l~(x, u)]: no normalizer needed."""
        if self._quadratic is None:
            mu_p, _, terms = self._loss_terms(x[None, :], context)
            log_q_u, _ = self._constrained(self._log_q_u[pref], x[None, :], context, mu_p)
            loss = terms.loss[0]
            if self._lookahead is not None:  # + E_p[V_{H-1}(X')] (Eq. backward)
                loss = loss + self._lookahead.expected(x[None, :], pref, context)[0]
            return int(np.argmax(log_q_u[0] - loss))
        d, phi = float(x[0]), float(x[1])
        f = (1.0, d, phi, math.sin(phi), math.cos(phi))
        g = np.array([f[i] * f[j] for i, j in PAIRS])  # the 15 features of quadratic.py
        logits = self._prior_logits[pref] - self._quadratic.loss(g)
        index = int(np.argmax(logits))  # NaN would win the argmax, so one check suffices
        if not math.isfinite(logits[index]):  # only for absurd states, e.g. d = 1e300
            raise ValueError(f"loss overflows at state {x.tolist()}: no finite command exists")
        return index

    def policy_batch(
        self, states: ArrayLike, preferences: Preference | str | Sequence[Preference | str]
    ) -> FloatArray:
        """pi*(u|x) for N states at once, (N, M) probabilities (rows sum to one)."""
        return np.asarray(np.exp(self.log_policy_batch(states, preferences)), dtype=np.float64)

    def act_batch(
        self,
        states: ArrayLike,
        preferences: Preference | str | Sequence[Preference | str],
        rng: np.random.Generator | None = None,
        obstacle: Obstacle | None = None,
    ) -> FloatArray:
        """Commands (N, 2) for N states (agents) at once; Stop rows are exactly (0, 0).

        ``obstacle``: each agent's gap to the robot ahead (docs/fleet.md).
        """
        xs = _check_states(states, batch=True)
        prefs = self._prefs(preferences, len(xs))
        if self.params.sampler == "langevin":  # all states' chains in one batch
            if obstacle is not None:
                raise ValueError("the gap cost works with the grid samplers (argmax, random)")
            return langevin_act_batch(self, xs, prefs, rng if rng is not None else self._rng,
                                      langevin_config(self), self.params.langevin_pick)
        if self.params.sampler == "random":
            log_probs = self.log_policy_batch(xs, prefs, obstacle=obstacle)
            idx = sample_index(log_probs, rng if rng is not None else self._rng)
        elif self._quadratic is not None:  # argmax needs no normalizer
            loss = self._quadratic.loss(state_features(xs))
            if obstacle is not None:
                loss = loss + self.gap_loss(xs, obstacle)  # (Eq. gap_cost)
            if not np.all(np.isfinite(loss)):
                raise ValueError("loss overflows for some states: no finite command exists")
            idx = argmax_index(self._prior_rows(prefs) - loss)
        else:
            idx = argmax_index(self.log_policy_batch(xs, prefs, obstacle=obstacle))
        u = self.actions[idx].copy()
        u[[p is Preference.STOP for p in prefs]] = 0.0  # Stop bypasses the policy
        return u

    def act(
        self,
        x: ArrayLike,
        preference: Preference | str,
        rng: np.random.Generator | None = None,
        context: EnvContext | None = None,
        obstacle: Obstacle | None = None,
    ) -> tuple[float, float]:
        """The command (v, omega) for lane pose x = [d, phi] and a preference.

        Stop bypasses the policy and returns exactly (0.0, 0.0). The command is never NaN: a
        non-finite state raises ``ValueError``. ``context`` matters only to a learned
        environment model; ``obstacle`` is the front sensor's gap (docs/fleet.md).
        """
        xs = _check_states(x, batch=False)
        pref = Preference.parse(preference)
        if pref is Preference.STOP:
            return (0.0, 0.0)
        if obstacle is not None:  # the gap's cost joins the loss (Eq. gap_cost)
            if self.params.sampler == "langevin":
                raise ValueError("the gap cost works with the grid samplers (argmax, random)")
            log_probs = self.log_policy_batch(xs[None, :], pref, context, obstacle)[0]
            index = (int(sample_index(log_probs, rng if rng is not None else self._rng))
                     if self.params.sampler == "random" else int(argmax_index(log_probs)))
            return (float(self.actions[index, 0]), float(self.actions[index, 1]))
        if self.params.sampler == "langevin":  # continuous pi* on the box (docs/langevin.md)
            res = langevin_run(self, xs, pref, rng if rng is not None else self._rng,
                               langevin_config(self))
            return pick_action(res, self.params.langevin_pick)
        if self.params.sampler == "random":
            log_probs = self.log_policy_batch(xs[None, :], pref, context)[0]
            index = int(sample_index(log_probs, rng if rng is not None else self._rng))
        else:  # the paper's choice: the most probable action
            index = self._argmax_index(xs, pref, context)
        return (float(self.actions[index, 0]), float(self.actions[index, 1]))

    def sample(
        self,
        x: ArrayLike,
        preference: Preference | str,
        n: int,
        sampler: str = "grid",
        rng: np.random.Generator | None = None,
    ) -> FloatArray:
        """n actions (n, 2) drawn from pi*(u|x) for lane pose x = [d, phi].

        ``sampler="grid"`` draws from pi* on the action grid; ``"langevin"`` draws continuous
        actions on the box [0, v_max] x [-omega_max, omega_max] with the Langevin sampler set
        by the ``langevin_*`` parameters. Stop bypasses the policy: n rows of exactly (0, 0).
        """
        xs = _check_states(x, batch=False)
        pref = Preference.parse(preference)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        gen = rng if rng is not None else self._rng
        if sampler == "langevin":
            return langevin_actions(self, xs, pref, int(n), gen, langevin_config(self))
        if sampler != "grid":
            raise ValueError(f"sampler must be 'grid' or 'langevin', got {sampler!r}")
        if pref is Preference.STOP:
            return np.zeros((int(n), 2))
        log_probs = self.log_policy_batch(xs[None, :], pref)[0]
        return np.asarray(self.actions[sample_index(log_probs, gen, size=int(n))], dtype=np.float64)

    def barrier(
        self,
        x: ArrayLike,
        preference: Preference | str,
        chosen: tuple[float, float] | None = None,
        context: EnvContext | None = None,
    ) -> bool:
        """The authors' barrier flag: |d_bar| > d_th at the next state predicted under u_ref.

        Without a preference (``none``) there is no u_ref; the chosen action is used instead.
        """
        pref = Preference.parse(preference)
        u = self.u_ref(pref) if pref is not Preference.NONE or chosen is None else np.array(chosen)
        xs = np.asarray(x, dtype=np.float64)
        env = self.environment_model
        x_next = (env.mean(xs, u[None, :], context, held=True)
                  if isinstance(env, LearnableLaneModel) else env.mean(xs, u[None, :], context))
        return bool(self.cost.barrier_active(x_next)[0])
