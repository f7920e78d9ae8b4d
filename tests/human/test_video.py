"""End to end: a video made of the photos -> recognizer; and ``fepilot gesture`` -> LinkServer."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import cv2
import pytest

from fepilot.human.gestures import GestureRecognizer
from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer
from fepilot.rover.preferences import Preference

from .conftest import HANDS
from .photos import letterbox

P = Preference

# photo, expected command; a Stop (palm) between gestures so that every change is visible
SEQUENCE = [
    ("hagrid_fist.jpg", P.FORWARD),
    ("hagrid_palm.jpg", P.STOP),
    ("hagrid_like.jpg", P.LEFT),
    ("hagrid_stop.jpg", P.STOP),
    ("hagrid_pinkie.jpg", P.RIGHT),
    ("rpscv_rock.png", P.FORWARD),
]
FRAMES_EACH = 12




@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("video") / "gestures.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (640, 480))
    assert writer.isOpened()
    for name, _ in SEQUENCE:
        frame = letterbox(cv2.imread(str(HANDS / name)))
        for _ in range(FRAMES_EACH):
            writer.write(frame)
    writer.release()
    return path


def distinct(seq: list[P]) -> list[P]:
    return [p for i, p in enumerate(seq) if i == 0 or p != seq[i - 1]]


@pytest.mark.slow
def test_recognizer_on_a_video_file(video: Path) -> None:
    cap = cv2.VideoCapture(str(video))
    out: list[P] = []
    with GestureRecognizer() as rec:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            out.append(rec.process(frame).command)
    cap.release()
    assert len(out) == FRAMES_EACH * len(SEQUENCE)
    # each segment ends on its command
    for k, (_, want) in enumerate(SEQUENCE):
        assert out[(k + 1) * FRAMES_EACH - 1] is want
    assert distinct(out)[-len(SEQUENCE):] == [c for _, c in SEQUENCE]


@pytest.mark.slow
def test_gesture_command_drives_a_real_link_server(video: Path) -> None:
    inbox = PreferenceInbox(timeout_s=5.0)
    seen: list[P] = []
    done = threading.Event()

    def watch() -> None:
        v = inbox.version
        while not done.is_set():
            v = inbox.wait(v, timeout=0.1)
            p = inbox.current()
            if not seen or seen[-1] != p:
                seen.append(p)

    with LinkServer(inbox, port=0) as server:
        t = threading.Thread(target=watch, daemon=True)
        t.start()
        proc = subprocess.run(
            [sys.executable, "-m", "fepilot", "gesture", "--camera", str(video),
             "--robot", f"127.0.0.1:{server.port}"],
            capture_output=True, text=True, timeout=240,
        )
        done.set()
        t.join()
    assert proc.returncode == 0, proc.stderr
    assert "[gesture]" in proc.stdout
    want = [c for _, c in SEQUENCE]
    it = iter(seen)
    assert all(any(p is w for p in it) for w in want), (seen, want)  # in order
    assert seen[-1] is P.STOP  # the program ends by sending Stop
