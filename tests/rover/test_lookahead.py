"""The rover's look-ahead: its cost-to-go against an independent computation (the one-step
policy's free energy on the grid, interpolated by scipy), its cache, and its limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from fepilot import Controller
from fepilot.rover.env_model import LearnedLaneModel, LearnedLaneModelConfig
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.lookahead import D_MAX, PHI_MAX
from fepilot.rover.preferences import Preference


@pytest.mark.parametrize("pref", ["F", "L"])
def test_two_step_loss_adds_the_interpolated_one_step_free_energy(pref: str) -> None:
    n = 11
    one = Controller.from_preset("full_lap")
    two = Controller.from_preset("full_lap", horizon=2, horizon_grid=n)
    d, phi = np.linspace(-D_MAX, D_MAX, n), np.linspace(-PHI_MAX, PHI_MAX, n)
    # V_1 = -log Z of the one-step problem (Lemma 1 iii), from the H = 1 policy at each node
    V1 = np.array([[one.policy([a, b], pref).free_energy for b in phi] for a in d])
    interp = RegularGridInterpolator((d, phi), V1, method="linear")
    rng = np.random.default_rng(0)
    for x in rng.uniform([-0.08, -0.5], [0.08, 0.5], (5, 2)):
        nxt = unicycle_lane_step(x, one.actions, one.params.dt)  # (M, 2)
        nxt = np.clip(nxt, [d[0], phi[0]], [d[-1], phi[-1]])
        want = one.policy(x, pref).loss + interp(nxt)
        np.testing.assert_allclose(two.policy(x, pref).loss, want, rtol=1e-9, atol=1e-9)


def test_values_are_computed_once_per_preference() -> None:
    ctrl = Controller.from_preset("full_lap", horizon=3, horizon_grid=9)
    la = ctrl._lookahead
    assert la is not None
    first = la.values(Preference.FORWARD)
    assert la.values(Preference.FORWARD) is first
    assert la.values(Preference.LEFT) is not first


def test_horizon_needs_the_fixed_model() -> None:
    with pytest.raises(ValueError, match="horizon"):
        Controller(Controller.from_preset("full_lap").params.replace(horizon=3),
                   environment_model=LearnedLaneModel(LearnedLaneModelConfig(dt=0.2)))


def test_the_curved_unicycle_matches_a_vehicle_on_an_arc() -> None:
    """Drive the exact unicycle in world coordinates on a circular road for one period and
    read the lane pose off the track geometry: the Frenet step agrees to second order."""
    from fepilot.sim.track import Track, TrackGeometry

    geo = TrackGeometry()
    dt = 0.2
    for k_road in (2.0, -1.5):
        track = Track([(3.0, k_road)], (0.0, 0.0, 0.0), closed=False, geometry=geo, name="arc")
        kappa = float(track.curvature_at(1.0))  # the right lane's centre line
        for d0, phi0, v, w in ((0.02, 0.1, 0.2, 0.5), (-0.03, -0.2, 0.15, -1.0),
                               (0.0, 0.0, 0.25, 0.0)):
            x, y, th = track.pose_at(1.0, d0, phi0)
            if abs(w) > 1e-12:  # the exact unicycle in the world
                xn = x + v / w * (np.sin(th + w * dt) - np.sin(th))
                yn = y - v / w * (np.cos(th + w * dt) - np.cos(th))
            else:
                xn, yn = x + v * dt * np.cos(th), y + v * dt * np.sin(th)
            truth = track.lane_pose(xn, yn, th + w * dt)
            got = unicycle_lane_step(np.array([d0, phi0]), np.array([[v, w]]), dt, kappa)[0]
            step = v * dt
            straight = unicycle_lane_step(np.array([d0, phi0]), np.array([[v, w]]), dt)[0]
            err, err0 = np.abs(got - [truth.d, truth.phi]), np.abs(straight - [truth.d, truth.phi])
            assert err[0] < 0.05 * abs(kappa) * step**2 + 1e-9  # the straight model: ~0.5
            assert err[1] < 0.05 * abs(kappa) * step + 1e-9  # the straight model: ~1
            if v > 0:
                assert np.all(err < err0)


def test_preview_stages_follow_the_road_ahead() -> None:
    """H = 3 with the road turning at the second stage: V_2 on the curve, V_1 from the
    straight stage's loss plus V_2 interpolated by scipy at the straight road's next states."""
    from fepilot.rover.actuation import EnvContext

    n, kappa = 11, 1.8
    ctrl = Controller.from_preset("full_lap", horizon=3, horizon_grid=n, preview=True)
    la = ctrl._lookahead
    assert la is not None
    d, phi = la.d, la.phi
    grid = la.grid
    pref = Preference.FORWARD
    curve = Controller.from_preset("full_lap", preview=True)  # the one-step problem on the curve
    V2 = np.array([curve.policy(x, pref, context=EnvContext(kappa=kappa)).free_energy
                   for x in grid])
    interp = RegularGridInterpolator((d, phi), V2.reshape(n, n), method="linear")
    straight = Controller.from_preset("full_lap", preview=True)
    V1 = []
    for x in grid:
        nxt = np.clip(unicycle_lane_step(x, ctrl.actions, ctrl.params.dt),
                      [d[0], phi[0]], [d[-1], phi[-1]])
        l1 = straight.policy(x, pref, context=EnvContext(kappa=0.0)).loss + interp(nxt)
        lq = straight._log_q_u[pref]
        V1.append(-np.log(np.sum(np.exp(lq - l1))))
    got = la.values(pref, EnvContext(kappa=0.0, kappa_ahead=(0.0, kappa)))
    np.testing.assert_allclose(got, V1, rtol=1e-9, atol=1e-9)
    # no preview given: the current road is held for every stage; a straight road is the paper's
    held = la.values(pref, EnvContext(kappa=0.0))
    plain = Controller.from_preset("full_lap", horizon=3, horizon_grid=n)._lookahead
    assert plain is not None
    np.testing.assert_allclose(held, plain.values(pref), rtol=1e-12)


def test_truth_sensor_previews_the_curvature_ahead() -> None:
    from fepilot.sim.sensors import TruthSensor
    from fepilot.sim.track import Track

    track = Track.loop()
    ahead = (0.2, 0.6, 1.2)
    sensor = TruthSensor(preview=ahead)
    s0 = float(track.s0[1]) - 0.5  # half a metre before the second piece
    pose = track.pose_at(s0)
    sensor.measure(track, pose, None, t=0.0, command=(0.0, 0.0))
    for k, ds in zip(sensor.kappa_ahead, ahead, strict=True):
        lp = track.lane_pose(*track.pose_at(s0 + ds))  # the geometry at that station
        assert k == pytest.approx(float(lp.curvature), abs=1e-9)
