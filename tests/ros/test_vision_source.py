"""The camera pose source without ROS: JPEG frames of known pose -> estimator -> drive loop."""

from __future__ import annotations

import functools
import math
import threading
from typing import Any

import cv2
import numpy as np
import pytest

from fepilot import Controller
from fepilot.drive.loop import DriveLoop
from fepilot.perception.estimator import LaneEstimate, LanePoseEstimator
from fepilot.ros.config import NodeConfig
from fepilot.ros.vision import CameraPoseSource, FrameResult, decode_jpeg
from fepilot.rover.camera import CameraCalibration
from fepilot.rover.preferences import Preference
from fepilot.sim.camera import Camera
from fepilot.sim.track import Track
from tests.support import wait_until

TRACK = Track.straight(6.0)
# Accuracy of one estimate of a clean, static frame (JPEG quality 90): the estimator's accuracy
# test on rendered drives has p95 errors of 11 mm and 0.08 rad (docs/perception.md); these
# bounds are about twice that. A broken plumbing (colour order, image size, calibration) is off
# by several centimetres or tenths of a radian.
D_TOL, PHI_TOL = 0.02, 0.15


@functools.cache
def _camera() -> Camera:
    return Camera()


@functools.cache
def _jpeg(pose: tuple[float, float], s: float = 1.0, quality: int = 90) -> bytes:
    x, y, theta = TRACK.pose_at(s, *pose)
    ok, buf = cv2.imencode(".jpg", _camera().render(TRACK, x, y, theta),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


def _blank() -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((480, 640, 3), 90, np.uint8))
    assert ok
    return buf.tobytes()


class RecordingEstimator(LanePoseEstimator):
    """The real estimator, keeping the (dt, v, omega) of every call."""

    def __init__(self, fail: bool = False) -> None:
        super().__init__(CameraCalibration.default())
        self.calls: list[tuple[float | None, float | None, float | None]] = []
        self.resets = 0
        self.fail = fail

    def process(self, frame: Any, dt: float | None = None, v: float | None = None,
                omega: float | None = None) -> LaneEstimate:
        self.calls.append((dt, v, omega))
        if self.fail:
            raise RuntimeError("estimator broke")
        return super().process(frame, dt, v, omega)

    def reset(self) -> None:
        self.resets += 1
        super().reset()



def _source(ctrl: Controller, estimator: LanePoseEstimator | None = None,
            **kw: Any) -> tuple[CameraPoseSource, DriveLoop]:
    config = NodeConfig(robot="testbot", perception="vision").drive_config()
    loop = DriveLoop(ctrl, config, clock=lambda: 0.0)
    est = estimator if estimator is not None else LanePoseEstimator(CameraCalibration.default())
    return CameraPoseSource(est, loop, wall_clock=lambda: 100.0, **kw), loop


def test_decode_jpeg_accepts_images_and_rejects_garbage() -> None:
    data = _jpeg((0.0, 0.0))
    frame = decode_jpeg(data)
    assert frame is not None and frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    for bad in (b"", b"not a jpeg", b"\xff\xd8\xff\xe0" + bytes(200), bytes(range(256)) * 8):
        assert decode_jpeg(bad) is None


@pytest.mark.parametrize("pose", [(0.0, 0.0), (-0.04, -0.1), (0.02, 0.1)])
def test_a_frame_of_known_pose_drives_the_loop(ctrl: Controller, oracle: Controller,
                                               pose: tuple[float, float]) -> None:
    source, loop = _source(ctrl)
    loop.on_gesture("F", now=0.0)
    for k in range(6):  # the same view, the robot standing still
        source.submit(_jpeg(pose), stamp=10.0 + 0.05 * k, now=0.05 * k)
        r = source.process_pending()
        assert r is not None
    assert r.accepted and r.estimate.known
    assert abs(r.d - pose[0]) <= D_TOL and abs(r.phi - pose[1]) <= PHI_TOL
    assert (r.d, r.phi) == (float(np.float32(r.estimate.d)), float(np.float32(r.estimate.phi)))
    assert r.latency_s == pytest.approx(100.0 - 10.25)
    s = loop.step(now=0.3)
    assert s.reason == "control" and s.pose == (r.d, r.phi)  # exactly the published values
    assert (s.v, s.omega) == oracle.act(np.array([r.d, r.phi]), Preference.FORWARD)


def test_the_estimator_gets_dt_and_the_last_command(ctrl: Controller) -> None:
    est = RecordingEstimator()
    source, _ = _source(ctrl, est, max_gap_s=1.0)
    frame = _jpeg((0.0, 0.0))
    source.submit(frame, stamp=10.0, now=0.0)
    source.process_pending()
    source.command_sent(0.2, -0.5)
    source.submit(frame, stamp=10.05, now=0.2)  # dt from the camera's stamps, not arrival
    source.process_pending()
    source.command_sent(0.1, 0.3)
    source.submit(frame, stamp=0.0, now=0.3)  # no stamp: arrival times
    source.process_pending()
    source.submit(frame, stamp=12.0, now=2.0)  # a gap of 1.7 s: the belief starts afresh
    source.process_pending()
    assert est.calls[0] == (None, None, None)
    assert est.calls[1][0] == pytest.approx(0.05) and est.calls[1][1:] == (0.2, -0.5)
    assert est.calls[2][0] == pytest.approx(0.1) and est.calls[2][1:] == (0.1, 0.3)
    assert est.calls[3] == (None, None, None) and est.resets == 1


