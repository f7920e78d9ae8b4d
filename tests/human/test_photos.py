"""Real photographs through MediaPipe: every photo and its mirror give the labelled command.

The labels are a person's (``labels.csv``), not any detector's. The confusion matrices go to
stdout (``pytest -s``) and to ``test-artifacts/``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from fepilot.human.detection import FALLBACK_PASSES
from fepilot.human.gestures import GestureConfig, GestureReading, GestureRecognizer
from fepilot.human.mapping import GestureMapping
from fepilot.rover.preferences import Preference

from .photos import ALL_LABELS, HANDS, HANDS2, HELD_OUT, confusion, format_confusion

P = Preference
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
Key = tuple[str, str, bool]  # (set, file, mirrored)


def recognized(r: GestureReading) -> str:
    """The reading in the labels' vocabulary (F, L, R, S, none, no_hand)."""
    return r.command.value if r.hand else "no_hand"


def write_artifact(name: str, text: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / name).write_text(text + "\n", encoding="utf-8")
    print("\n" + text)


@pytest.fixture(scope="module")
def recognizer() -> Iterator[GestureRecognizer]:
    with GestureRecognizer(static_image_mode=True) as rec:
        yield rec


@pytest.fixture(scope="module")
def readings(recognizer: GestureRecognizer) -> dict[Key, GestureReading]:
    out: dict[Key, GestureReading] = {}
    for row in ALL_LABELS:
        img = cv2.imread(row["path"])
        assert img is not None, row["path"]
        for mirror in (False, True):
            out[row["set"], row["file"], mirror] = recognizer.detect(
                cv2.flip(img, 1) if mirror else img)
    return out


def test_both_photo_sets_are_in_the_repository() -> None:
    for folder in (HANDS, HANDS2):
        assert (folder / "README.md").read_text(encoding="utf-8").strip()
        assert all(Path(r["path"]).is_file() for r in ALL_LABELS if r["set"] == folder.name)
    assert {r["set"] for r in ALL_LABELS} == {"hands", "hands2"}
    assert len(ALL_LABELS) == 31


@pytest.mark.parametrize("mirror", [False, True], ids=["photo", "mirror"])
@pytest.mark.parametrize("row", ALL_LABELS, ids=[f"{r['set']}/{r['file']}" for r in ALL_LABELS])
def test_photo_gives_its_labelled_command(
    readings: dict[Key, GestureReading], row: dict[str, str], mirror: bool
) -> None:
    r = readings[row["set"], row["file"], mirror]
    if row["command"] == "no_hand":
        assert not r.hand and r.fingers is None
        assert r.command is P.STOP  # the default: no hand means Stop
    else:
        assert r.hand, "no hand found"
        assert r.command is P.parse(row["command"]), r.measures
        assert r.handedness in ("Left", "Right")


def test_confusion_matrix_photos_and_mirrors(readings: dict[Key, GestureReading]) -> None:
    text = []
    for name in ("hands", "hands2"):
        pairs = [(row["command"], recognized(readings[row["set"], row["file"], m]))
                 for row in ALL_LABELS if row["set"] == name for m in (False, True)]
        matrix = confusion(pairs)
        text.append(format_confusion(matrix, f"{name}: {len(pairs)} images (photos and mirrors)"))
        assert sum(matrix[c][c] for c in matrix) == len(pairs)  # only the diagonal
    sources: dict[str, int] = {}
    for r in readings.values():
        sources[str(r.source)] = sources.get(str(r.source), 0) + 1
    text.append(f"found by: {dict(sorted(sources.items()))}")
    write_artifact("gesture_confusion.md", "\n\n".join(text))


@pytest.mark.slow
def test_held_out_rotated_and_scaled_photos(recognizer: GestureRecognizer) -> None:
    """Rotated +-20 degrees, halved, and shrunk into a 640 x 480 frame: mostly right, and a
    picture without a hand never gains one."""
    lines, total, right = [], 0, 0
    for vname, transform in HELD_OUT.items():
        pairs = []
        for row in ALL_LABELS:
            img = cv2.imread(row["path"])
            for mirror in (False, True):
                im = transform(cv2.flip(img, 1) if mirror else img)
                pairs.append((row["command"], recognized(recognizer.detect(im))))
        ok = sum(w == g for w, g in pairs)
        total, right = total + len(pairs), right + ok
        lines.append(f"{vname}: {ok}/{len(pairs)} right")
        wrong = sorted({f"{w}->{g}" for w, g in pairs if w != g})
        lines[-1] += f" (errors: {', '.join(wrong) or 'none'})"
        assert ok >= 0.85 * len(pairs), lines[-1]
        assert all(g == "no_hand" for w, g in pairs if w == "no_hand"), lines[-1]
    lines.append(f"all held-out: {right}/{total} = {right / total:.1%}")
    write_artifact("gesture_held_out.md", "\n".join(lines))
    assert right >= 0.9 * total


