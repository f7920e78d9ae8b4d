"""Closed loop with the vision sensor, and the safe reaction when the pose is unknown."""

import math

import numpy as np

from fepilot.perception.sensor import SafeReaction, VisionSensor
from fepilot.sim.track import Track


def test_closed_loop_stays_in_lane() -> None:
    tr = Track.loop()
    sensor = VisionSensor(tr, dt=0.1)
    rng = np.random.default_rng(1)
    x, y, th = tr.pose_at(0.0, 0.03, 0.1)
    cmd = (0.0, 0.0)
    worst = 0.0
    safe = SafeReaction("stop")
    for _ in range(150):  # 15 s at 0.2 m/s: about 3 m, through two corners
        d, phi, conf = sensor.measure(x, y, th, cmd, rng)
        v = 0.2
        omega = -6.0 * d - 3.0 * phi + v * sensor.estimator.filter.curvature  # a simple P law
        cmd = safe.apply(v, omega, conf is not None)
        # unicycle, exact for a held command
        vv, ww = cmd
        for _k in range(10):
            x += vv * math.cos(th) * 0.01
            y += vv * math.sin(th) * 0.01
            th += ww * 0.01
        worst = max(worst, abs(tr.lane_pose(x, y, th).d))
    assert worst < 0.08  # never leaves the 0.21 m lane (half width 0.105 m)
    assert tr.lane_pose(x, y, th).s > 2.0


def test_unknown_when_nothing_visible() -> None:
    tr = Track.loop()
    sensor = VisionSensor(tr)
    _, ymin, xmax, ymax = tr.bounds()
    # beyond the track, looking away from it at the empty floor
    m = sensor.measure(xmax + 1.0, 0.5 * (ymin + ymax), 0.0, None, None)
    assert m.confidence is None and math.isfinite(m.d) and math.isfinite(m.phi)
    assert SafeReaction("stop").apply(0.2, 1.0, False) == (0.0, 0.0)
    assert SafeReaction("slow", 0.5).apply(0.2, 1.0, False) == (0.1, 0.5)
    assert SafeReaction().apply(float("nan"), 0.0, True) == (0.0, 0.0)
