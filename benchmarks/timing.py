"""Wall-clock timing shared by the benchmark scripts."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def timed(fn: Callable[[], object]) -> float:
    """Seconds one call of ``fn`` takes (perf_counter)."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def interleaved_ms(fns: dict[str, Callable[[], object]], calls: int = 80,
                   rounds: int = 6) -> dict[str, float]:
    """Per-call time (ms) of each function, robust to a noisy machine: in each round every
    function is called ``calls`` times in turn (after one warm-up call); a function's time is
    the median call of its fastest round (rounds run interleaved, so a slow spell of the
    machine falls on all of them alike)."""
    best = {name: float("inf") for name in fns}
    for fn in fns.values():
        fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            ts = [timed(fn) for _ in range(calls)]
            best[name] = min(best[name], float(np.median(ts)) * 1e3)
    return best