def test_fallback_finds_what_the_first_pass_misses() -> None:
    """MediaPipe's first pass alone misses two labelled hands; the fallback finds them and
    adds nothing on the photos without a hand."""
    hard = [r for r in ALL_LABELS if r["file"] in ("asl_I26_pinky.jpg", "mps_victory_floor.jpg")]
    empty = [r for r in ALL_LABELS if r["command"] == "no_hand"]
    assert len(hard) == 2 and len(empty) == 4
    with GestureRecognizer(GestureConfig(fallback=()), static_image_mode=True) as first_only, \
            GestureRecognizer(static_image_mode=True) as full:
        for row in hard:
            img = cv2.imread(row["path"])
            assert not first_only.detect(img).hand
            r = full.detect(img)
            assert r.hand and r.source not in (None, "first")
            assert r.command is P.parse(row["command"])
        for row in empty:
            img = cv2.imread(row["path"])
            assert full.detector.detect(img).points is None


@pytest.mark.parametrize("name", sorted(FALLBACK_PASSES))
def test_every_pass_maps_the_hand_back_onto_the_frame(name: str) -> None:
    """Each pass looks at a changed image; its landmarks, mapped back, lie where the first
    pass puts them (within 0.15 palm lengths), with the same handedness."""
    img = cv2.imread(str(HANDS / "hagrid_palm.jpg"))
    with GestureRecognizer(GestureConfig(fallback=(name,)), static_image_mode=True) as rec:
        first = rec.detector.detect(img)
        again = rec.detector.look_again(img)
    assert first.points is not None and again.points is not None and again.source == name
    palm = np.linalg.norm(first.points[9, :2] - first.points[0, :2])
    err = np.linalg.norm(again.points[:, :2] - first.points[:, :2], axis=1) / palm
    assert err.max() < 0.15
    assert again.handedness == first.handedness


def test_video_mode_falls_back_one_pass_a_frame_and_keeps_the_hand() -> None:
    img = cv2.imread(str(HANDS2 / "asl_I26_pinky.jpg"))  # the first pass misses this hand
    with GestureRecognizer() as rec:
        cfg = rec.config
        out = [rec.process(img) for _ in range(cfg.fallback_every * len(cfg.fallback) + 6)]
    first_found = next(i for i, r in enumerate(out) if r.hand)
    assert first_found < cfg.fallback_every * len(cfg.fallback)
    assert all(r.hand and r.raw is P.RIGHT for r in out[first_found:])  # then every frame
    assert out[-1].command is P.RIGHT


def test_video_mode_frames_without_a_hand_fall_back_rarely() -> None:
    empty = cv2.imread(str(HANDS / "mps_nohand_cat.jpg"))
    with GestureRecognizer() as rec:
        n = 4 * rec.config.fallback_every
        assert not any(rec.process(empty).hand for _ in range(n))
        runs = rec.detector.passes_run
    assert runs["first"] == n
    assert sum(runs.values()) - runs["first"] == 4  # one pass every fallback_every-th frame


def test_mirror_flips_handedness_not_the_command(recognizer: GestureRecognizer) -> None:
    for name in ("hagrid_like.jpg", "rpscv_rock.png", "hagrid_stop.jpg"):
        img = cv2.imread(str(HANDS / name))
        a, b = recognizer.detect(img), recognizer.detect(cv2.flip(img, 1))
        assert {a.handedness, b.handedness} == {"Left", "Right"}
        assert a.fingers == b.fingers and a.command == b.command
        assert a.palm_facing == b.palm_facing


def test_no_hand_keep_and_confidence_threshold() -> None:
    cfg = GestureConfig(mapping=GestureMapping(no_hand="keep"), min_score=1.0)
    with GestureRecognizer(cfg, static_image_mode=True) as rec:
        r = rec.detect(cv2.imread(str(HANDS / "hagrid_fist.jpg")))
        assert not r.hand and r.raw is None  # score < 1.0: treated as no hand, keep last
        assert r.score is not None and r.score < 1.0
        for _ in range(3):  # three of five frames: the smoothed command is Left
            rec.smoother.update(P.LEFT)
        assert rec.process(cv2.imread(str(HANDS / "mps_nohand_cat.jpg"))).command is P.LEFT


def test_config_from_dict_rejects_unknown_keys() -> None:
    cfg = GestureConfig.from_dict({"window": 7, "min_votes": 4, "mapping": {"no_hand": "keep"},
                                   "geometry": {"finger_ratio": 1.1},
                                   "fallback": ["swap_channels"]})
    assert cfg.window == 7 and cfg.mapping.no_hand == "keep"
    assert cfg.geometry.finger_ratio == 1.1 and cfg.fallback == ("swap_channels",)
    with pytest.raises(ValueError, match="colour"):
        GestureConfig.from_dict({"colour": "red"})
    with pytest.raises(ValueError):
        GestureConfig(min_score=1.5)
    with pytest.raises(ValueError, match="blur"):
        GestureConfig(fallback=("blur",))
    with pytest.raises(ValueError):
        GestureConfig(fallback="downscale")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        GestureConfig(downscale_px=10)


def test_recognizer_rejects_bad_frames(recognizer: GestureRecognizer) -> None:
    with pytest.raises(ValueError):
        recognizer.detect(np.zeros((10, 10), dtype=np.uint8))
    with pytest.raises(ValueError):
        recognizer.detect(np.zeros((10, 10, 3), dtype=np.float32))  # type: ignore[arg-type]
