"""The online pitch correction: its decision rule on known agreement curves, and on our
renderer a calibration whose pitch is off by 1.5 deg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fepilot.perception.estimator import LanePoseEstimator
from fepilot.perception.pitch_search import (
    LaneWidthSearch,
    LaneWidthSearchConfig,
    PitchSearch,
    PitchSearchConfig,
)
from fepilot.rover.camera import CameraCalibration, CameraMount
from fepilot.sim.camera import Camera, Effects
from fepilot.sim.track import Track, TrackGeometry, wrap_angle


def climb(search: PitchSearch, agreement, rounds: int, rng: np.random.Generator,
          noise: float = 0.0) -> list[float]:
    """Feed ``rounds`` rounds of log-agreement log a(delta) + the frame's common noise + each
    candidate's own noise; the corrections in use after each round."""
    path = []
    for _ in range(rounds):
        common = rng.normal(0, 1.0)
        while True:
            due = search.due()
            if due is None:  # not this frame's turn
                continue
            j, _start = due
            delta = float(search.candidates_deg[j])
            search.record(math.exp(common + math.log(agreement(delta)) + rng.normal(0, noise)))
            if not search._round:
                break
        path.append(search.correction_deg)
    return path


@pytest.mark.parametrize(("curvature", "stop"), [(0.2, -1.0), (0.06, -0.5)])
def test_climbs_while_a_step_gains_more_than_prior_and_margin(curvature: float,
                                                               stop: float) -> None:
    """log a(delta) = -c (delta + 1.2)^2. A step from delta to delta' gains
    c ((delta + 1.2)^2 - (delta' + 1.2)^2) - 0.02 (delta'^2 - delta^2); the search steps
    while that exceeds 0.02: c = 0.2: 0 -> -0.5 (0.185), -0.5 -> -1 (0.075), not -1.5
    (-0.035); c = 0.06: 0 -> -0.5 (0.052), not -1 (0.012)."""
    rng = np.random.default_rng(1)
    search = PitchSearch()
    path = climb(search, lambda d: math.exp(-curvature * (d + 1.2) ** 2), 400, rng,
                 noise=0.1)
    assert set(path[250:]) == {stop}


def test_a_flat_or_weak_agreement_keeps_the_calibration() -> None:
    rng = np.random.default_rng(2)
    flat = PitchSearch()
    assert set(climb(flat, lambda d: 0.3, 300, rng, noise=0.15)) == {0.0}
    # a peak at 0.3 deg: stepping to 0.5 gains less than prior x 0.25 + margin
    weak = PitchSearch()
    assert set(climb(weak, lambda d: math.exp(-0.06 * (d - 0.3) ** 2), 300, rng,
                     noise=0.1)) == {0.0}


def test_grid_ends_and_abandoned_rounds() -> None:
    rng = np.random.default_rng(3)
    search = PitchSearch(PitchSearchConfig(span_deg=1.0, every=1))
    path = climb(search, lambda d: math.exp(-0.5 * (d - 3.0) ** 2), 300, rng)
    assert path[-1] == pytest.approx(1.0)  # the end of the grid, not beyond
    assert search.candidates_deg.tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert search.due() == (search.index, True)
    search.record(0.5)
    search.record(None)  # no votes: the round is dropped
    assert search.due() == (search.index, True)
    assert PitchSearch(PitchSearchConfig(span_deg=0.0)).due() is None
    width = LaneWidthSearch()
    np.testing.assert_allclose(width.candidates, [-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03])
    assert width.offset_m == 0.0
    with pytest.raises(ValueError):
        LaneWidthSearchConfig(span_m=0.5)
    with pytest.raises(ValueError):
        PitchSearchConfig(step_deg=0.0)


def test_pitched_is_the_calibration_of_the_turned_mount() -> None:
    """pitched(delta) against a calibration built from a mount pitched delta further down
    (the camera's centre is the mount's; the floor points of the same pixels agree)."""
    m = CameraMount(height=0.1, pitch_deg=18.0, x_offset=0.06)
    cal = CameraCalibration.from_fov(640, 480, 100.0, m)
    uv = np.array([[u, v] for u in (40.0, 320.0, 600.0) for v in (300.0, 400.0, 470.0)])
    for delta in (-1.5, 0.7):
        turned = CameraCalibration.from_fov(640, 480, 100.0,
                                            CameraMount(0.1, 18.0 + delta, 0.06))
        g1, ok1 = cal.pitched(delta).image_to_ground(uv)
        g2, ok2 = turned.image_to_ground(uv)
        assert ok1.all() and ok2.all()
        np.testing.assert_allclose(g1, g2, atol=1e-6)
    assert cal.pitched(0.0) is cal


