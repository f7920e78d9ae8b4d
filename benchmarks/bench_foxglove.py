"""Publishing to the live Foxglove stream: the time a camera frame's publish call takes with
one reading viewer, against the same with a second viewer that subscribed and never reads (a
stalled client must not be waited for: the SDK queues and drops). Prints the mean and worst
call per case and their ratio.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository, for tests/

from tests.recording.foxglove_client import FoxgloveClient, stalled_subscriber
from tests.support import wait_until

from fepilot.recording.foxglove import FoxgloveLive

FRAMES = 200


def publish_times(stalled: bool) -> np.ndarray:
    """Seconds of each of FRAMES publish calls of a few-hundred-kB JPEG."""
    noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    big = cv2.imencode(".jpg", noise)[1].tobytes()
    with FoxgloveLive("127.0.0.1", 0, backlog=8) as live, FoxgloveClient(live.url) as reader:
        reader.wait_advertised("/camera/image")
        reader.subscribe("/camera/image")
        sock = (stalled_subscriber(live.port, reader.channels["/camera/image"]["id"])
                if stalled else None)
        try:
            assert wait_until(lambda: live.subscribed("/camera/image"))
            time.sleep(0.2)
            out = np.empty(FRAMES)
            for k in range(FRAMES):
                t = time.perf_counter()
                live.jpeg(1.0 + 0.05 * k, big)
                out[k] = time.perf_counter() - t
            return out
        finally:
            if sock is not None:
                sock.close()


def main() -> None:
    alone, with_stalled = publish_times(False), publish_times(True)
    for name, t in (("one reading viewer", alone), ("plus a stalled viewer", with_stalled)):
        print(f"{name:<22} mean {1e3 * t.mean():6.2f} ms, worst {1e3 * t.max():6.2f} ms per "
              "frame")
    print(f"ratio (stalled / reading only): mean {with_stalled.mean() / alone.mean():.2f}x, "
          f"worst {with_stalled.max() / alone.max():.2f}x")


if __name__ == "__main__":
    main()
