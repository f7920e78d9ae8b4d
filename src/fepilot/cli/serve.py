"""``fepilot serve``: the live system (simulated rover, controller, link) and the web console."""

from __future__ import annotations

import argparse
import math
import secrets
import signal
import sys
import webbrowser
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

from fepilot.cli.foxglove import add_foxglove_argument, foxglove_address
from fepilot.cli.learning import (
    add_learning_arguments,
    add_operator_arguments,
    learning_overrides,
    operator_overrides,
)


def register(subparsers: Any) -> None:
    """Add the ``serve`` sub-command."""
    p = subparsers.add_parser(
        "serve",
        help="run the simulated rover live with the operator link and the web console",
        description="Run the simulated Duckiebot in real time (control at 5 Hz) with the "
        "integrated controller, the TCP operator link (the authors' F/L/R/S bytes or JSON "
        "lines) and the web console (camera, state, policy, buttons). Ctrl-C stops the robot "
        "and closes the logs.",
    )
    p.add_argument("--duration", type=float, default=math.inf, metavar="S",
                   help="stop after S seconds of running time (default: until Ctrl-C)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="folder for log.csv, metrics.json, config.toml "
                   "(default: a fresh folder under ./runs/)")
    p.add_argument("--preset", default="full_lap",
                   help="controller preset name or TOML file (default: full_lap)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a rover parameter of the preset (repeatable)")
    p.add_argument("--track", choices=("loop", "straight"), default="loop",
                   help="the paper's loop (default) or a straight road")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--ideal", action="store_true",
                   help="no sensing or actuation noise (default: the experiments' testbed)")
    p.add_argument("--link-host", default="127.0.0.1",
                   help="address of the TCP operator link (default 127.0.0.1)")
    p.add_argument("--link-port", type=int, default=5005, help="TCP link port (default 5005)")
    p.add_argument("--link-token", default=None,
                   help="shared secret for the link's JSON protocol (refuses the byte protocol)")
    p.add_argument("--http-host", default="127.0.0.1",
                   help="address of the web console (default 127.0.0.1)")
    p.add_argument("--http-port", type=int, default=8000, help="web console port (default 8000)")
    p.add_argument("--token", default=None,
                   help="token required to drive from the console/API; bound to a non-loopback "
                   "address without one, a random token is made and printed")
    p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                   help="driver silence before the safe mode applies (default 1 s)")
    p.add_argument("--safe-mode", choices=("stop", "agent"), default="stop",
                   help="without a driver: stop (default) or let the agent follow the lane")
    add_operator_arguments(p)
    p.add_argument("--robots", type=int, default=1, metavar="N",
                   help="robots on the road, 1-8 (default 1): the console picks which one to "
                   "watch and drive; a JSON link message's 'robot' field names the robot it "
                   "drives (docs/fleet.md)")
    p.add_argument("--fps", type=float, default=20.0, help="camera stream rate (default 20)")
    p.add_argument("--no-console", action="store_true", help="run without the web console")
    p.add_argument("--perception", choices=("truth", "vision"), default="truth",
                   help="the controller's lane pose: ground truth + sensing noise (default) or "
                   "the onboard camera + lane-pose estimator")
    p.add_argument("--on-unknown", choices=("stop", "slow"), default="stop",
                   help="command while the vision estimate is unknown (default stop)")
    p.add_argument("--sampler", choices=("argmax", "random", "langevin"), default=None,
                   help="how the action is drawn from pi* (default: the preset's, argmax)")
    p.add_argument("--mcap", type=Path, nargs="?", const=BESIDE_LOG, default=None,
                   metavar="FILE", help="also record the run as MCAP (Foxglove): pose, "
                   "preference, policy, command, camera (default FILE: run.mcap in --out)")
    add_foxglove_argument(p, "the run (the --mcap channels, the robot's world pose, the track)")
    p.add_argument("--open", action="store_true", help="open the console in a web browser")
    p.add_argument("--no-browser", action="store_true",
                   help="do not open a browser (the default; accepted for scripts)")
    add_learning_arguments(p)
    p.set_defaults(func=run)


#: ``--mcap`` given without a file (argparse turns this const into a Path too).
BESIDE_LOG = "<out>/run.mcap"


