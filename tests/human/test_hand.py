"""Finger states on MediaPipe's landmark fixtures, rotated, mirrored, scaled; the parser."""

from __future__ import annotations

import numpy as np
import pytest

from fepilot.human.gestures import GestureConfig, doubt_matters
from fepilot.human.hand import (
    FingerStates,
    HandGeometry,
    doubtful,
    finger_measures,
    finger_states,
    finger_states_batch,
    hand_frame,
    hand_problems,
    palm_facing,
    states_from_measures,
)
from fepilot.human.mapping import GestureMapping
from fepilot.human.pbtxt import parse_text_proto, read_landmark_fixture
from fepilot.rover.preferences import Preference

from .conftest import HANDS

P = Preference

# fixture -> (expected finger bits, expected command); from what each fixture's photo shows.
# The open hands hold the thumb against the side of the index (0.35 palm lengths from its
# knuckle): a thumb against the hand counts as folded (as in ASL "A" and "B"), and a flat palm
# is Stop whatever the thumb does.
FIXTURES = {
    "fist_landmarks.pbtxt": ("00000", P.FORWARD),
    "thumb_up_landmarks.pbtxt": ("10000", P.LEFT),
    "thumb_up_rotated_landmarks.pbtxt": ("10000", P.LEFT),
    "pointing_up_landmarks.pbtxt": ("01000", P.NONE),
    "victory_landmarks.pbtxt": ("01100", P.NONE),
    "expected_right_up_hand_landmarks.prototxt": ("01111", P.STOP),
    "expected_right_down_hand_landmarks.prototxt": ("01111", P.STOP),
}


def bits(f: FingerStates) -> str:
    return "".join(map(str, f.as_bits()))


