"""Lemma 1 and the integrated policy, checked against independent computations."""

import numpy as np
import pytest
from scipy.optimize import minimize

from fepilot.core import free_energy, integrated_policy


def _random_problem(rng, M=7):
    q = rng.dirichlet(np.ones(M))
    loss = rng.normal(0.0, 2.0, M)
    return np.log(q), loss


def test_policy_minimizes_free_energy_over_simplex():
    rng = np.random.default_rng(1)
    log_q, loss = _random_problem(rng)
    pi = integrated_policy(log_q, loss)

    def F(z):  # softmax parametrization of the simplex
        p = np.exp(z - z.max())
        p /= p.sum()
        return float(np.sum(p * (np.log(p) - log_q + loss)))

    best = min(
        (minimize(F, rng.normal(size=7), method="BFGS", options={"gtol": 1e-10}) for _ in range(5)),
        key=lambda r: r.fun,
    )
    p_opt = np.exp(best.x - best.x.max())
    p_opt /= p_opt.sum()
    np.testing.assert_allclose(pi.probs, p_opt, atol=1e-5)
    assert free_energy(pi.log_probs, log_q, loss) <= best.fun + 1e-9


def test_optimal_value_is_minus_log_Z():
    rng = np.random.default_rng(2)
    log_q, loss = _random_problem(rng)
    pi = integrated_policy(log_q, loss)
    Z = np.sum(np.exp(log_q) * np.exp(-loss))  # Z = E_q[exp(-l)], computed directly
    np.testing.assert_allclose(pi.Z, Z, rtol=1e-12)
    np.testing.assert_allclose(free_energy(pi.log_probs, log_q, loss), -np.log(Z), rtol=1e-12)
    # Any other policy has a larger free energy (Lemma 1 ii): try random ones.
    for _ in range(50):
        other = rng.dirichlet(np.ones(7))
        assert free_energy(np.log(other), log_q, loss) > -np.log(Z)


def test_chain_rule_decomposition_equals_joint_free_energy():
    """Eq. reformulated_cost: F(p(x,u), q(x,u)) = KL(pi || q_u) + E_pi[l~], discretized."""
    rng = np.random.default_rng(3)
    M, S = 5, 9  # actions, discrete next states
    q_u = rng.dirichlet(np.ones(M))
    p_x = rng.dirichlet(np.ones(S), size=M)  # p(x'|x,u), rows per action
    q_x = rng.dirichlet(np.ones(S), size=M)  # q(x'|x,u)
    c_x = rng.normal(size=S)
    c_u = rng.normal(size=M)
    pi = rng.dirichlet(np.ones(M))
    # Joint free energy computed directly on the (u, x') table.
    p_joint = pi[:, None] * p_x
    q_joint = q_u[:, None] * q_x
    loss_joint = c_x[None, :] + c_u[:, None]
    F_joint = np.sum(p_joint * (np.log(p_joint) - np.log(q_joint) + loss_joint))
    # Chain rule: l~ = KL(p_x || q_x) + E_p[c] + c_u (Eq. twisted_cost).
    l_tilde = np.sum(p_x * (np.log(p_x) - np.log(q_x)), axis=1) + p_x @ c_x + c_u
    np.testing.assert_allclose(free_energy(np.log(pi), np.log(q_u), l_tilde), F_joint, rtol=1e-12)


def test_probabilities_sum_to_one_and_no_underflow():
    log_q = np.log(np.full(4, 0.25))
    loss = np.array([1e4, 1e4 + 1.0, 1e4 + 2.0, 2e4])  # exp(-loss) underflows to 0
    pi = integrated_policy(log_q, loss)
    assert np.all(np.isfinite(pi.log_probs))
    np.testing.assert_allclose(pi.probs.sum(), 1.0)
    e = np.exp(-np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(pi.probs[:3], e / e.sum(), rtol=1e-12)  # not the prior
    np.testing.assert_allclose(pi.free_energy, 1e4 - np.log(np.sum(0.25 * e)), rtol=1e-12)


def test_constant_shift_of_cost_leaves_policy_unchanged():
    rng = np.random.default_rng(4)
    log_q, loss = _random_problem(rng)
    a = integrated_policy(log_q, loss)
    b = integrated_policy(log_q, loss + 123.4)
    np.testing.assert_allclose(a.probs, b.probs, rtol=1e-12)
    np.testing.assert_allclose(b.free_energy - a.free_energy, 123.4, rtol=1e-12)


def test_batched_equals_row_by_row():
    rng = np.random.default_rng(5)
    log_q = np.log(rng.dirichlet(np.ones(6), size=4))
    loss = rng.normal(size=(4, 6))
    batch = integrated_policy(log_q, loss)
    for i in range(4):
        row = integrated_policy(log_q[i], loss[i])
        np.testing.assert_allclose(batch.log_probs[i], row.log_probs, rtol=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_loss_is_rejected(bad):
    with pytest.raises(ValueError, match="loss"):
        integrated_policy(np.log(np.full(3, 1 / 3)), np.array([0.0, bad, 1.0]))


def test_prior_with_no_mass_is_rejected():
    with pytest.raises(ValueError, match="no mass"):
        integrated_policy(np.full(3, -np.inf), np.zeros(3))
