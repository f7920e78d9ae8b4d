"""``fepilot train-model``: fit the generative state model on synthetic unicycle data, or fit the
environment model (and optionally q) from recorded runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from fepilot.rover.env_model import ESTIMATORS
from fepilot.rover.train import TrainingSpec, synthetic_transitions, train_model


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    p = sub.add_parser(
        "train-model",
        help="train q(x'|x,u) on synthetic data, or learn p(x'|x,u) from recorded runs",
        description="Without --from: generate synthetic transitions from the simplified unicycle "
        "model, fit the linear regression [d, phi, v, omega, dt] -> [d', phi'] in closed form and "
        "save coef (2x5) and intercept (2) in the authors' .npz format (the defaults reproduce "
        "the model shipped with the package bit for bit). With --from LOG...: learn the "
        "environment model p(x'|x,u) from the transitions of recorded runs (log.csv of "
        "fepilot experiment / serve / ros, or their .mcap files), report its held-out one-step "
        "error against the nominal unicycle's and save the posterior (env_model.npz, for "
        "--env-model); --generative also refits q(x'|x,u) from the same transitions.",
    )
    p.add_argument("--out", required=True, type=Path,
                   help="output .npz file (the generative model, or with --from the "
                   "environment-model posterior)")
    p.add_argument("--from", dest="logs", nargs="+", type=Path, default=None, metavar="LOG",
                   help="recorded runs to learn from: log.csv or .mcap files")
    p.add_argument("--generative", type=Path, default=None, metavar="FILE",
                   help="with --from: also refit q(x'|x,u) and save it here (authors' format)")
    p.add_argument("--holdout", type=float, default=0.3, metavar="F",
                   help="with --from: share of the last transitions held out for the error "
                   "report (default 0.3)")
    p.add_argument("--seed", type=int, default=TrainingSpec.seed)
    p.add_argument("--samples", type=int, default=TrainingSpec.n_samples)
    p.add_argument("--estimator", choices=ESTIMATORS, default="filter",
                   help="with --from: the joint filter of the latent pose and the gains "
                   "(filter, the default) or the regression of the measured increments")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.logs is not None:
        return _from_logs(args)
    if args.generative is not None:
        raise ValueError("--generative needs --from LOG...")
    spec = TrainingSpec(n_samples=args.samples, seed=args.seed)
    model = train_model(spec)
    model.save(args.out)
    features, targets = synthetic_transitions(spec)
    pred = features @ model.coef.T + model.intercept
    rmse = ((targets - pred) ** 2).mean(axis=0) ** 0.5
    print(f"wrote {args.out}: coef (2x5), intercept (2) from {spec.n_samples} transitions "
          f"(seed {spec.seed}); RMSE d' = {rmse[0]:.5f} m, phi' = {rmse[1]:.5f} rad")
    return 0


def _from_logs(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from fepilot.experiments.fit import fit_environment_model, fit_generative_model
    from fepilot.recording.transitions import read_transitions
    from fepilot.rover.env_model import LearnedLaneModelConfig

    tr = read_transitions(args.logs, history=LearnedLaneModelConfig().history)
    print(f"{len(tr)} transitions from {len(args.logs)} log(s), control period {tr.dt:.3f} s")
    with tqdm(total=len(tr), desc="learning", unit="step", disable=args.quiet) as bar:
        cfg = LearnedLaneModelConfig(dt=round(tr.dt, 6), estimator=args.estimator)
        report = fit_environment_model(tr, cfg,
                                       holdout=args.holdout,
                                       progress=lambda k: bar.update(k - bar.n))
    report.model.save(args.out)
    print(report.text())
    print(f"wrote {args.out} (use it with --env-model)")
    if args.generative is not None:
        q = fit_generative_model(tr)
        q.save(args.generative)
        print(f"wrote {args.generative}: q(x'|x,u) refitted on the same transitions")
    return 0
