"""``fepilot train-model``: fit the generative state model on synthetic unicycle data."""

from __future__ import annotations

import argparse
from pathlib import Path

from fepilot.rover.train import TrainingSpec, synthetic_transitions, train_model


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train-model",
        help="train the generative state model q(x'|x,u) and save it as .npz",
        description="Generate synthetic transitions from the simplified unicycle model, fit the "
        "linear regression [d, phi, v, omega, dt] -> [d', phi'] in closed form and save coef "
        "(2x5) and intercept (2) in the authors' .npz format. The defaults reproduce the "
        "model shipped with the package bit for bit.",
    )
    p.add_argument("--out", required=True, type=Path, help="output .npz file")
    p.add_argument("--seed", type=int, default=TrainingSpec.seed)
    p.add_argument("--samples", type=int, default=TrainingSpec.n_samples)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = TrainingSpec(n_samples=args.samples, seed=args.seed)
    model = train_model(spec)
    model.save(args.out)
    features, targets = synthetic_transitions(spec)
    pred = features @ model.coef.T + model.intercept
    rmse = ((targets - pred) ** 2).mean(axis=0) ** 0.5
    print(f"wrote {args.out}: coef (2x5), intercept (2) from {spec.n_samples} transitions "
          f"(seed {spec.seed}); RMSE d' = {rmse[0]:.5f} m, phi' = {rmse[1]:.5f} rad")
    return 0
