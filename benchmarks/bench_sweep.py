"""Runs per second of a small study (``fepilot sweep``): the serial loop in this process
against a Dask ``LocalCluster`` of 1 and of 2 single-threaded worker processes.

The study: the lap, a conflicting schedule per seed, sigma_v x sigma_omega (4 x 4) x 3 seeds
(48 runs of ``--duration`` s). For each engine: the steady-state runs/s (workers started and
warmed up: fepilot imported, one run made), the cluster's start-up time, and the end-to-end
``run_study`` (start-up, runs, results table, figures), each with its ratio to the serial
loop; the serial loop also with numpy's BLAS on one thread (threadpoolctl, from the bench
extra), as every Dask worker runs it. The machine's other load shows in the numbers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from fepilot.experiments.sweep import SweepSpec, dask_client, run_cell, run_study

SPEC = """
name = "bench"
experiment = "lap"
schedule = "conflicting"
duration = {duration}
seeds = [0, 1, 2]
[grid]
sigma_v = [0.05, 0.1, 0.2, 0.4]
sigma_omega = [0.25, 0.5, 1.0, 2.0]
"""


def main(duration: float = 60.0) -> None:
    spec = SweepSpec.from_toml(SPEC.format(duration=duration))
    cells = spec.cells()
    run_cell(cells[0])  # imports and caches, as a warmed-up worker has them
    serial = _serial(cells)
    print(f"{len(cells)} runs of {duration:.0f} s simulated (the lap, conflicting schedules)")
    print(f"serial loop:  {serial:6.2f} runs/s (numpy's BLAS with its default threads)")
    try:  # Dask's workers run BLAS on one thread each (OMP_NUM_THREADS = 1)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            one = _serial(cells)
        print(f"serial loop:  {one:6.2f} runs/s (BLAS on one thread, as in a worker)")
    except ImportError:
        one = None
    steady = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with dask_client(workers=n) as client:
            start = time.perf_counter() - t0
            client.run(run_cell, cells[0])  # every worker imports fepilot and runs once
            from distributed import wait

            t0 = time.perf_counter()
            futures = client.map(run_cell, cells, pure=False)
            wait(futures)
            steady[n] = len(cells) / (time.perf_counter() - t0)
        vs_one = "" if one is None else f", {steady[n] / one:.2f}x with one BLAS thread"
        print(f"{n} worker{'s' if n > 1 else ' '}:    {steady[n]:6.2f} runs/s = "
              f"{steady[n] / serial:.2f}x the serial loop{vs_one} (cluster start-up "
              f"{start:.1f} s)")
    print(f"2 workers / 1 worker: {steady[2] / steady[1]:.2f}x")
    print("end to end (run_study: start-up, runs, table, figures):")
    base = None
    for workers in (0, 1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_study(spec, Path(tmp), workers=workers, progress=False)
            rate = len(cells) / (time.perf_counter() - t0)
        base = base or rate
        label = "serial loop" if workers == 0 else f"{workers} worker{'s' if workers > 1 else ''}"
        print(f"  {label:<11} {rate:6.2f} runs/s = {rate / base:.2f}x")


def _serial(cells: list[Any]) -> float:
    t0 = time.perf_counter()
    for c in cells:
        run_cell(c)
    return len(cells) / (time.perf_counter() - t0)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="simulated seconds per run (default 60)")
    main(parser.parse_args().duration)
