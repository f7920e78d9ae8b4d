"""Do ten console viewers disturb the control loop? Control-period jitter with and without them.

The live system runs its real 5 Hz loop (the agent drives on its own: safe mode "agent") with
the console served by uvicorn. Phase 1: nobody watches. Phase 2: ten viewers, each with the
MJPEG camera stream and the state WebSocket open, run in a separate process (as browsers
would) and read everything as fast as it comes. For each phase we print the control period's
jitter |period - 0.2 s| (mean, p99, max) and the frames per second each viewer received.
Target: jitter under 10 ms with the ten viewers.

    .venv/bin/python benchmarks/bench_console.py [SECONDS_PER_PHASE]
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import sys
import time

import numpy as np


def _viewers(url: str, n: int, seconds: float, out: mp.Queue) -> None:
    import httpx
    import websockets

    async def mjpeg(client: httpx.AsyncClient) -> int:
        frames = 0
        end = time.monotonic() + seconds
        async with client.stream("GET", url + "stream.mjpg") as r:
            async for chunk in r.aiter_bytes():
                frames += chunk.count(b"--fepilotframe")
                if time.monotonic() > end:
                    break
        return frames

    async def ws() -> int:
        states = 0
        end = time.monotonic() + seconds
        async with websockets.connect(url.replace("http://", "ws://") + "ws") as sock:
            while time.monotonic() < end:
                try:
                    msg = json.loads(await asyncio.wait_for(sock.recv(), 1.0))
                except TimeoutError:
                    continue
                states += msg.get("type") == "state"
        return states

    async def main() -> None:
        async with httpx.AsyncClient(timeout=30) as client:
            res = await asyncio.gather(*[mjpeg(client) for _ in range(n)],
                                       *[ws() for _ in range(n)])
        out.put((res[:n], res[n:]))

    asyncio.run(main())


def phase(system, seconds: float) -> dict:
    system.ticker.clear_stats()
    time.sleep(seconds)
    return system.ticker.stats()


def show(name: str, st: dict) -> None:
    print(f"  {name:<12} periods {st['n']:4d}  period {st['period_mean_ms']:8.3f} ms  jitter "
          f"mean {st['jitter_mean_ms']:6.3f}  p50 {st['jitter_p50_ms']:6.3f}  "
          f"p99 {st['jitter_p99_ms']:6.3f}  max {st['jitter_max_ms']:6.3f} ms")


def main(seconds: float = 12.0) -> None:
    from fepilot.console import ConsoleServer, create_app
    from fepilot.live import LiveConfig, LiveSystem

    sys.setswitchinterval(0.001)
    system = LiveSystem(LiveConfig(link_port=0, safe_mode="agent", camera_fps=20.0)).start()
    server = ConsoleServer(create_app(system), "127.0.0.1", 0).start()
    try:
        time.sleep(1.0)
        alone = phase(system, seconds)
        q: mp.Queue = mp.get_context("spawn").Queue()
        proc = mp.get_context("spawn").Process(target=_viewers,
                                               args=(server.url, 10, seconds + 1.0, q))
        proc.start()
        time.sleep(1.0)  # let the ten viewers connect
        watched = phase(system, seconds - 0.5)
        frames, states = q.get(timeout=60)
        proc.join(timeout=10)
    finally:
        server.stop()
        system.stop()
    print(f"control-loop period with and without viewers ({seconds:g} s per phase, "
          f"nominal 200 ms):")
    show("no viewers", alone)
    show("10 viewers", watched)
    span = seconds + 1.0
    fps = np.array(frames) / span
    print(f"  viewers received {fps.min():.1f}..{fps.max():.1f} camera frames/s each "
          f"(MJPEG 640x480, encoded once), {np.min(states) / span:.1f}..{np.max(states) / span:.1f}"
          " states/s each")
    ratio = watched["jitter_mean_ms"] / max(alone["jitter_mean_ms"], 1e-9)
    verdict = "meets" if watched["jitter_max_ms"] < 10 else "misses"
    print(f"  jitter mean ratio (10 viewers / none) = {ratio:.2f}; max with viewers "
          f"{watched['jitter_max_ms']:.2f} ms {verdict} the 10 ms target")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 12.0)
