"""Latency from a command byte on the TCP link to the first control step that uses it.

The live system runs its real 5 Hz loop; a raw socket client (the authors' wire format: one
ASCII byte) sends L and R alternately at random instants. For each byte we find the first
published control step whose preference is that byte's and take (tick time of that step) -
(send time). The byte waits for the next tick, so the figure is bounded by one period, 0.2 s,
and for random arrival instants it should look uniform on [0, 0.2] (mean 0.1 s).

    .venv/bin/python benchmarks/bench_live_latency.py [N]
"""

from __future__ import annotations

import socket
import sys
import time

import numpy as np

from fepilot.live import LiveConfig, LiveSystem


def main(n: int = 40) -> None:
    sys.setswitchinterval(0.001)
    system = LiveSystem(LiveConfig(link_port=0, camera_fps=20.0, timeout_s=5.0)).start()
    rng = np.random.default_rng(0)
    latencies = []
    try:
        sock = socket.create_connection(("127.0.0.1", system.link.port))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        time.sleep(0.5)
        for i in range(n):
            byte = b"L" if i % 2 == 0 else b"R"
            time.sleep(float(rng.uniform(0.05, 0.35)))  # a random phase against the ticks
            _, version = system.state.latest()
            t_send = time.perf_counter()
            sock.sendall(byte)
            while True:
                snap, version = system.state.wait(version, timeout=2.0)
                if snap.get("preference") == byte.decode():
                    tick = system._t_start + snap["wall_time"]
                    latencies.append(tick - t_send)
                    break
        sock.close()
    finally:
        system.stop()
    lat = 1e3 * np.array(latencies)
    period = 1e3 * system.params.dt
    print(f"byte -> first control step using it, {len(lat)} bytes (ms):")
    print(f"  mean {lat.mean():7.2f}   median {np.median(lat):7.2f}   p95 "
          f"{np.percentile(lat, 95):7.2f}   max {lat.max():7.2f}   min {lat.min():7.2f}")
    print(f"  bound: one control period = {period:.0f} ms; max / bound = {lat.max() / period:.3f}")
    print(f"  uniform-arrival baseline mean = {period / 2:.0f} ms; measured mean / baseline = "
          f"{lat.mean() / (period / 2):.3f}")
    st = system.ticker.stats()
    print(f"  control period during the run: jitter mean {st['jitter_mean_ms']:.2f} ms, "
          f"max {st['jitter_max_ms']:.2f} ms (a late tick adds to the latency)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
