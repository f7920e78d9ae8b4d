"""Benchmarks of the human side and the link (timing only; correctness lives in tests/).

1. Byte arrival -> preference visible in the PreferenceInbox, over loopback TCP: our
   LinkServer (selectors thread, protocol parser, inbox) against a baseline in the authors'
   style (a blocking recv(1) thread that stores the byte and sets an Event).
2. Gesture recognizer frames per second on 640 x 480 frames on one core: our GestureRecognizer
   (MediaPipe Hands + hand-frame finger rule + smoothing) against bare MediaPipe with the
   authors' settings (model complexity 0, detection confidence 0.9) and their image-axis rule.

Run: .venv/bin/python benchmarks/bench_link.py [--samples N] [--frames N]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import threading
import time
from pathlib import Path

import numpy as np

from fepilot.link.inbox import PreferenceInbox
from fepilot.link.server import LinkServer

HANDS = Path(__file__).resolve().parents[1] / "tests" / "data" / "hands"


def _client(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def latency_ours(n: int) -> list[float]:
    inbox = PreferenceInbox(timeout_s=5.0)
    out = []
    with LinkServer(inbox, port=0) as server:
        s = _client(server.port)
        for i in range(n):
            v = inbox.version
            t0 = time.perf_counter()
            s.sendall(b"FL"[i % 2 : i % 2 + 1])
            inbox.wait(v, timeout=2.0)
            out.append(time.perf_counter() - t0)
        s.close()
    return out


def latency_baseline(n: int) -> list[float]:
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(1)
    state = {"cmd": b""}
    cond = threading.Condition()

    def serve() -> None:
        conn, _ = lsock.accept()
        while True:
            b = conn.recv(1)
            if not b:
                break
            with cond:
                state["cmd"] = b
                cond.notify_all()
        conn.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    s = _client(lsock.getsockname()[1])
    out = []
    for i in range(n):
        want = b"FL"[i % 2 : i % 2 + 1]
        t0 = time.perf_counter()
        with cond:
            s.sendall(want)
            cond.wait_for(lambda want=want: state["cmd"] == want, timeout=2.0)
        out.append(time.perf_counter() - t0)
    s.close()
    t.join(timeout=2.0)
    lsock.close()
    return out


def _frames() -> list[np.ndarray]:
    import cv2

    names = ["hagrid_fist.jpg", "hagrid_palm.jpg", "hagrid_like.jpg", "hagrid_pinkie.jpg"]
    frames = []
    for name in names:
        img = cv2.imread(str(HANDS / name))
        if img is None:
            continue
        s = min(640 / img.shape[1], 480 / img.shape[0])
        small = cv2.resize(img, (int(img.shape[1] * s), int(img.shape[0] * s)))
        out = np.full((480, 640, 3), 255, np.uint8)
        y, x = (480 - small.shape[0]) // 2, (640 - small.shape[1]) // 2
        out[y : y + small.shape[0], x : x + small.shape[1]] = small
        frames.append(out)
    if not frames:  # no data: a synthetic frame still times the detector
        frames = [np.full((480, 640, 3), 128, np.uint8)]
    return frames


def fps_ours(frames: list[np.ndarray], n: int, complexity: int) -> float:
    from fepilot.human.gestures import GestureConfig, GestureRecognizer

    with GestureRecognizer(GestureConfig(model_complexity=complexity)) as rec:
        for f in frames:
            rec.process(f)  # warm-up
        t0 = time.perf_counter()
        for i in range(n):
            rec.process(frames[(i // 15) % len(frames)])  # hold each gesture 15 frames
        return n / (time.perf_counter() - t0)


def fps_authors(frames: list[np.ndarray], n: int) -> float:
    import cv2
    import mediapipe as mp

    hands = mp.solutions.hands.Hands(max_num_hands=1, model_complexity=0,
                                     min_detection_confidence=0.9)
    for f in frames:
        hands.process(cv2.cvtColor(f, cv2.COLOR_BGR2RGB))
    t0 = time.perf_counter()
    for i in range(n):
        f = frames[(i // 15) % len(frames)]
        r = hands.process(cv2.cvtColor(f, cv2.COLOR_BGR2RGB))
        if r.multi_hand_landmarks:
            lm = r.multi_hand_landmarks[0].landmark
            up = [int(lm[4].x > lm[3].x)] + [int(lm[t].y < lm[t - 2].y) for t in (8, 12, 16, 20)]
            _ = tuple(up)
    dt = time.perf_counter() - t0
    hands.close()
    return n / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--frames", type=int, default=150)
    args = ap.parse_args()

    ours, base = latency_ours(args.samples), latency_baseline(args.samples)
    ms = 1e3
    print("== byte arrival -> preference visible in the inbox (loopback TCP)")
    for name, xs in (("fepilot LinkServer", ours), ("baseline recv(1) thread", base)):
        print(f"{name:26s} median {statistics.median(xs) * ms:7.3f} ms   p99 "
              f"{np.percentile(xs, 99) * ms:7.3f} ms   max {max(xs) * ms:7.3f} ms")
    print(f"ratio ours/baseline (median): {statistics.median(ours) / statistics.median(base):.2f}")
    print(f"worst case to the first control step using it: {max(ours) * ms:.2f} ms + at most one "
          "control period (200 ms)")

    cpu = sorted(os.sched_getaffinity(0))[0]
    os.sched_setaffinity(0, {cpu})  # one core, for this process and the threads it starts
    frames = _frames()
    print(f"\n== gesture recognizer on 640x480 frames, one core (cpu {cpu}), {args.frames} frames")
    f1 = fps_ours(frames, args.frames, 1)
    f0 = fps_ours(frames, args.frames, 0)
    fa = fps_authors(frames, args.frames)
    print(f"fepilot GestureRecognizer, model_complexity=1 : {f1:6.1f} frames/s")
    print(f"fepilot GestureRecognizer, model_complexity=0 : {f0:6.1f} frames/s")
    print(f"authors' pipeline (complexity 0, conf 0.9)    : {fa:6.1f} frames/s")
    print(f"ratio ours(1)/authors: {f1 / fa:.2f}   ours(0)/authors: {f0 / fa:.2f}")


if __name__ == "__main__":
    main()