def test_latest_frame_wins(ctrl: Controller) -> None:
    est = RecordingEstimator()
    source, _ = _source(ctrl, est)
    for k in range(3):
        source.submit(_jpeg((0.0, 0.0)), stamp=10.0 + k, now=float(k))
    r = source.process_pending()
    assert r is not None and r.seq == 3 and r.stamp == 12.0
    assert source.process_pending() is None
    st = source.stats
    assert (st.received, st.estimated, st.superseded) == (3, 1, 2)
    assert len(est.calls) == 1


def test_garbage_is_counted_and_skipped(ctrl: Controller) -> None:
    warnings: list[str] = []
    source, loop = _source(ctrl, on_warning=warnings.append)
    loop.on_gesture("F", now=0.0)
    source.submit(b"\xff\xd8 garbage", stamp=10.0, now=0.0)
    assert source.process_pending() is None
    assert loop.step(now=0.1).reason == "no_pose"
    source.submit(_jpeg((0.0, 0.0)), stamp=10.1, now=0.1)
    assert source.process_pending() is not None
    source.submit(b"", stamp=10.2, now=0.2)
    source.process_pending()
    assert loop.step(now=0.3).reason == "control"  # the last good frame still counts
    st = source.stats
    assert (st.received, st.estimated, st.undecodable) == (3, 1, 2)
    assert len(warnings) == 1 and "not a decodable image" in warnings[0]  # the first one
    assert "2 undecodable" in st.summary()


def test_unknown_stops_at_once_and_a_good_frame_resumes(ctrl: Controller) -> None:
    source, loop = _source(ctrl)
    loop.on_gesture("F", now=0.0)
    good, blank = _jpeg((0.0, 0.0)), _blank()
    t = 0.0
    for _ in range(3):
        source.submit(good, stamp=10.0 + t, now=t)
        source.process_pending()
        t += 0.05
    assert loop.step(now=t).moving
    results: list[FrameResult] = []
    while not results or results[-1].accepted:  # nothing to see: the estimator gives up
        source.submit(blank, stamp=10.0 + t, now=t)
        r = source.process_pending()
        assert r is not None
        results.append(r)
        t += 0.05
        assert len(results) < 20
    assert math.isfinite(results[-1].d) and math.isfinite(results[-1].phi)
    s = loop.step(now=t)  # long before the pose timeout
    assert (s.v, s.omega, s.reason) == (0.0, 0.0, "unknown_pose")
    assert source.stats.unknown >= 1
    for _ in range(10):
        source.submit(good, stamp=10.0 + t, now=t)
        r = source.process_pending()
        t += 0.05
        if r is not None and r.accepted:
            break
    assert r is not None and r.accepted
    assert loop.step(now=t).reason == "control"


def test_an_estimator_error_is_unknown_not_a_crash(ctrl: Controller) -> None:
    warnings: list[str] = []
    source, loop = _source(ctrl, RecordingEstimator(fail=True), on_warning=warnings.append)
    loop.on_lane_pose(0.0, 0.0, now=0.0)
    loop.on_gesture("F", now=0.0)
    source.submit(_jpeg((0.0, 0.0)), stamp=10.0, now=0.05)
    assert source.process_pending() is None
    assert loop.step(now=0.1).reason == "unknown_pose"
    assert source.stats.errors == 1 and "estimator broke" in warnings[0]


def test_a_failing_publisher_does_not_stop_the_source(ctrl: Controller) -> None:
    def on_result(r: FrameResult) -> None:
        raise OSError("publisher closed")

    source, _ = _source(ctrl, on_result=on_result)
    source.submit(_jpeg((0.0, 0.0)), stamp=10.0, now=0.0)
    assert source.process_pending() is not None
    assert source.stats.errors == 1


def test_debug_overlay_is_a_jpeg_of_the_frame(ctrl: Controller) -> None:
    source, _ = _source(ctrl, overlay=True)
    source.submit(_jpeg((0.0, 0.0)), stamp=10.0, now=0.0)
    r = source.process_pending()
    assert r is not None and r.overlay_jpeg is not None
    img = decode_jpeg(r.overlay_jpeg)
    assert img is not None and img.shape == (480, 640, 3)
    plain, _ = _source(ctrl)
    plain.submit(_jpeg((0.0, 0.0)), stamp=10.0, now=0.0)
    r2 = plain.process_pending()
    assert r2 is not None and r2.overlay_jpeg is None


def test_worker_thread_estimates_what_arrives(ctrl: Controller) -> None:
    got: list[FrameResult] = []
    threads: set[str] = set()
    done = threading.Event()

    def on_result(r: FrameResult) -> None:
        got.append(r)
        threads.add(threading.current_thread().name)
        if len(got) >= 3:
            done.set()

    source, loop = _source(ctrl, on_result=on_result)
    source.start()
    try:
        frame = _jpeg((0.01, 0.05))
        for k in range(3):
            source.submit(frame, stamp=10.0 + k, now=float(k))
            assert wait_until(lambda k=k: len(got) > k, timeout=30.0)
        assert done.is_set()
        assert threads == {"fepilot-vision"}  # not the caller's (ROS callback) thread
    finally:
        source.stop()
    assert [r.seq for r in got] == [1, 2, 3] and loop.poses_accepted == 3


@pytest.mark.parametrize(("kwargs", "match"), [({"jpeg_quality": 0}, "jpeg_quality"),
                                               ({"max_gap_s": 0.0}, "max_gap_s")])
def test_source_rejects_bad_settings(ctrl: Controller, kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _source(ctrl, **kwargs)
