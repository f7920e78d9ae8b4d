"""Several operators in one generative model: their preferences pooled, their trust learned.

Operator i sends a preference P_i (link, console, script) and has trust parameters
theta_i = (sigma_v,i, sigma_omega,i, w_i). Their preference models q_i(u|x; sigma_i), truncated
Gaussians around u_ref(P_i), are pooled into the q(u|x) of pi*(u|x) ∝ q(u|x) exp(-l~(x, u))
(Eq. pool_geometric / pool_arithmetic, docs/pooling.md). With ``trust = "fixed"`` every operator
has the preset's spreads and the weights are equal; with ``trust = "learned"`` (docs/trust.md):

- each operator's spreads are the candidates (a ``trust_grid`` x ``trust_grid`` geometric grid
  within the configured bounds) with the least free energy accumulated over the last
  ``trust_window`` steps in which that operator's preference was in force (Eq. trust_window);
- the weights of the operators present are their evidence weights (Eq. trust_weights): the
  posterior probability of each one's model on the steps of evidence they have in common,
  floored at ``trust_weight_min``.

The step's loss l~(x, u) does not depend on q, so one loss per step serves every candidate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fepilot.core.pooling import pool
from fepilot.core.trust import WindowedFreeEnergy, evidence_weights, free_energies
from fepilot.rover.preference_model import log_q_candidates
from fepilot.rover.preferences import Preference

if TYPE_CHECKING:
    from fepilot.rover.controller import Controller

__all__ = ["MAX_OPERATORS", "OperatorState", "Team"]

FloatArray = NDArray[np.float64]
#: Operators whose trust is remembered at once; a newcomer beyond this replaces the one seen least
#: recently (a flood of names cannot grow memory).
MAX_OPERATORS = 32
_SILENT = (Preference.NONE, Preference.STOP)  # preferences that carry no evidence about sigma


@dataclass(frozen=True)
class OperatorState:
    """One operator as the generative model sees them at a step.

    Attributes
    ----------
    name : str
    preference : Preference
    sigma_v, sigma_omega : float
        The spreads of their q_i(u|x) (m/s, rad/s).
    weight : float
        Their pooling weight (the weights of the operators present sum to one).
    free_energy : float
        Their accumulated free energy per step at these spreads (NaN before any evidence).
    steps : int
        Steps in their trust window.
    """

    name: str
    preference: Preference
    sigma_v: float
    sigma_omega: float
    weight: float
    free_energy: float
    steps: int

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (``free_energy`` None before any evidence)."""
        fe = self.free_energy
        return {"name": self.name, "preference": self.preference.value,
                "sigma_v": self.sigma_v, "sigma_omega": self.sigma_omega,
                "weight": self.weight, "free_energy": None if fe != fe else fe,
                "steps": self.steps}