def default_out(root: Path = Path("runs")) -> Path:
    """A fresh folder ``runs/serve-YYYYmmdd-HHMMSS[-n]``."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = root / f"serve-{stamp}"
    n = 1
    while out.exists():
        n += 1
        out = root / f"serve-{stamp}-{n}"
    return out


def run(args: argparse.Namespace) -> int:
    """Run the live system until the duration ends or a signal arrives; exit code."""
    from fepilot.live import LiveConfig, LiveSystem, is_loopback

    if not (args.duration > 0):
        raise ValueError(f"--duration must be positive, got {args.duration}")
    out = args.out if args.out is not None else default_out()
    if args.mcap is not None and str(args.mcap) == BESIDE_LOG:  # --mcap alone: beside log.csv
        args.mcap = out / "run.mcap"
    fox_host, fox_port = (("127.0.0.1", None) if args.foxglove is None
                          else foxglove_address(args.foxglove, "serve"))
    config = LiveConfig(
        preset=args.preset, seed=args.seed, duration=args.duration, out=out, track=args.track,
        camera_fps=args.fps, link_host=args.link_host, link_port=args.link_port,
        link_token=args.link_token, timeout_s=args.timeout, safe_mode=args.safe_mode,
        ideal=args.ideal, mcap=args.mcap, perception=args.perception,
        on_unknown=args.on_unknown, learn=args.learn, env_model=args.env_model,
        operators=args.operators, foxglove_host=fox_host, foxglove_port=fox_port,
        robots=args.robots,
    )
    token = args.token
    if not args.no_console and token is None and not is_loopback(args.http_host):
        token = secrets.token_urlsafe(12)
    sys.setswitchinterval(0.001)  # let the control thread take the GIL back promptly
    from fepilot import Controller
    from fepilot.cli.policy import parse_overrides
    from fepilot.drive.loop import environment_model
    from fepilot.rover.params import load_preset

    overrides = {**learning_overrides(args), **operator_overrides(args),
                 **parse_overrides(args.overrides)}
    if args.sampler is not None:
        overrides["sampler"] = args.sampler
    params = load_preset(args.preset, **overrides)
    controller = Controller(params, seed=args.seed, environment_model=environment_model(
        params.dt, args.learn, args.env_model, args.estimator))
    system = LiveSystem(config, controller=controller)
    console = None
    stop_signal: list[str] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        stop_signal.append(name)
        system.request_stop(name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            system.start()
        except OSError as exc:
            system.stop("failed to start")
            raise ValueError(f"cannot start the operator link on {args.link_host}:"
                             f"{args.link_port}: {exc.strerror or exc}") from exc
        if not args.no_console:
            from fepilot.console import ConsoleServer, create_app

            console = ConsoleServer(create_app(system, token), args.http_host, args.http_port)
            try:
                console.start()
            except ValueError:
                system.stop("failed to start")
                raise
        print(f"fepilot serve: preset {args.preset}, track {args.track}, seed {args.seed}",
              flush=True)
        print(f"  operator link   tcp://{args.link_host}:{system.link.port} "
              "(bytes F/L/R/S or JSON lines)", flush=True)
        if console is not None:
            url = console.url + (f"?token={token}" if token else "")
            print(f"  console         {url}", flush=True)
            print(f"  headset view    {console.url}headset", flush=True)
            if token:
                print(f"  console token   {token} (needed to drive; watching is open)",
                      flush=True)
        print(f"  logs            {out}/log.csv, metrics.json, config.toml"
              + (", env_model.npz" if controller.learnable else ""), flush=True)
        if args.mcap is not None:
            print(f"  MCAP recording  {args.mcap}", flush=True)
        if system.foxglove is not None:
            print(f"  Foxglove        {system.foxglove.url} (open it in Foxglove, layout "
                  "docs/foxglove-layout.json)", flush=True)
        if config.duration != math.inf:
            print(f"  running for     {config.duration:g} s; Ctrl-C stops the robot", flush=True)
        else:
            print("  Ctrl-C stops the robot and closes the logs", flush=True)
        if args.open and not args.no_browser and console is not None:
            webbrowser.open(console.url)
        while not system.wait(0.25):
            pass
    finally:
        system.stop(system.stop_reason or "stopped")
        if console is not None:
            console.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
    m = system.metrics or {}
    print(f"fepilot serve: stopped ({system.stop_reason}); final command (0, 0); "
          f"{m.get('steps', 0)} rows in {out}/log.csv", flush=True)
    timing = (m.get("live") or {}).get("timing") or {}
    if timing.get("jitter_max_ms") is not None:
        print(f"  control period {timing['period_mean_ms']:.2f} ms mean, jitter "
              f"{timing['jitter_mean_ms']:.2f} ms mean / {timing['jitter_max_ms']:.2f} ms max",
              flush=True)
    return 1 if system.fault else 0
