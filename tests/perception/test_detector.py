"""Detector shrink and ground projection against direct OpenCV / calibration computations."""

import cv2
import numpy as np
import pytest

from fepilot.perception.detector import WHITE, Segments
from fepilot.perception.estimator import LanePoseEstimator
from fepilot.perception.votes import GroundSegments
from fepilot.sim.camera import Camera, Effects
from fepilot.sim.track import Track


def test_shrink_is_the_area_average() -> None:
    tr = Track.loop()
    cam = Camera()
    frame = cam.render(tr, *tr.pose_at(0.4, 0.02, 0.1), np.random.default_rng(2))
    est = LanePoseEstimator(cam.calibration)
    est.process(frame)
    det = est._detector
    small = det.shrink(frame)
    top = det.row0 * 4
    direct = cv2.resize(frame[top:], (160, 120 - det.row0), interpolation=cv2.INTER_AREA)
    assert small.shape == direct.shape
    assert np.abs(small.astype(int) - direct).max() <= 1


def _projected(pts: np.ndarray) -> tuple[Camera, GroundSegments, np.ndarray]:
    """Processing-image segments (N, 2, 2) projected by the estimator, and (independent)
    each end point's frame pixel centre through the calibration."""
    cam = Camera()
    est = LanePoseEstimator(cam.calibration)
    est.process(np.zeros((480, 640, 3), np.uint8))
    ground = est.project(Segments(pts.astype(np.float64), np.full(len(pts), WHITE),
                                  np.ones(len(pts))))
    g, ok = cam.calibration.image_to_ground((pts.reshape(-1, 2) + 0.5) * 4.0 - 0.5)
    assert ok.all()
    return cam, ground, g


def test_projection_table_matches_the_calibration() -> None:
    rng = np.random.default_rng(0)
    pts = np.stack([rng.integers(10, 150, (20, 2)), rng.integers(70, 119, (20, 2))], axis=-1)
    cam, ground, g = _projected(pts)
    np.testing.assert_allclose(ground.points.reshape(-1, 2), g, atol=1e-9)
    # the paint side: side +1 (image normal (-dv, du)) must be the floor side of the forward
    # segment on which a point 1.5 px along that normal from the image middle lands, both
    # projected directly
    t = pts[:, 1] - pts[:, 0]
    mid = pts.mean(axis=1)
    side_px = mid + 1.5 * np.stack([-t[:, 1], t[:, 0]], 1) / np.hypot(t[:, 0], t[:, 1])[:, None]
    gp, _ = cam.calibration.image_to_ground((side_px + 0.5) * 4.0 - 0.5)
    gm, _ = cam.calibration.image_to_ground((mid + 0.5) * 4.0 - 0.5)
    g1, g2 = ground.points[:, 0], ground.points[:, 1]
    tg = (g2 - g1) * np.where(g2[:, :1] < g1[:, :1], -1.0, 1.0)
    rel = gp - gm
    left = tg[:, 0] * rel[:, 1] - tg[:, 1] * rel[:, 0] > 0
    np.testing.assert_array_equal(ground.paint_left, left)


def test_sub_pixel_end_points_interpolate_the_calibration() -> None:
    # refined segments have sub-pixel end points: the table is interpolated bilinearly; the
    # floor map is smooth, so within the floor in range that is within a millimetre
    rng = np.random.default_rng(1)
    pts = np.stack([rng.uniform(10, 150, (30, 2)), rng.uniform(80, 118, (30, 2))], axis=-1)
    _, ground, g = _projected(pts)
    assert (ground.weight > 0).all()
    near = np.hypot(g[:, 0], g[:, 1]) <= 0.6
    assert near.sum() >= 30
    err = np.abs(ground.points.reshape(-1, 2) - g)[near]
    assert err.max() < 1e-3


