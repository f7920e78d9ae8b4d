"""Several operators in the generative model: pooling against hand-written formulas, trust
against a continuous minimization of the free energy, bounded memory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.special import logsumexp

from fepilot import Controller
from fepilot.drive.team import MAX_OPERATORS, Team
from fepilot.rover.preferences import Preference
from tests.support import gaussian_log_q

P = Preference


def _log_gauss(ctrl: Controller, pref: Preference, sv: float, so: float) -> np.ndarray:
    """log q(u|x) of the paper: a Gaussian around u_ref normalized over the action grid."""
    return np.asarray(gaussian_log_q(ctrl.actions, ctrl.u_ref(pref), sv, so))


def test_fixed_trust_pools_the_presets_gaussians(ctrl: Controller) -> None:
    p = ctrl.params
    qa = _log_gauss(ctrl, P.FORWARD, p.sigma_v, p.sigma_omega)
    qb = _log_gauss(ctrl, P.LEFT, p.sigma_v, p.sigma_omega)
    for pooling, want in (("geometric", 0.5 * qa + 0.5 * qb),
                          ("arithmetic", np.log(0.5 * np.exp(qa) + 0.5 * np.exp(qb)))):
        team = Team(Controller(p.replace(pooling=pooling)))
        states, lq = team.pooled({"ben": P.LEFT, "ana": P.FORWARD})
        np.testing.assert_allclose(lq, want - logsumexp(want), atol=1e-12)
        assert [s.name for s in states] == ["ana", "ben"]
        assert [s.weight for s in states] == [0.5, 0.5]
        assert all((s.sigma_v, s.sigma_omega) == (p.sigma_v, p.sigma_omega) for s in states)


def _steps(ctrl: Controller, omega_star: float, n: int, seed: int) -> list[np.ndarray]:
    """Losses l~(u) of a task whose best turn rate is near ``omega_star``."""
    rng = np.random.default_rng(seed)
    u = ctrl.actions
    return [1.5 * (u[:, 1] - rng.normal(omega_star, 0.3)) ** 2 + 4.0 * (u[:, 0] - 0.15) ** 2
            for _ in range(n)]


def _free_energy(ctrl: Controller, pref: Preference, losses: list[np.ndarray],
                 log_sigma: np.ndarray) -> float:
    lq = _log_gauss(ctrl, pref, *np.exp(log_sigma))
    return float(sum(-logsumexp(lq - loss) for loss in losses))


def test_trust_minimizes_the_windows_free_energy(ctrl: Controller) -> None:
    """An operator whose Left agrees with the task gains trust (a narrow q, a large weight);
    one whose Left conflicts with it loses trust. The grid's spreads are the continuous
    minimizer of the accumulated free energy to the grid's resolution."""
    p = ctrl.params.replace(trust="learned", trust_window=40, trust_grid=15)
    team = Team(Controller(p))
    agree, conflict = _steps(ctrl, 1.8, 40, 0), _steps(ctrl, -1.5, 40, 1)
    for la, lc in zip(agree, conflict, strict=True):  # same steps, one loss each for the test
        team.observe({"agree": P.LEFT}, la)
        team.observe({"conflict": P.LEFT}, lc)
    states = {s.name: s for s in team.pooled({"agree": P.LEFT, "conflict": P.LEFT})[0]}
    a, c = states["agree"], states["conflict"]
    assert a.sigma_omega < c.sigma_omega
    assert a.weight > c.weight and a.weight + c.weight == pytest.approx(1.0)
    lo = np.log([p.trust_sigma_v_min, p.trust_sigma_omega_min])
    hi = np.log([p.trust_sigma_v_max, p.trust_sigma_omega_max])
    step = (hi - lo) / (p.trust_grid - 1)
    for s, losses in ((a, agree), (c, conflict)):
        best = min((minimize(lambda z, losses=losses: _free_energy(ctrl, P.LEFT, losses, z),
                             x0, bounds=list(zip(lo, hi, strict=True)), method="L-BFGS-B")
                    for x0 in (lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo))),
                   key=lambda r: r.fun)
        got = np.log([s.sigma_v, s.sigma_omega])
        grid_f = _free_energy(ctrl, P.LEFT, losses, got)
        assert grid_f <= best.fun + 0.5, (s.name, grid_f, best.fun)  # near the continuum optimum
        assert np.all(np.abs(got - best.x) <= step + 1e-9) or grid_f <= best.fun + 1e-6
        assert s.free_energy == pytest.approx(grid_f / len(losses), rel=1e-9)


def test_the_window_forgets(ctrl: Controller) -> None:
    """W steps of agreement after W of conflict: only the recent window counts."""
    team = Team(Controller(ctrl.params.replace(trust="learned", trust_window=20)))
    for loss in _steps(ctrl, -1.5, 20, 2):
        team.observe({"op": P.LEFT}, loss)
    wide = team.pooled({"op": P.LEFT})[0][0].sigma_omega
    for loss in _steps(ctrl, 1.8, 20, 3):
        team.observe({"op": P.LEFT}, loss)
    narrow = team.pooled({"op": P.LEFT})[0][0].sigma_omega
    assert narrow < wide


def test_stop_none_and_bad_losses_carry_no_evidence(ctrl: Controller) -> None:
    team = Team(Controller(ctrl.params.replace(trust="learned")))
    loss = _steps(ctrl, 0.0, 1, 4)[0]
    team.observe({"a": P.STOP, "b": P.NONE}, loss)
    team.observe({"c": P.FORWARD}, np.full_like(loss, np.nan))
    states = team.pooled({"a": P.STOP, "b": P.NONE, "c": P.FORWARD})[0]
    assert all(s.steps == 0 for s in states)
    with pytest.raises(ValueError, match="at least one"):
        team.pooled({})


def test_a_flood_of_names_keeps_memory_bounded(ctrl: Controller) -> None:
    team = Team(Controller(ctrl.params.replace(trust="learned")))
    loss = _steps(ctrl, 0.0, 1, 5)[0]
    for i in range(3 * MAX_OPERATORS):
        team.observe({f"op{i}": P.FORWARD, "regular": P.FORWARD}, loss)
    assert len(team._slot) <= MAX_OPERATORS
    regular = team.pooled({"regular": P.FORWARD})[0][0]
    assert regular.steps == min(3 * MAX_OPERATORS, team.window)  # never evicted while present
