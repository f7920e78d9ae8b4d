"""``fepilot sweep SPEC.toml``: a parameter study on Dask (docs/sweep.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``sweep`` sub-command."""
    p = subparsers.add_parser(
        "sweep",
        help="a grid or random parameter study, each cell a run of `fepilot experiment`, on Dask",
        description="Run a parameter study: every cell of SPEC.toml (a grid or random draws over "
        "rover parameters, testbed options, schedules, times the seeds) is one run of `fepilot "
        "experiment`, on a local Dask cluster (default), an existing scheduler, or in this "
        "process. Writes results.csv and results.parquet (one row per run: every parameter, "
        "every metric, the error of a failed run) as cells finish, summary.csv and the study's "
        "figures. Needs the sweep extra: pip install 'fepilot[sweep]'. Spec format: "
        "docs/sweep.md.",
    )
    p.add_argument("spec", type=Path, help="the study's spec (TOML)")
    p.add_argument("--out", default=None, help="output directory (default: runs/sweep/<spec name>)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of a local Dask cluster (default: the number of "
                   "cores); 0 runs the cells one after the other in this process, without Dask")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster (`dask scheduler` + `dask worker`s with "
                   "fepilot installed) instead of a local one")
    p.add_argument("--resume", action="store_true",
                   help="continue the study in --out: keep its rows, run only the cells without a "
                   "finished row (failed cells run again)")
    p.add_argument("--dry-run", action="store_true", help="list the cells and exit")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="run at most N of the cells still to do (try a study; --resume "
                   "finishes it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the study and print its summary; Ctrl-C stops it with the rows so far written."""
    from fepilot.experiments.sweep import SweepSpec, missing_modules, run_study
    from fepilot.experiments.sweep_spec import describe_cells

    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        raise ValueError("--workers starts a local cluster, --scheduler uses an existing one: "
                         "give one of them")
    spec = SweepSpec.load(args.spec)
    out = Path(args.out or f"runs/sweep/{spec.name}")
    if args.dry_run:
        print(describe_cells(spec, spec.cells()))
        return 0
    missing = missing_modules(distributed=args.workers != 0 or args.scheduler is not None)
    if missing:
        raise ValueError(f"fepilot sweep needs {' and '.join(missing)}, which are not "
                         f"installed: pip install 'fepilot[sweep]'")
    try:
        report = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, progress=not args.quiet, limit=args.limit)
    except KeyboardInterrupt:
        print(f"\nfepilot sweep: interrupted; the rows so far are in {out}/results.csv "
              f"(continue with --resume)", file=sys.stderr)
        return 130
    print(report.text)
    return 0
