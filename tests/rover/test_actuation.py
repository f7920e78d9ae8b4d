"""Actuation taps against numerical integration and the simulator; the command-history context."""

import math

import numpy as np
import pytest
from scipy import integrate

from fepilot.rover.actuation import EnvContext, actuation_taps, step_integral
from fepilot.sim.vehicle import VehicleConfig, step_response_taps

DT = 0.2


def _numeric_taps(delay, lag, dt=DT, H=8, n=20_000):
    """Mean over [0, dt] of the response to a unit command held j periods back (midpoint rule),
    with the tail beyond H folded into the last tap."""
    t = (np.arange(n) + 0.5) / n * dt

    def r(s):  # unit-step response of dead time + first-order lag
        s = s - delay
        if lag == 0:
            return (s > 0).astype(float)
        return np.where(s > 0, -np.expm1(-np.maximum(s, 0.0) / lag), 0.0)

    c = np.array([np.mean(r(t + j * dt) - r(t + (j - 1) * dt)) for j in range(H + 1)])
    c[-1] = 1.0 - c[:-1].sum()
    return c


@pytest.mark.parametrize("delay, lag", [(0.0, 0.0), (0.15, 0.2), (0.15, 0.25), (0.07, 0.33),
                                        (0.3, 0.0), (0.0, 0.4), (0.12, 0.27)])
def test_taps_match_numerical_integration(delay, lag):
    c = actuation_taps(delay, lag, DT, 8)
    assert c.shape == (9,) and c.sum() == pytest.approx(1.0, abs=1e-15) and np.all(c >= 0)
    np.testing.assert_allclose(c, _numeric_taps(delay, lag), atol=2e-5)  # midpoint error ~ h^2


def test_step_integral_matches_quadrature():
    for delay, lag in ((0.15, 0.2), (0.0, 0.4), (0.1, 0.0)):
        for t in (0.05, 0.2, 0.61):
            def r(s, delay=delay, lag=lag):
                return (s > delay) * (1 - math.exp(-(s - delay) / lag)) if lag else float(s > delay)

            ref = integrate.quad(r, 0, t, points=[delay])[0]
            assert float(step_integral(t, delay, lag)) == pytest.approx(ref, abs=1e-10)


def test_taps_match_the_simulators_step_response():
    cfg = VehicleConfig(delay=0.15, lag_v=0.2, lag_omega=0.25, speed_gain=0.7, turn_gain=0.45)
    h_v, h_w = step_response_taps(cfg, 8)
    np.testing.assert_allclose(actuation_taps(0.15, 0.2, DT, 8)[:8], h_v / 0.7, rtol=1e-9)
    np.testing.assert_allclose(actuation_taps(0.15, 0.25, DT, 8)[:8], h_w / 0.45, rtol=1e-9)


def test_no_delay_no_lag_is_exactly_the_identity_filter_and_batching():
    assert actuation_taps(0.0, 0.0, DT, 5).tolist() == [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert actuation_taps(0.2, 0.0, DT, 3).tolist() == [0.0, 1.0, 0.0, 0.0]  # one period late
    delays, lags = np.meshgrid([0.0, 0.1, 0.3], [0.0, 0.2], indexing="ij")
    batch = actuation_taps(delays, lags, DT, 8)
    assert batch.shape == (3, 2, 9)
    for i in range(3):
        for j in range(2):
            assert np.array_equal(batch[i, j], actuation_taps(delays[i, j], lags[i, j], DT, 8))
    with pytest.raises(ValueError):
        actuation_taps(-0.1, 0.0, DT, 8)


def test_context_history_pads_truncates_and_validates():
    ctx = EnvContext(u_hist=[(0.1, 0.5), (0.2, -1.0)], kappa=float("nan"))
    assert ctx.kappa == 0.0 and ctx.u_prev == (0.1, 0.5)
    np.testing.assert_array_equal(ctx.history(4), [[0.1, 0.5], [0.2, -1.0], [0, 0], [0, 0]])
    np.testing.assert_array_equal(ctx.history(1), [[0.1, 0.5]])
    assert EnvContext(u_hist=np.array([0.2, 0.3])).u_hist == ((0.2, 0.3),)  # one command
    assert EnvContext().u_hist == ((0.0, 0.0),) * 8 and EnvContext(u_hist=()).u_prev == (0, 0)
    assert EnvContext(u_hist=np.zeros((0, 2))).history(2).shape == (2, 2)
    for bad in ([(np.nan, 0.0)], np.zeros((2, 3))):
        with pytest.raises(ValueError, match="u_hist"):
            EnvContext(u_hist=bad)
    with pytest.raises(ValueError, match="kappa"):
        EnvContext(kappa=math.inf)
    with pytest.raises(AttributeError):
        ctx.u_prev = (0.0, 0.0)  # type: ignore[misc]