def rotate_z(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return points @ R.T


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_finger_states_and_command(name: str) -> None:
    fx = read_landmark_fixture(HANDS / "landmarks" / name)
    want_bits, want_cmd = FIXTURES[name]
    fingers = finger_states(fx.landmarks)
    assert bits(fingers) == want_bits
    assert GestureMapping().command(fingers) is want_cmd
    if fx.world_landmarks is not None:  # MediaPipe's metric 3-D landmarks agree
        assert bits(finger_states(fx.world_landmarks)) == want_bits


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_under_rotation_mirror_and_scale(name: str) -> None:
    """In-plane rotations (every 15 degrees), mirror images, scale and shift change nothing."""
    fx = read_landmark_fixture(HANDS / "landmarks" / name)
    want = FIXTURES[name][0]
    base = fx.landmarks - fx.landmarks.mean(axis=0)
    angles = np.deg2rad(np.arange(0, 360, 15))
    rotated = np.stack([rotate_z(base, a) for a in angles])  # (24, 21, 3)
    mirrored = rotated * np.array([-1.0, 1.0, 1.0])
    scaled = 640.0 * rotated + np.array([300.0, -20.0, 0.0])
    for batch in (rotated, mirrored, scaled):
        got = finger_states_batch(batch)
        assert ["".join(map(str, row.astype(int))) for row in got] == [want] * len(angles)


def test_authors_rule_fails_where_ours_holds() -> None:
    """The authors' image-axis rule on a mirrored fist fixture reads the thumb as up (Left)."""
    fx = read_landmark_fixture(HANDS / "landmarks" / "fist_landmarks.pbtxt")
    pts = fx.landmarks * np.array([-1.0, 1.0, 1.0])  # mirror (a left hand)

    def authors(p: np.ndarray) -> tuple[int, ...]:
        thumb = int(p[4, 0] > p[3, 0])
        return (thumb, *(int(p[t, 1] < p[t - 2, 1]) for t in (8, 12, 16, 20)))

    assert authors(fx.landmarks) == (0, 0, 0, 0, 0)
    assert authors(pts) != (0, 0, 0, 0, 0)
    assert bits(finger_states(pts)) == "00000"


def flat_hand(thumb: str) -> np.ndarray:
    """MediaPipe's open right hand (fingers straight, thumb against the index), in pixels of a
    640 x 480 image, with its thumb "spread" (turned 50 degrees away from the fingers about its
    base, in the palm plane), "folded" across the palm (tip on the ring knuckle, ASL "B") or
    "as measured"."""
    fx = read_landmark_fixture(HANDS / "landmarks" / "expected_right_up_hand_landmarks.prototxt")
    pts = fx.landmarks * np.array([640.0, 480.0, 640.0])
    if thumb == "spread":
        c = pts[1].copy()
        # the photo's thumb is on the image's left of the index: turn it further left (CCW
        # in image coordinates, y down)
        a = np.deg2rad(-50.0)
        R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
        pts[2:5] = (pts[2:5] - c) @ R.T + c
    elif thumb == "folded":
        pts[3] = (pts[5] + pts[9]) / 2.0 + (pts[0] - pts[9]) * 0.15
        pts[4] = pts[13] + (pts[0] - pts[13]) * 0.1
    return pts


@pytest.mark.parametrize("thumb", ["spread", "as measured", "folded"])
def test_flat_palm_is_stop_whatever_the_thumb(thumb: str) -> None:
    """Four straight fingers are Stop with the thumb spread, against the index or across the
    palm; pointing up or down (every 15 degrees), palm or back (mirror image)."""
    pts = flat_hand(thumb)
    gap = finger_measures(pts)["thumb_gap"][0]
    assert (gap > 0.5) == (thumb == "spread")  # the geometry we built
    base = pts - pts.mean(axis=0)
    angles = np.deg2rad(np.arange(0, 360, 15))
    rotated = np.stack([rotate_z(base, a) for a in angles])
    for batch in (rotated, rotated * np.array([-1.0, 1.0, 1.0])):
        for row in finger_states_batch(batch):
            assert GestureMapping().command(FingerStates(*map(bool, row))) is P.STOP
            assert row[1:].all()


def test_thumb_gap_measures_the_thumb_against_the_hand() -> None:
    """Folded into a fist it touches the fingers; a thumbs-up holds it a palm length away."""
    fist = read_landmark_fixture(HANDS / "landmarks" / "fist_landmarks.pbtxt")
    up = read_landmark_fixture(HANDS / "landmarks" / "thumb_up_landmarks.pbtxt")
    for fx, lo, hi in ((fist, 0.0, 0.35), (up, 0.6, 1.2)):
        for pts in (fx.landmarks, fx.world_landmarks):
            gap = finger_measures(pts)["thumb_gap"][0]
            assert lo < gap < hi
            # the same number straight from the definition: nearest finger joint to the tip
            local = hand_frame(pts)[0][0]
            joints = [5, 6, 7, 9, 10, 11, 13, 14, 15, 17, 18, 19]
            assert gap == pytest.approx(min(np.linalg.norm(local[4] - local[j]) for j in joints))


def test_doubt_and_averaged_measures() -> None:
    geo = HandGeometry()
    m = {"finger_ratio": np.array([[1.30, 1.40, 0.70, 1.10]]), "thumb_gap": np.array([0.9])}
    assert doubtful(m, geo)[0]  # 1.10 is within 0.08 of 1.05
    m["finger_ratio"][0, 3] = 1.30
    assert not doubtful(m, geo)[0]
    m["thumb_gap"][0] = 0.45
    assert doubtful(m, geo)[0]
    two = {"finger_ratio": np.array([[1.3, 1.3, 1.3, 1.0], [1.3, 1.3, 1.3, 0.8]]),
           "thumb_gap": np.array([0.2, 0.3])}
    assert states_from_measures(two, geo).astype(int).tolist() == [[0, 1, 1, 1, 0]] * 2


def test_doubt_matters_only_when_the_command_could_change() -> None:
    cfg = GestureConfig()
    flat = {"finger_ratio": np.array([[1.4, 1.4, 1.4, 1.4]]), "thumb_gap": np.array([0.48])}
    fist = {"finger_ratio": np.array([[0.7, 0.7, 0.7, 0.7]]), "thumb_gap": np.array([0.48])}
    victory = {"finger_ratio": np.array([[1.4, 1.4, 0.7, 0.7]]), "thumb_gap": np.array([0.48])}
    pinky = {"finger_ratio": np.array([[0.7, 0.7, 1.0, 1.3]]), "thumb_gap": np.array([0.2])}
    assert not doubt_matters(flat, cfg)  # Stop with the thumb in or out
    assert doubt_matters(fist, cfg)  # Forward or Left
    assert not doubt_matters(victory, cfg)  # none either way
    assert doubt_matters(pinky, cfg)  # ring at 1.0: Right or none


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_real_hands_are_plausible(name: str) -> None:
    fx = read_landmark_fixture(HANDS / "landmarks" / name)
    px = fx.landmarks * np.array([640.0, 480.0, 640.0])
    assert hand_problems(px, (640, 480), min_palm=16.0) == []
    if fx.world_landmarks is not None:
        assert hand_problems(fx.world_landmarks) == []


def test_implausible_landmarks_are_named() -> None:
    fx = read_landmark_fixture(HANDS / "landmarks" / "fist_landmarks.pbtxt")
    pts = fx.landmarks * np.array([640.0, 480.0, 640.0])
    swapped = pts.copy()
    swapped[[9, 10, 11, 12, 17, 18, 19, 20]] = pts[[17, 18, 19, 20, 9, 10, 11, 12]]
    assert "knuckles out of order" in " ".join(hand_problems(swapped))
    long = pts.copy()
    bone = (pts[7] - pts[6]) / np.linalg.norm(pts[7] - pts[6])
    long[8] = pts[7] + 3.0 * np.linalg.norm(pts[9] - pts[0]) * bone  # a 3-palm fingertip
    assert "phalanx" in " ".join(hand_problems(long))
    tiny = (pts - pts[0]) * 0.05 + pts[0]
    assert "palm" in " ".join(hand_problems(tiny, (640, 480), min_palm=16.0))
    assert hand_problems(tiny, (640, 480), min_palm=0.0) == []
    outside = pts + np.array([700.0, 0.0, 0.0])
    assert "outside" in " ".join(hand_problems(outside, (640, 480)))
    assert hand_problems(np.full((21, 3), np.nan)) == ["not 21 finite landmarks"]
    rng = np.random.default_rng(0)
    rejected = sum(bool(hand_problems(rng.uniform(0, 400, (21, 3)), (640, 480), 16.0))
                   for _ in range(200))
    assert rejected >= 180  # random point clouds are mostly not hands


def test_hand_frame_is_orthonormal_and_palm_unit() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 21, 3))
    local, axes, palm = hand_frame(pts)
    eye = np.einsum("nij,nkj->nik", axes, axes)
    assert np.allclose(eye, np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.norm(local[:, 9], axis=-1), 1.0)
    assert np.allclose(local[:, 0], 0.0)
    assert palm.shape == (5,)