def _paint_masks(cam: Camera, tr: Track, pose: tuple[float, float, float],
                 est: LanePoseEstimator) -> tuple[np.ndarray, np.ndarray]:
    """Where white and yellow paint truly are in the processing band: the clean render's
    pixels close to the two paint colours of the appearance (independent of the detector)."""
    clean = Camera(cam.calibration, cam.appearance, Effects.none()).render(tr, *pose)
    small = est._detector.shrink(clean).astype(np.int64)
    app = cam.appearance
    near = [np.abs(small - np.array(c)).max(axis=2) < 40 for c in (app.white, app.yellow)]
    roi = est._detector._roi8 > 0
    return near[0] & roi, near[1] & roi


@pytest.mark.parametrize("gains", [(1.0, 1.0, 1.0), (1.35, 1.0, 0.7), (0.7, 0.95, 1.35),
                                   (0.45, 0.45, 0.45), (0.6, 0.5, 0.4)])
def test_masks_follow_colour_casts_and_exposure(gains: tuple[float, float, float]) -> None:
    # a white-balance cast or a dark exposure applied to the frame must not change what is
    # paint: the masks stay close to the true paint (IoU), white and yellow stay apart
    tr = Track.loop()
    cam = Camera()
    pose = tr.pose_at(0.5, 0.02, 0.1)
    est = LanePoseEstimator(cam.calibration)
    est.process(np.zeros((480, 640, 3), np.uint8))
    true_w, true_y = _paint_masks(cam, tr, pose, est)
    frame = Camera(cam.calibration, cam.appearance, Effects.none()).render(tr, *pose)
    cast = np.clip(frame.astype(np.float64) * np.array(gains), 0, 255).astype(np.uint8)
    est.process(cast)
    m = est.masks
    for mask, truth in ((m["white"] > 0, true_w), (m["yellow"] > 0, true_y)):
        iou = (mask & truth).sum() / max((mask | truth).sum(), 1)
        assert iou > 0.6, (gains, iou)
    assert (m["white"] > 0)[true_y].mean() <= 0.2  # yellow paint is not taken for white


def test_short_segments_take_the_direction_of_the_painted_edge() -> None:
    # short white dashes at a known slant on grey (drawn 8x larger and area-averaged, so the
    # edges are anti-aliased as a camera's): a few-pixel Hough segment's end points are
    # quantized to the pixel grid, its gradient direction is not
    from fepilot.perception.detector import DetectorConfig, LineDetector

    angle = 0.12  # rad from the image's rows
    big = np.full((120 * 8, 160 * 8, 3), 90, np.uint8)
    c, s = np.cos(angle), np.sin(angle)
    for cx in range(20, 150, 16):
        for cy in (30, 60, 90):
            corners = np.array([[-3.0, -1.5], [3.0, -1.5], [3.0, 1.5], [-3.0, 1.5]]) @ \
                np.array([[c, s], [-s, c]])
            poly = np.rint((corners + np.array([cx, cy])) * 8).astype(np.int32)
            cv2.fillPoly(big, [poly], (235, 235, 235), cv2.LINE_AA)
    small = cv2.resize(big, (160, 120), interpolation=cv2.INTER_AREA)

    def errors(cfg: DetectorConfig) -> np.ndarray:
        segs = LineDetector(cfg).detect(small)
        keep = segs.color == WHITE
        t = segs.points[keep, 1] - segs.points[keep, 0]
        along = np.abs(np.cos(np.arctan2(t[:, 1], t[:, 0]) - angle)) > 0.9  # long sides only
        err = np.arctan2(t[:, 1], t[:, 0]) - angle
        err -= np.pi * np.rint(err / np.pi)
        return np.abs(err[along])

    refined, raw = errors(DetectorConfig()), errors(DetectorConfig(refine_direction=0.0))
    assert len(refined) >= 20 and len(raw) >= 20
    # the raw segments run along the pixel rows (the full 0.12 rad off); the refined ones
    # follow the edge but for the dash corners inside their end windows
    assert np.median(raw) > 0.1
    assert np.median(refined) < 0.4 * np.median(raw)
