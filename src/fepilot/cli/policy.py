"""``fepilot policy``: the integrated policy for one state and preference, as a table or JSON."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from fepilot.rover.controller import Controller, RoverPolicy
from fepilot.rover.params import preset_names
from fepilot.rover.preferences import Preference


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "policy",
        help="print the integrated policy pi*(u|x) for one state and preference",
        description="Compute pi*(u|x) ∝ q(u|x) exp(-l~(x,u)) on the action grid for a lane pose "
        "(d, phi) and a preference, and print the most probable actions (or everything as JSON).",
    )
    p.add_argument("--preset", default="full_lap",
                   help=f"parameter preset ({', '.join(preset_names())}) or a TOML file")
    p.add_argument("--state", nargs=2, type=float, metavar=("D", "PHI"), default=(0.0, 0.0),
                   help="lane pose: lateral deviation d (m) and heading error phi (rad)")
    p.add_argument("--preference", default="F", choices=["F", "L", "R", "S", "none"],
                   help="operator preference (none: no human input, uniform q(u))")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. --set sigma_v=0.3 (repeatable)")
    p.add_argument("--top", type=int, default=10, help="rows of the table (default 10)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> typed values (TOML syntax for the value, bare strings allowed)."""
    import tomllib

    out: dict[str, object] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"override {item!r} is not NAME=VALUE")
        try:
            out[name.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[name.strip()] = value.strip()
    return out


def format_table(pol: RoverPolicy, top: int) -> str:
    """A readable table of the ``top`` most probable actions."""
    order = np.argsort(-pol.log_probs)[: max(top, 1)]
    lines = [
        f"preference {pol.preference.label} (u_ref v={pol.u_ref[0]:.3f} m/s, "
        f"omega={pol.u_ref[1]:.3f} rad/s); M = {pol.M} actions",
        f"Z = {pol.Z:.6g}   free energy -log Z = {pol.free_energy:.6f}   barrier: "
        f"{'ACTIVE' if pol.barrier else 'off'}",
        f"chosen: v = {pol.chosen[0]:.3f} m/s, omega = {pol.chosen[1]:.3f} rad/s"
        + ("  (Stop bypasses the policy)" if pol.bypassed else ""),
        "",
        f"{'v':>7} {'omega':>7} {'prob':>9} {'log q(u)':>9} {'KL':>9} {'E[c]':>9} {'loss':>9}",
    ]
    for i in order:
        lines.append(
            f"{pol.actions[i, 0]:7.3f} {pol.actions[i, 1]:7.3f} {pol.probs[i]:9.5f} "
            f"{pol.log_q_u[i]:9.4f} {pol.kl[i]:9.5f} {pol.expected_cost[i]:9.4f} "
            f"{pol.loss[i]:9.4f}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    ctrl = Controller.from_preset(args.preset, **parse_overrides(args.set))
    pol = ctrl.policy(np.array(args.state, dtype=float), Preference.parse(args.preference))
    if args.json:
        print(json.dumps(pol.to_dict(), indent=2))
    else:
        print(format_table(pol, args.top))
    return 0