class Team:
    """The operators' trust and their pooled q(u|x), for one controller.

    Parameters
    ----------
    controller : Controller
        Its action set, preference model, ``pooling``, ``trust`` and ``trust_*`` parameters.
    """

    def __init__(self, controller: Controller) -> None:
        p = controller.params
        self.pooling = p.pooling
        self.learned = p.trust == "learned"
        self.window = p.trust_window
        self.weight_min = p.trust_weight_min
        sv = np.geomspace(p.trust_sigma_v_min, p.trust_sigma_v_max, p.trust_grid)
        so = np.geomspace(p.trust_sigma_omega_min, p.trust_sigma_omega_max, p.trust_grid)
        #: The candidate spreads (G, 2): (sigma_v, sigma_omega).
        self.candidates: FloatArray = np.stack(np.meshgrid(sv, so, indexing="ij"),
                                               axis=-1).reshape(-1, 2)
        self.sigma0 = (p.sigma_v, p.sigma_omega)
        acts = controller.actions
        refs = {pr: None if pr is Preference.NONE else controller.u_ref(pr) for pr in Preference}
        # log q_i(u|x) does not depend on x: per preference, for the fixed spreads (M,) and for
        # every candidate (G, M), computed once
        self._fixed = {pr: log_q_candidates(acts, r, np.array([self.sigma0]))[0]
                       for pr, r in refs.items()}
        self._cands = {pr: log_q_candidates(acts, r, self.candidates) for pr, r in refs.items()}
        self._acc = WindowedFreeEnergy(len(self.candidates), self.window, slots=MAX_OPERATORS)
        self._slot: dict[str, int] = {}
        self._seen = np.zeros(MAX_OPERATORS)  # step of each slot's last evidence
        self._k = 0

    # -- bookkeeping ---------------------------------------------------------------------
    def _slots(self, names: list[str]) -> NDArray[np.intp]:
        out = []
        for name in names:  # a dictionary lookup per operator present (a handful)
            s = self._slot.get(name)
            if s is None:
                free = sorted(set(range(MAX_OPERATORS)) - set(self._slot.values()))
                if free:
                    s = free[0]
                else:  # replace the operator seen least recently (not one present now)
                    present = {self._slot[n] for n in names if n in self._slot}
                    s = min((i for i in range(MAX_OPERATORS) if i not in present),
                            key=lambda i: self._seen[i])
                    self._slot = {n: i for n, i in self._slot.items() if i != s}
                    self._acc.reset([s])
                self._slot[name] = s
            out.append(s)
        return np.asarray(out, dtype=np.intp)

    # -- the generative model ------------------------------------------------------------
    def pooled(self, operators: Mapping[str, Preference]
               ) -> tuple[tuple[OperatorState, ...], FloatArray]:
        """The trust of each operator present (sorted by name) and their pooled log q(u|x), (M,)
        (Eq. pool_geometric / pool_arithmetic)."""
        names = sorted(operators)
        if not names:
            raise ValueError("pooling needs at least one operator")
        K = len(names)
        slots = self._slots(names)
        count = self._acc.count[slots]
        best = self._acc.best()[slots]
        seen = count > 0
        fbar = np.where(seen, self._acc.total[slots, best] / np.maximum(count, 1), np.nan)
        prefs = [operators[n] for n in names]
        if self.learned:  # spreads: the window's minimizer (Eq. trust_window)
            sig = np.where(seen[:, None], self.candidates[best], np.array(self.sigma0))
            rows = [self._cands[pr][g] if ok else self._fixed[pr]
                    for pr, g, ok in zip(prefs, best, seen, strict=True)]
            if np.any(seen):  # a newcomer counts as the mean of the others (neutral)
                n = int(np.min(count[seen]))  # the evidence they all have
                w = evidence_weights(np.where(seen, fbar, np.mean(fbar[seen])), n,
                                     min(self.weight_min, 1.0 / K))  # (Eq. trust_weights)
            else:
                w = np.full(K, 1.0 / K)
        else:
            sig = np.broadcast_to(np.array(self.sigma0), (K, 2))
            rows = [self._fixed[pr] for pr in prefs]
            w = np.full(K, 1.0 / K)
        states = tuple(OperatorState(n, prefs[i], float(sig[i, 0]), float(sig[i, 1]),
                                     float(w[i]), float(fbar[i]), int(count[i]))
                       for i, n in enumerate(names))
        return states, pool(np.stack(rows), w, self.pooling)

    def observe(self, operators: Mapping[str, Preference], loss: FloatArray) -> None:
        """Add this step's free energy -log Z_g = -log sum_u q_g(u|x) exp(-l~(x, u)) of every
        candidate to the window of each operator whose preference was in force (Lemma 1 iii,
        Eq. trust_window); none and Stop carry no evidence about the spreads."""
        self._k += 1
        if not self.learned:
            return
        names = sorted(n for n, pr in operators.items() if pr not in _SILENT)
        if not names:
            return
        loss = np.asarray(loss, dtype=np.float64)
        if not np.all(np.isfinite(loss)):
            return  # a step whose loss overflowed carries no usable evidence
        slots = self._slots(names)
        log_q = np.stack([self._cands[operators[n]] for n in names])  # (K, G, M)
        self._acc.add(free_energies(log_q, loss), rows=slots)  # -log Z per candidate (K, G)
        self._seen[slots] = self._k
