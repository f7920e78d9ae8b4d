"""The rover's models against independent computations and physical facts."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fepilot.rover.cost import LaneCost
from fepilot.rover.kinematics import UnicycleLaneModel, unicycle_lane_step
from fepilot.rover.model import LinearStateModel, default_model_path
from fepilot.rover.preference_model import TruncatedGaussianPreference
from fepilot.rover.train import TrainingSpec, train_model


@pytest.mark.parametrize(
    "v, omega", [(0.2, 0.0), (0.2, 1.7), (0.1, -2.5), (0.0, 2.0), (0.25, 1e-7)]
)
def test_unicycle_step_matches_ode_integration(v, omega):
    """Lane coordinates on a straight lane: d_dot = v sin(phi), phi_dot = omega."""
    x0 = np.array([0.03, 0.4])
    sol = solve_ivp(lambda t, s: [v * math.sin(s[1]), omega], (0, 0.2), x0, rtol=1e-12, atol=1e-12)
    got = unicycle_lane_step(x0, np.array([[v, omega]]), 0.2)[0]
    np.testing.assert_allclose(got, sol.y[:, -1], atol=1e-10)


def test_unicycle_step_is_continuous_through_zero_turn_rate():
    x = np.array([[0.01, -0.3]])
    omegas = np.array([-1e-6, -1e-12, 0.0, 1e-12, 1e-6])
    u = np.stack([np.full(5, 0.2), omegas], axis=-1)
    d = unicycle_lane_step(x, u, 0.2)[0, :, 0]
    limit = 0.01 + 0.2 * math.sin(-0.3) * 0.2  # d + v sin(phi) dt
    np.testing.assert_allclose(d, limit, atol=1e-7)
    assert np.all(np.isfinite(d))


def test_unicycle_step_matches_authors_formula_away_from_zero():
    x = np.array([0.02, 0.1])
    v, w, dt = 0.15, 1.3, 0.2
    d_ref = 0.02 + (v / w) * (math.cos(0.1) - math.cos(0.1 + w * dt))
    got = unicycle_lane_step(x, np.array([[v, w]]), dt)[0]
    np.testing.assert_allclose(got, [d_ref, 0.1 + w * dt], rtol=1e-12)


@pytest.mark.parametrize(
    "v, omega", [(0.2, 0.0), (0.2, 1.7), (0.1, -2.5), (0.0, 2.0), (0.25, 1e-7)]
)
def test_single_action_fast_path_matches_ode_integration(v, omega):
    """UnicycleLaneModel.mean's scalar path (one state, one action) is the same exact step."""
    x0 = np.array([-0.02, -0.7])
    sol = solve_ivp(lambda t, s: [v * math.sin(s[1]), omega], (0, 0.2), x0, rtol=1e-12,
                    atol=1e-12)
    got = UnicycleLaneModel(0.2, 0.1).mean(x0, np.array([[v, omega]]))
    assert got.shape == (1, 2)
    np.testing.assert_allclose(got[0], sol.y[:, -1], atol=1e-10)


def test_batch_shapes():
    out = unicycle_lane_step(np.zeros((4, 2)), np.zeros((7, 2)), 0.2)
    assert out.shape == (4, 7, 2)


def test_lane_cost_against_hand_computation():
    c = LaneCost()
    d, phi = 0.09, -0.2
    db, pb = d / 0.105, phi / 0.4
    err = 7 * db**2 + 2 * pb**2 + 2.5 * db * pb
    bar = 20 * (math.log1p(math.exp(10 * (abs(db) - 0.8))) / 10) ** 2
    np.testing.assert_allclose(c(np.array([d, phi])), err + bar, rtol=1e-12)
    # Far outside the lane the barrier grows quadratically without overflow.
    far = c(np.array([10.0, 0.0]))
    assert np.isfinite(far) and far > 20 * (10 / 0.105 - 0.8) ** 2 * 0.99
    assert bool(c.barrier_active(np.array([0.09, 0.0]))) and not bool(
        c.barrier_active(np.array([0.08, 0.0])))


def test_truncated_gaussian_preference_against_per_action_formula():
    u = np.array([[v, w] for v in (0.0, 0.1, 0.2) for w in (-1.0, 0.0, 2.0)])
    pref = TruncatedGaussianPreference(0.2, 2.0)
    got = np.exp(pref.log_q_u(u, np.array([0.2, 0.0])))
    weights = [math.exp(-0.5 * (((v - 0.2) / 0.2) ** 2 + (w / 2.0) ** 2)) for v, w in u]
    np.testing.assert_allclose(got, np.array(weights) / sum(weights), rtol=1e-12)
    np.testing.assert_allclose(np.exp(pref.log_q_u(u, None)), 1 / len(u))


def test_shipped_model_is_reproducible_bit_for_bit(tmp_path):
    model = train_model(TrainingSpec())
    shipped = LinearStateModel.load()
    # the same regression to rounding: the last bits depend on the machine's BLAS
    np.testing.assert_allclose(model.coef, shipped.coef, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(model.intercept, shipped.intercept, rtol=1e-12, atol=1e-14)
    model.save(tmp_path / "m.npz")
    LinearStateModel(coef=shipped.coef, intercept=shipped.intercept, dt=shipped.dt,
                     sigma=shipped.sigma).save(tmp_path / "shipped.npz")
    assert (tmp_path / "shipped.npz").read_bytes() == default_model_path().read_bytes()


def test_shipped_model_approximates_the_unicycle():
    m = LinearStateModel.load()
    x = np.array([0.02, 0.05])
    u = np.array([[0.2, 0.0], [0.1, 1.0]])
    np.testing.assert_allclose(m.mean(x, u), unicycle_lane_step(x, u, 0.2), atol=0.02)


def test_authors_file_format_loads(tmp_path):
    coef = np.arange(10, dtype=float).reshape(2, 5) / 10
    np.savez(tmp_path / "authors.npz", coef=coef, intercept=np.array([0.1, -0.1]))
    m = LinearStateModel.load(tmp_path / "authors.npz")
    x, u = np.array([1.0, 2.0]), np.array([[3.0, 4.0]])
    want = coef @ np.array([1.0, 2.0, 3.0, 4.0, 0.2]) + [0.1, -0.1]
    np.testing.assert_allclose(m.mean(x, u)[0], want, rtol=1e-12)


def test_bad_model_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        LinearStateModel.load(tmp_path / "missing.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 this is not a zip")
    with pytest.raises(ValueError, match="not a valid"):
        LinearStateModel.load(tmp_path / "corrupt.npz")
    np.savez(tmp_path / "shape.npz", coef=np.zeros((2, 4)), intercept=np.zeros(2))
    with pytest.raises(ValueError, match=r"coef \(2, 5\)"):
        LinearStateModel.load(tmp_path / "shape.npz")
    np.savez(tmp_path / "keys.npz", weights=np.zeros((2, 5)))
    with pytest.raises(ValueError, match="lacks 'coef'"):
        LinearStateModel.load(tmp_path / "keys.npz")
    np.savez(tmp_path / "nan.npz", coef=np.full((2, 5), np.nan), intercept=np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        LinearStateModel.load(tmp_path / "nan.npz")
