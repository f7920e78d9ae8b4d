"""``fepilot experiment straight|lap``: re-run the paper's experiments on the simulator."""

from __future__ import annotations

import argparse
from typing import Any

from fepilot.cli.foxglove import add_foxglove_argument, foxglove_address
from fepilot.cli.learning import add_learning_arguments, learning_overrides


def register(subparsers: Any) -> None:
    """Add the ``experiment`` sub-command."""
    p = subparsers.add_parser(
        "experiment",
        help="run the paper's straight-lane or full-lap experiment on the simulator",
        description="Run the paper's straight-lane or full-lap experiment on the simulated "
        "Duckietown testbed; writes log.csv, metrics.json, config.toml and PNG figures.",
    )
    p.add_argument("kind",
                   choices=("straight", "lap", "samplers", "adapt", "safety", "horizon",
                            "trust", "fleet"),
                   help="which experiment: the straight lane, the full lap, the lap driven "
                   "by each sampler (argmax, grid random, Langevin mode / sample) side by side, "
                   "or adapt: the lap on a robot unlike the unicycle (speed gain 0.7, turn gain "
                   "0.45, delay, lags, trim) with the fixed, the learned and the learned + "
                   "exploring environment model, or safety: a pushing operator against the "
                   "soft barrier, the hard CBF constraint and both (docs/safety.md), "
                   "horizon: the one-step policy against the look-ahead (--horizons) on a "
                   "rejected turn and on the lap (docs/horizon.md), trust: a cooperative "
                   "and an adversarial operator pooled, fixed vs learned trust (docs/trust.md), "
                   "or fleet: three robots on the lap with their time-of-flight sensors, with "
                   "and without the gap cost (docs/fleet.md)")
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
                   help="simulated seconds (default: the scenario's, 60 s; horizon: of the lap)")
    p.add_argument("--runs", type=int, default=None,
                   help="repeat with seeds seed..seed+N-1 and aggregate mean +- std "
                   "(default 1; adapt: 3; horizon: 10)")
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
    p.add_argument("--trim", type=float, default=None,
                   help="wheel gain mismatch (default 0; adapt: 0.05)")
    p.add_argument("--delay", type=float, default=None,
                   help="actuation delay [s], a multiple of 0.01 (default 0; adapt: 0.15)")
    p.add_argument("--speed-gain", type=float, default=None, metavar="G",
                   help="simulated robot: body speed per commanded m/s (default 1; adapt: 0.7, "
                   "a Duckiebot on its default calibration)")
    p.add_argument("--turn-gain", type=float, default=None, metavar="G",
                   help="simulated robot: turn rate per commanded rad/s (default 1; adapt: 0.45)")
    p.add_argument("--lag-v", type=float, default=None, metavar="S",
                   help="simulated robot: first-order lag of the body speed [s] (default 0; "
                   "adapt: 0.2)")
    p.add_argument("--lag-omega", type=float, default=None, metavar="S",
                   help="simulated robot: first-order lag of the turn rate [s] (default 0; "
                   "adapt: 0.25)")
    p.add_argument("--ideal", action="store_true", help="no noise at all (overrides the above)")
    p.add_argument("--clockwise", action="store_true",
                   help="drive the loop clockwise (right lane on the inside)")
    p.add_argument("--figures", choices=("all", "first", "none"), default=None,
                   help="which runs get PNG figures (default: all for one run, first for many)")
    p.add_argument("--sampler", choices=("argmax", "random", "langevin"), default=None,
                   help="how the action is drawn from pi*: argmax on the grid (the paper), a "
                   "random draw on the grid, or Langevin (MALA) on the continuous box")
    p.add_argument("--mcap", action="store_true",
                   help="also write run.mcap (Foxglove): pose, preference, policy, command, "
                   "camera")
    p.add_argument("--compare-paper", action="store_true",
                   help="print our (d, phi) statistics next to the paper's")
    p.add_argument("--horizons", default="1,3,10", metavar="H,H,...",
                   help="horizon only: the look-ahead H of each compared controller "
                   "(default 1,3,10; 1 = the paper)")
    p.add_argument("--randomize-fleet", action="store_true",
                   help="fleet only: a held-out layout per seed (the robots' gaps along the loop "
                   "and their cruise speeds drawn; docs/fleet.md)")
    p.add_argument("--preview", action="store_true",
                   help="horizon only: drive the lap with the curvature preview (the road's "
                   "curvature in the model and ahead in the look-ahead; docs/horizon.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_foxglove_argument(p, "straight and lap runs (one after the other, paced: implies "
                          "--realtime 1 unless given)")
    p.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None,
                   metavar="FACTOR", help="straight and lap: pace the runs so that simulated "
                   "time runs at wall time (FACTOR 2: twice as fast; default: as fast as "
                   "possible, or 1 with --foxglove)")
    add_learning_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the experiment(s) and print where the outputs are."""
    from fepilot.cli.policy import parse_overrides
    from fepilot.experiments.campaign import CampaignSpec, run_campaign

    vehicle = {key: value for key, value in (
        ("speed_gain", args.speed_gain), ("turn_gain", args.turn_gain), ("lag_v", args.lag_v),
        ("lag_omega", args.lag_omega), ("trim", args.trim), ("delay", args.delay))
        if value is not None}
    if (args.foxglove is not None or args.realtime is not None) and args.kind not in (
            "straight", "lap"):
        raise ValueError("--foxglove and --realtime apply to the straight and lap experiments")
    if args.kind == "adapt":
        return _adapt(args, vehicle)
    if args.kind == "safety":
        from fepilot.experiments.safety import SafetySpec, run_safety

        n = 20 if args.runs is None else args.runs
        safety = SafetySpec(seeds=tuple(range(args.seed, args.seed + n)),
                            duration=60.0 if args.duration is None else args.duration,
                            delay=0.1 if args.delay is None else args.delay)
        print(run_safety(safety, args.out or "runs/safety", progress=not args.quiet)["text"])
        return 0
    if args.kind == "horizon":
        return _horizon(args)
    if args.kind == "fleet":
        from fepilot.experiments.fleet import FleetSpec, run_fleet

        n = 10 if args.runs is None else args.runs
        fleet = FleetSpec(seeds=tuple(range(args.seed, args.seed + n)),
                          duration=60.0 if args.duration is None else args.duration,
                          perception=args.perception, randomize=args.randomize_fleet)
        print(run_fleet(fleet, args.out or "runs/fleet", progress=not args.quiet)["text"])
        return 0
    if args.kind == "trust":
        from fepilot.experiments.trust import TrustSpec, run_trust

        n = 10 if args.runs is None else args.runs
        extra = parse_overrides(args.overrides)
        unknown = sorted(set(extra) - {"pooling"})
        if unknown:
            raise ValueError(f"experiment trust takes only --set pooling=..., got {unknown}")
        trust = TrustSpec(seeds=tuple(range(args.seed, args.seed + n)),
                          duration=60.0 if args.duration is None else args.duration,
                          delay=0.1 if args.delay is None else args.delay,
                          preset=args.preset or "full_lap",
                          pooling=str(extra.get("pooling", "geometric")))
        print(run_trust(trust, args.out or "runs/trust", progress=not args.quiet)["text"])
        return 0
    runs = 1 if args.runs is None else args.runs
    if args.kind == "samplers":
        from fepilot.experiments.sampler_compare import write_comparison

        seeds = range(args.seed, args.seed + runs)
        print(write_comparison(args.out or "runs/samplers", seeds, args.duration,
                               progress=not args.quiet))
        return 0

    overrides = {**learning_overrides(args), **parse_overrides(args.overrides)}  # --set wins
    if args.sampler is not None:
        overrides["sampler"] = args.sampler
    spec = CampaignSpec(
        kind=args.kind, out=args.out, seed=args.seed, preset=args.preset,
        overrides=overrides, schedule=args.schedule,
        duration=args.duration, runs=runs, perception=args.perception,
        on_unknown=args.on_unknown,
        sensing_noise=None if args.sensing_noise is None else tuple(args.sensing_noise),
        wheel_noise=args.wheel_noise, ideal=args.ideal,
        clockwise=args.clockwise, figures=args.figures, progress=not args.quiet,
        mcap=args.mcap, learn=args.learn, estimator=args.estimator,
        env_model=None if args.env_model is None else str(args.env_model), vehicle=vehicle,
        realtime=args.realtime if args.foxglove is None or args.realtime is not None else 1.0,
    )
    if args.foxglove is None:
        report = run_campaign(spec)
    else:
        report = _streamed(spec, args.foxglove, implied=args.realtime is None)
    print(report.text)
    if args.compare_paper:
        print()
        print(report.compare_paper())
    return 0


def _streamed(spec: Any, address: str, implied: bool) -> Any:
    """``run_campaign`` with a live Foxglove stream of every run (closed at the end)."""
    from fepilot.experiments.campaign import run_campaign
    from fepilot.recording.foxglove import FoxgloveLive

    host, port = foxglove_address(address, "experiment")
    with FoxgloveLive(host, port) as stream:
        print(f"fepilot experiment: Foxglove server {stream.url} (open it in Foxglove, "
              "layout docs/foxglove-layout.json)", flush=True)
        print(f"  pacing          simulated time at {spec.realtime:g} x wall time"
              + (" (--realtime 1, implied by --foxglove)" if implied else ""), flush=True)
        if spec.runs > 1:
            print(f"  streaming       the {spec.runs} runs one after the other", flush=True)
        return run_campaign(spec, stream=stream)


def _adapt(args: argparse.Namespace, vehicle: dict[str, float]) -> int:
    """``fepilot experiment adapt``."""
    import dataclasses

    from fepilot.experiments.adapt import MISMATCH, AdaptSpec, run_adaptation

    if args.learn != "off" or args.env_model is not None or args.generative_state is not None:
        raise ValueError("adapt runs its own variants (fixed, learned with q nominal, learned, "
                         "learned + explore): --learn, --env-model and --generative-state do "
                         "not apply")
    runs = 3 if args.runs is None else args.runs
    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if args.wheel_noise is not None:
        vehicle["wheel_noise_std"] = args.wheel_noise
    spec = AdaptSpec(
        seeds=tuple(range(args.seed, args.seed + runs)),
        duration=60.0 if args.duration is None else args.duration,
        explore=AdaptSpec.explore if args.explore is None else args.explore,
        vehicle=dataclasses.replace(MISMATCH, **vehicle),
        preset=args.preset or "full_lap", estimator=args.estimator or "filter",
    )
    report = run_adaptation(spec, args.out or "runs/adapt", figures=args.figures != "none",
                            progress=not args.quiet)
    print(report.text)
    return 0


def _horizon(args: argparse.Namespace) -> int:
    """``fepilot experiment horizon``."""
    from fepilot.experiments.horizon import HorizonSpec, run_horizon

    try:
        horizons = tuple(int(h) for h in args.horizons.split(",") if h.strip())
    except ValueError:
        raise ValueError(f"--horizons must be integers separated by commas, got "
                         f"{args.horizons!r}") from None
    n = 10 if args.runs is None else args.runs
    if n < 1:
        raise ValueError(f"--runs must be >= 1, got {n}")
    spec = HorizonSpec(horizons=horizons, seeds=tuple(range(args.seed, args.seed + n)),
                       lap_duration=60.0 if args.duration is None else args.duration,
                       preview=args.preview)
    print(run_horizon(spec, args.out or "runs/horizon", progress=not args.quiet)["text"])
    return 0
