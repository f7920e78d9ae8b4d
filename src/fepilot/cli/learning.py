"""The options every driving command shares for the environment model (docs/learning.md)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from fepilot.rover.env_model import ESTIMATORS


def add_learning_arguments(p: argparse.ArgumentParser) -> None:
    """``--learn``, ``--env-model`` and ``--explore``."""
    p.add_argument("--learn", choices=("off", "online"), default="off",
                   help="learn the environment model p(x'|x,u) from the run's own transitions "
                   "(online), or keep it fixed (off, the default: the paper's unicycle, or the "
                   "--env-model posterior as it is)")
    p.add_argument("--env-model", type=Path, default=None, metavar="FILE",
                   help="start from a saved environment-model posterior (env_model.npz, written "
                   "at the end of every learning run and by train-model)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                   help="how p(x'|x,u) is learned: the joint filter of the latent pose and the "
                   "gains (filter, the default) or the regression of the measured increments "
                   "(regression); an --env-model file is read by the learner that wrote it "
                   "(docs/learning.md)")
    p.add_argument("--explore", type=float, default=None, metavar="W",
                   help="weight of the exploration term -W * IG(x, u) (expected information "
                   "gain about the model's parameters); default 0")
    p.add_argument("--generative-state", choices=("model", "environment"), default=None,
                   help="q(x'|x,u) beside a learned p: the paper's regression (model) or the "
                   "learned model itself (environment, the default with --learn online or "
                   "--env-model; docs/learning.md)")


def learning_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The rover parameters the learning options set (``explore``, ``generative_state``)."""
    from fepilot.drive.loop import LEARNED_GENERATIVE_STATE, learnable

    can_learn = learnable(args.learn, args.env_model)
    out: dict[str, Any] = {}
    if args.explore is not None:
        if not (math.isfinite(args.explore) and args.explore >= 0):
            raise ValueError(f"--explore must be a finite number >= 0, got {args.explore}")
        out["explore"] = float(args.explore)
    if not can_learn and (args.explore is not None or args.generative_state is not None):
        raise ValueError("--explore and --generative-state need a learnable environment "
                         "model: add --learn online or --env-model FILE")
    if can_learn:
        out["generative_state"] = args.generative_state or LEARNED_GENERATIVE_STATE
    return out


def add_operator_arguments(p: argparse.ArgumentParser) -> None:
    """``--operators``, ``--pooling`` and ``--trust`` (docs/pooling.md, docs/trust.md)."""
    p.add_argument("--operators", choices=("single", "shared"), default="single",
                   help="one driver at a time (single, the default: the first to send drives) or "
                   "everyone pooled in the generative model (shared); a Stop from anyone stops")
    p.add_argument("--pooling", choices=("geometric", "arithmetic"), default=None,
                   help="how the operators' q_i(u|x) combine (default: the preset's, geometric)")
    p.add_argument("--trust", choices=("fixed", "learned"), default=None,
                   help="each operator's sigma_v, sigma_omega and weight: the preset's (fixed, "
                   "the default) or learned by free energy over a sliding window (learned)")


def operator_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The rover parameters the operator options set (``pooling``, ``trust``)."""
    return {k: getattr(args, k) for k in ("pooling", "trust") if getattr(args, k) is not None}
