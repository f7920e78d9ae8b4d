"""``fepilot experiment straight|lap``: re-run the paper's experiments on the simulator."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``experiment`` sub-command."""
    p = subparsers.add_parser(
        "experiment",
        help="run the paper's straight-lane or full-lap experiment on the simulator",
        description="Run the paper's straight-lane or full-lap experiment on the simulated "
        "Duckietown testbed; writes log.csv, metrics.json, config.toml and PNG figures.",
    )
    p.add_argument("kind", choices=("straight", "lap"), help="which experiment")
    p.add_argument("--out", default=None, help="output directory (default: runs/<kind>)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run (default 0)")
    p.add_argument("--preset", default=None,
                   help="rover preset name or TOML file (default: straight / full_lap)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a rover parameter, e.g. --set sigma_v=0.3 (repeatable)")
    p.add_argument("--schedule", default=None,
                   help="preference schedule: .toml/.csv file or shipped scenario name "
                   "(default: the paper's scenario for the experiment)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: the scenario's, 60 s)")
    p.add_argument("--runs", type=int, default=1,
                   help="repeat with seeds seed..seed+N-1 and aggregate mean +- std")
    p.add_argument("--perception", choices=("truth", "vision"), default="truth",
                   help="lane sensor: truth (ground truth + sensing noise) or vision (the "
                   "simulated camera + the lane-pose estimator)")
    p.add_argument("--on-unknown", choices=("stop", "slow"), default="stop",
                   help="command while the vision estimate is unknown: stop, or slow down to "
                   "30%% (default stop)")
    p.add_argument("--sensing-noise", nargs=2, type=float, metavar=("D_STD", "PHI_STD"),
                   default=None, help="sensing noise std on d [m] and phi [rad] "
                   "(default 0.01 0.05)")
    p.add_argument("--wheel-noise", type=float, default=None,
                   help="wheel speed noise std [m/s] (default 0.01)")
    p.add_argument("--trim", type=float, default=0.0, help="wheel gain mismatch (default 0)")
    p.add_argument("--delay", type=float, default=0.0,
                   help="actuation delay [s], a multiple of 0.01 (default 0)")
    p.add_argument("--ideal", action="store_true", help="no noise at all (overrides the above)")
    p.add_argument("--clockwise", action="store_true",
                   help="drive the loop clockwise (right lane on the inside)")
    p.add_argument("--figures", choices=("all", "first", "none"), default=None,
                   help="which runs get PNG figures (default: all for one run, first for many)")
    p.add_argument("--compare-paper", action="store_true",
                   help="print our (d, phi) statistics next to the paper's")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _parse_overrides(items: list[str]) -> dict[str, Any]:
    import tomllib

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = text.strip()  # a bare string
    return out


def run(args: argparse.Namespace) -> int:
    """Run the experiment(s) and print where the outputs are."""
    from fepilot.experiments.campaign import CampaignSpec, run_campaign

    spec = CampaignSpec(
        kind=args.kind, out=args.out, seed=args.seed, preset=args.preset,
        overrides=_parse_overrides(args.overrides), schedule=args.schedule,
        duration=args.duration, runs=args.runs, perception=args.perception,
        on_unknown=args.on_unknown,
        sensing_noise=None if args.sensing_noise is None else tuple(args.sensing_noise),
        wheel_noise=args.wheel_noise, trim=args.trim, delay=args.delay, ideal=args.ideal,
        clockwise=args.clockwise, figures=args.figures, progress=not args.quiet,
    )
    report = run_campaign(spec)
    print(report.text)
    if args.compare_paper:
        print()
        print(report.compare_paper())
    return 0