def drive(calibration: CameraCalibration, camera: Camera, search: PitchSearchConfig | None,
          frames: int, track: Track | None = None,
          width_search: LaneWidthSearchConfig | None = None
          ) -> tuple[np.ndarray, LanePoseEstimator]:
    """A plain video of a loop (default the paper's; no motion given), weaving +-4 cm /
    +-0.25 rad at 0.22 m/s, 20 fps; rows (curve, |d err|, |phi err|) after the first 10 s."""
    track = track or Track.loop()
    est = LanePoseEstimator(calibration, pitch_search=search, lane_width_search=width_search)
    rows = []
    for i in range(frames):
        t = 0.05 * i
        x, y, th = track.pose_at(0.22 * t, 0.04 * math.sin(2 * math.pi * t / 5.3),
                                 0.25 * math.sin(2 * math.pi * t / 3.7 + 1.0))
        truth = track.lane_pose(x, y, th)
        e = est.process(camera.render(track, x, y, th), 0.05)
        if t >= 10.0:
            rows.append((truth.segment == "curve", abs(e.d - truth.d),
                         abs(float(wrap_angle(e.phi - truth.phi)))))
    return np.array(rows), est


def test_a_mount_that_moved_is_corrected_on_our_renderer() -> None:
    """The camera looks 1.5 deg less down than its calibration says: the search (scoring a
    candidate every frame, to be quick) finds a correction within 0.5 deg of -1.5, and the
    heading on straights gets better; with the
    true calibration it stays within one step of 0 (the agreement is flat there: on this
    renderer it may take -0.5), and as accurate."""
    true = CameraCalibration.from_fov(640, 480, 100.0, CameraMount(0.1, 18.0, 0.06))
    reported = CameraCalibration.from_fov(640, 480, 100.0, CameraMount(0.1, 19.5, 0.06))
    camera = Camera(true, effects=Effects.none())
    every = PitchSearchConfig(every=1)  # a candidate every frame: three times the rounds
    _, est = drive(reported, camera, every, 400)
    assert -2.0 <= est.pitch_search.correction_deg <= -1.0
    # the corrected calibration puts the floor within 0.3-0.5 m where the true one does
    uv = np.array([[u, v] for u in np.linspace(100, 540, 8) for v in np.linspace(180, 270, 6)])
    g_true, ok = true.image_to_ground(uv)
    near = ok & (g_true[:, 0] > 0.3) & (g_true[:, 0] < 0.5)
    assert near.sum() > 8
    found = reported.pitched(est.pitch_search.correction_deg)
    off = np.hypot(*(reported.image_to_ground(uv)[0] - g_true)[near].T).mean()
    on = np.hypot(*(found.image_to_ground(uv)[0] - g_true)[near].T).mean()
    assert on < 0.5 * off
    exact_on, exact = drive(true, camera, every, 400)
    exact_off, _ = drive(true, camera, PitchSearchConfig(span_deg=0.0), 400)
    assert abs(exact.pitch_search.correction_deg) <= 0.5
    s_on, s_off = exact_on[:, 0] == 0, exact_off[:, 0] == 0
    assert np.median(exact_on[s_on, 2]) <= np.median(exact_off[s_off, 2]) + 0.005
    assert np.median(exact_on[s_on, 1]) <= np.median(exact_off[s_off, 1]) + 0.002


def test_a_lane_wider_than_assumed_is_found_on_our_renderer() -> None:
    """A 0.235 m lane seen with the default 0.21 m geometry: the lane-width search (scoring
    every frame) ends within a step of +0.025 m and the lateral error shrinks; on a lane of
    the assumed width it stays within a step of 0."""
    camera = Camera(effects=Effects.none())
    fast = LaneWidthSearchConfig(every=1)
    no_pitch = PitchSearchConfig(span_deg=0.0)

    def run(lane_width: float, search: LaneWidthSearchConfig) -> tuple[np.ndarray, float]:
        rows, est = drive(camera.calibration, camera, no_pitch, 300,
                          Track.loop(TrackGeometry(lane_width=lane_width)), search)
        return rows[:, 1], est.filter.geometry.lane_width - 0.21

    wide_on, found = run(0.235, fast)
    wide_off, _ = run(0.235, LaneWidthSearchConfig(span_m=0.0))
    assert 0.015 - 1e-9 <= found <= 0.035 + 1e-9
    assert np.median(wide_on) < np.median(wide_off)
    _, kept = run(0.21, fast)
    assert abs(kept) <= 0.01 + 1e-9
