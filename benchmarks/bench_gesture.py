"""Gesture recognizer: frames per second before and after the fallback, and what each option does.

1. Frames per second on 640 x 480 frames on one core, side by side in one run:
   * before: the recognizer as it was (MediaPipe Hands, one pass, the earlier thumb rule,
     smoothing), copied here;
   * after: ``GestureRecognizer()`` with its defaults (fallback passes, second look);
   * after, first pass only: ``GestureConfig(fallback=(), second_look=False)``.
   On three kinds of frame: hands the first pass finds, frames without a hand (a fallback pass
   every third frame), and three frames on which only a fallback pass finds the hand.
2. ``--accuracy``: each detection option on both labelled photo sets and their mirror images,
   on the held-out variants (rotated +-20 degrees, halved, shrunk into a 640 x 480 frame) and
   under a colour cast; counts right answers and hands "found" in photos without one.

Run: .venv/bin/python benchmarks/bench_gesture.py [--frames N] [--accuracy]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fepilot.human.gestures import GestureConfig, GestureRecognizer
from fepilot.human.hand import hand_frame, palm_facing
from fepilot.human.mapping import AUTHORS_MAPPING, CommandSmoother
from fepilot.rover.preferences import Preference

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from tests.human.photos import (  # noqa: E402 (the test data lives with the tests)
    ALL_LABELS,
    HANDS,
    HANDS2,
    HELD_OUT,
    in_frame,
    letterbox,
)


class BeforeRecognizer:
    """The recognizer before the fallback: one MediaPipe pass, thumb judged by its sideways
    offset from the index knuckle, the authors' table, a 3-of-5 vote."""

    def __init__(self, static_image_mode: bool = False) -> None:
        import mediapipe as mp

        self._hands = mp.solutions.hands.Hands(
            static_image_mode=static_image_mode, max_num_hands=1, model_complexity=1,
            min_detection_confidence=0.5, min_tracking_confidence=0.5)
        self.smoother = CommandSmoother(5, 3)

    def detect(self, frame: np.ndarray) -> tuple[bool, Preference]:
        h, w = frame.shape[:2]
        res = self._hands.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        if not res.multi_hand_landmarks:
            return False, Preference.STOP
        lms = res.multi_hand_landmarks[0].landmark
        pts = np.array([[p.x * w, p.y * h, p.z * w] for p in lms])
        cls = res.multi_handedness[0].classification[0]
        if cls.score < 0.6:
            return False, Preference.STOP
        local = hand_frame(pts[None])[0][0]
        ratio = np.linalg.norm(local[[8, 12, 16, 20]], axis=1) / np.linalg.norm(
            local[[6, 10, 14, 18]], axis=1)
        side, reach = (local[4] - local[5])[:2]
        thumb = side > 0.5 or (side > 0.08 and reach < 0.2)
        palm_facing(pts, str(cls.label))
        bits = (int(thumb), *(int(r > 1.05) for r in ratio))
        return True, AUTHORS_MAPPING.get(bits, Preference.NONE)  # type: ignore[arg-type]

    def process(self, frame: np.ndarray) -> Preference:
        return self.smoother.update(self.detect(frame)[1])

    def close(self) -> None:
        self._hands.close()