def test_bad_landmarks_are_rejected() -> None:
    with pytest.raises(ValueError):
        finger_states(np.zeros((20, 3)))
    with pytest.raises(ValueError):
        finger_states(np.full((21, 3), np.nan))
    with pytest.raises(ValueError):
        finger_states(np.zeros((21, 3)))  # degenerate
    with pytest.raises(ValueError):
        HandGeometry(thumb_gap=0.0)
    with pytest.raises(ValueError):
        HandGeometry(ratio_margin=-0.1)
    with pytest.raises(ValueError, match="bogus"):
        HandGeometry.from_dict({"bogus": 1.0})
    with pytest.raises(ValueError):
        palm_facing(np.zeros((21, 2)), "left")


def test_text_proto_parser() -> None:
    msg = parse_text_proto('a: 1\nb { c: "x\\"y" d: -2.5e-3 e: true } # comment\nb { c: "z" }\n')
    assert msg["a"] == [1]
    assert [m["c"] for m in msg["b"]] == [['x"y'], ["z"]]  # type: ignore[index]
    assert msg["b"][0]["d"] == [-0.0025] and msg["b"][0]["e"] == [True]  # type: ignore[index]
    for bad in ("a {", "}", "a: {", "a b", "a: @"):
        with pytest.raises(ValueError):
            parse_text_proto(bad)


def test_fixture_reader() -> None:
    fx = read_landmark_fixture(HANDS / "landmarks" / "fist_landmarks.pbtxt")
    assert fx.landmarks.shape == (21, 3) and fx.world_landmarks is not None
    assert fx.handedness == "Right" and fx.score == 1.0
    assert fx.landmarks[0, 0] == pytest.approx(0.47709703)
    bare = read_landmark_fixture(HANDS / "landmarks" / "expected_right_up_hand_landmarks.prototxt")
    assert bare.world_landmarks is None and np.all(bare.landmarks[:, 2] == 0.0)
