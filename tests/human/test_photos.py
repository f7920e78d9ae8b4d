"""Real photographs through MediaPipe: every photo and its mirror give the labelled command."""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import pytest

from fepilot.human.gestures import GestureConfig, GestureRecognizer
from fepilot.human.mapping import GestureMapping
from fepilot.rover.preferences import Preference

from .conftest import HANDS, LABELS

P = Preference


@pytest.fixture(scope="module")
def recognizer() -> Iterator[GestureRecognizer]:
    with GestureRecognizer(static_image_mode=True) as rec:
        yield rec


@pytest.mark.parametrize("mirror", [False, True], ids=["photo", "mirror"])
@pytest.mark.parametrize("row", LABELS, ids=[r["file"] for r in LABELS])
def test_photo_gives_its_labelled_command(
    recognizer: GestureRecognizer, row: dict[str, str], mirror: bool
) -> None:
    img = cv2.imread(str(HANDS / row["file"]))
    assert img is not None
    if mirror:
        img = cv2.flip(img, 1)
    r = recognizer.detect(img)
    if row["command"] == "no_hand":
        assert not r.hand and r.fingers is None
        assert r.command is P.STOP  # the default: no hand means Stop
    else:
        assert r.hand, "MediaPipe found no hand"
        assert r.command is P.parse(row["command"])
        assert r.handedness in ("Left", "Right")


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
                                   "geometry": {"finger_ratio": 1.1}})
    assert cfg.window == 7 and cfg.mapping.no_hand == "keep"
    assert cfg.geometry.finger_ratio == 1.1
    with pytest.raises(ValueError, match="colour"):
        GestureConfig.from_dict({"colour": "red"})
    with pytest.raises(ValueError):
        GestureConfig(min_score=1.5)


def test_recognizer_rejects_bad_frames(recognizer: GestureRecognizer) -> None:
    import numpy as np

    with pytest.raises(ValueError):
        recognizer.detect(np.zeros((10, 10), dtype=np.uint8))
    with pytest.raises(ValueError):
        recognizer.detect(np.zeros((10, 10, 3), dtype=np.float32))  # type: ignore[arg-type]