def fps_side_by_side(paths: dict[str, Callable[[], Any]], frames: list[np.ndarray], n: int,
                     rounds: int) -> dict[str, tuple[float, float, float]]:
    """Frames per second of each path, timed in alternating rounds of n frames.

    Returns (frames per CPU second, frames per wall second, fallback passes per frame), the best
    round of each. The process is pinned to one core, so its CPU time (all of MediaPipe's
    threads) is the core's time spent on it; unlike wall time it does not count other programs
    running on that core of a shared machine.
    """
    recs = {k: make() for k, make in paths.items()}
    cpu = dict.fromkeys(paths, 0.0)
    wall = dict.fromkeys(paths, 0.0)
    extra = dict.fromkeys(paths, 0.0)
    try:
        for rec in recs.values():
            for f in frames:
                rec.process(f)  # warm-up
        for _ in range(rounds):
            for k, rec in recs.items():
                before = _fallback_runs(rec)
                c0, t0 = time.process_time(), time.perf_counter()
                for i in range(n):
                    rec.process(frames[(i // 15) % len(frames)])  # each picture 15 frames
                c1, t1 = time.process_time(), time.perf_counter()
                cpu[k] = max(cpu[k], n / max(c1 - c0, 1e-9))
                wall[k] = max(wall[k], n / (t1 - t0))
                extra[k] = (_fallback_runs(rec) - before) / n
        return {k: (cpu[k], wall[k], extra[k]) for k in paths}
    finally:
        for rec in recs.values():
            rec.close()


def _fallback_runs(rec: Any) -> int:
    runs = getattr(getattr(rec, "detector", None), "passes_run", None)
    return 0 if runs is None else sum(runs.values()) - runs["first"]


def per_image_ms(make: Callable[[], Any]) -> float:
    """CPU milliseconds per still image over the labelled photos."""
    rec = make()
    imgs = [cv2.imread(r["path"]) for r in ALL_LABELS]
    for im in imgs[:3]:
        rec.detect(im)
    c0 = time.process_time()
    for im in imgs:
        rec.detect(im)
    dt = (time.process_time() - c0) / len(imgs)
    rec.close()
    return dt * 1e3


def speed(n: int, rounds: int) -> None:
    cpu = sorted(os.sched_getaffinity(0))[0]
    os.sched_setaffinity(0, {cpu})  # one core, for this process and the threads it starts
    hands = [cv2.imread(str(HANDS / f)) for f in ("hagrid_fist.jpg", "hagrid_palm.jpg",
                                                  "hagrid_like.jpg", "hagrid_pinkie.jpg")]
    empty = [cv2.imread(str(p)) for p in (HANDS / "mps_nohand_cat.jpg",
                                          HANDS / "rpscv_nohand_green.png",
                                          HANDS2 / "mps_nohand_pasta.jpg",
                                          HANDS2 / "wasm_nohand_tabby.jpg")]
    # three 640 x 480 frames on which the first pass finds no hand
    hard = [letterbox(cv2.imread(str(HANDS2 / "mps_victory_floor.jpg"))),
            in_frame(cv2.imread(str(HANDS / "hagrid_pinkie.jpg"))),
            in_frame(cv2.imread(str(HANDS2 / "mmk_four_07fdea90.jpg")))]
    sets = {
        "hands the first pass finds": [letterbox(im) for im in hands],
        "no hand in the frame": [letterbox(im) for im in empty],
        "hands only a fallback finds": hard,
    }
    paths: dict[str, Callable[[], Any]] = {
        "before (one pass)": BeforeRecognizer,
        "after, first pass only": lambda: GestureRecognizer(
            GestureConfig(fallback=(), second_look=False)),
        "after (default)": GestureRecognizer,
    }
    print(f"== video mode, 640x480 frames, one core (cpu {cpu}), best of {rounds} rounds of "
          f"{n} frames: frames per CPU second [per wall second] (fallback passes per frame)")
    print(f"{'':30s}" + "".join(f"{k:>28s}" for k in paths) + "   after/before (CPU)")
    for sname, frames in sets.items():
        got = fps_side_by_side(paths, frames, n, rounds)
        print(f"{sname:30s}" + "".join(f"{c:11.1f} [{w:5.1f}] ({e:4.2f})" for c, w, e in
                                       got.values())
              + f"   {got['after (default)'][0] / got['before (one pass)'][0]:.2f}", flush=True)
    print("\n== still images (static mode), all 31 labelled photos, CPU ms per image (best round)")
    before = min(per_image_ms(lambda: BeforeRecognizer(static_image_mode=True))
                 for _ in range(rounds))
    after = min(per_image_ms(lambda: GestureRecognizer(static_image_mode=True))
                for _ in range(rounds))
    print(f"before {before:6.1f} ms   after {after:6.1f} ms   ratio {after / before:.2f}")


def colour_cast(im: np.ndarray, gains: tuple[float, float, float]) -> np.ndarray:
    return np.clip(im.astype(np.float32) * np.array(gains, np.float32), 0, 255).astype(np.uint8)


STRESS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "blue cast": lambda im: colour_cast(im, (1.25, 1.0, 0.75)),
    "warm cast": lambda im: colour_cast(im, (0.75, 0.95, 1.25)),
}


def _label(rec: Any, image: np.ndarray) -> str:
    if isinstance(rec, BeforeRecognizer):
        hand, cmd = rec.detect(image)
    else:
        r = rec.detect(image)
        hand, cmd = r.hand, r.command
    return cmd.value if hand else "no_hand"


def score(make: Callable[[], Any], variants: dict[str, Callable[[np.ndarray], np.ndarray]]
          ) -> tuple[int, int, int, int]:
    """(right, total, hands found in no-hand pictures, no-hand pictures)."""
    right = total = fp = empty = 0
    rec = make()
    try:
        for row in ALL_LABELS:
            img = cv2.imread(row["path"])
            for mirror in (False, True):
                base = cv2.flip(img, 1) if mirror else img
                for transform in variants.values():
                    got = _label(rec, transform(base))
                    right += got == row["command"]
                    total += 1
                    if row["command"] == "no_hand":
                        empty += 1
                        fp += got != "no_hand"
    finally:
        rec.close()
    return right, total, fp, empty


def accuracy() -> None:
    def still(cfg: GestureConfig) -> Callable[[], GestureRecognizer]:
        return lambda: GestureRecognizer(cfg, static_image_mode=True)

    options: dict[str, Callable[[], Any]] = {
        "before (one pass, earlier thumb rule)": lambda: BeforeRecognizer(static_image_mode=True),
        "first pass only, new rule and table": still(GestureConfig(fallback=(),
                                                                   second_look=False)),
        "first pass at thresholds 0.2": still(GestureConfig(
            fallback=(), second_look=False, min_detection_confidence=0.2,
            min_tracking_confidence=0.2)),
        **{f"fallback {name} only": still(GestureConfig(fallback=(name,), second_look=False))
           for name in ("low_threshold", "mirror", "pad", "downscale", "swap_channels")},
        "fallback downscale, swap_channels": still(GestureConfig(
            fallback=("downscale", "swap_channels"), second_look=False)),
        "default, without second look": still(GestureConfig(second_look=False)),
        "default": still(GestureConfig()),
        "default + pad (not chosen)": still(GestureConfig(
            fallback=(*GestureConfig().fallback, "pad"))),
    }
    photos = {"photo": lambda im: im}
    print("== accuracy (right / images; false hands / no-hand images)")
    print(f"{'option':40s}{'photos+mirrors':>16s}{'held-out':>18s}{'colour casts':>18s}")
    for name, make in options.items():
        cols = []
        for variants in (photos, HELD_OUT, STRESS):
            r, t, fp, e = score(make, variants)
            cols.append(f"{r}/{t}; {fp}/{e}")
        print(f"{name:40s}{cols[0]:>16s}{cols[1]:>18s}{cols[2]:>18s}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=150, help="frames per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--accuracy", action="store_true", help="also run the option comparison")
    args = ap.parse_args()
    speed(args.frames, args.rounds)
    if args.accuracy:
        print()
        accuracy()


if __name__ == "__main__":
    main()
