"""Fitting the models offline from recorded runs (``fepilot train-model --from LOG...``).

The environment model p(x'|x,u) is learned from the transitions in the order they were
recorded (the same Bayesian updates as online learning, docs/learning.md); the first
``1 - holdout`` of them are learned first and the rest are predicted before they are learned,
which gives held-out one-step errors for the learned model and the nominal unicycle. The
generative state model q(x'|x,u) can be refitted too: the authors' affine regression
[d, phi, v, omega, dt] -> [d', phi'] by least squares on the same transitions (their .npz
format).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fepilot.recording.transitions import Transitions
from fepilot.rover.env_model import (
    EnvContext,
    LearnableLaneModel,
    LearnedLaneModelConfig,
    make_environment_model,
)
from fepilot.rover.kinematics import unicycle_lane_step
from fepilot.rover.model import LinearStateModel
from fepilot.rover.train import fit_linear

__all__ = ["FitReport", "fit_environment_model", "fit_generative_model"]


@dataclass
class FitReport:
    """What the fit found.

    Attributes
    ----------
    model : LearnableLaneModel
        The posterior after every transition.
    n_train, n_test : int
        Transitions learned before the held-out ones, and held-out ones.
    rms_nominal, rms_learned : array (2,)
        Held-out one-step RMS error (d in m, phi in rad) of the nominal unicycle and of the
        model learned from the first ``n_train`` transitions.
    rejected : int
        Transitions the model refused (outliers, invalid values).
    """

    model: LearnableLaneModel
    n_train: int
    n_test: int
    rms_nominal: NDArray[np.float64]
    rms_learned: NDArray[np.float64]
    rejected: int

    def text(self) -> str:
        """A short report, one line per state component."""
        g = self.model.gains()
        s = self.model.gain_std()
        lines = [f"learned from {self.n_train + self.n_test} transitions "
                 f"({self.rejected} rejected); one-step RMS error on the last {self.n_test} "
                 "(held out while learning the rest):",
                 f"  d'   nominal unicycle {self.rms_nominal[0] * 100:.3f} cm, learned "
                 f"{self.rms_learned[0] * 100:.3f} cm",
                 f"  phi' nominal unicycle {self.rms_nominal[1]:.4f} rad, learned "
                 f"{self.rms_learned[1]:.4f} rad",
                 "  gains: " + ", ".join(f"{k} {g[k]:+.3f} ± {s[k]:.3f}" for k in g)]
        return "\n".join(lines)


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


def fit_environment_model(
    tr: Transitions,
    config: LearnedLaneModelConfig | None = None,
    holdout: float = 0.3,
    progress: Callable[[int], None] | None = None,
) -> FitReport:
    """Learn p(x'|x,u) from ``tr`` in recording order; held-out errors on the last part.

    Raises
    ------
    ValueError
        If ``holdout`` is not in [0, 1), or the transitions' period differs from the
        configuration's.
    """
    if not (0.0 <= holdout < 1.0):
        raise ValueError(f"holdout must be in [0, 1), got {holdout!r}")
    cfg = config or LearnedLaneModelConfig(dt=tr.dt)
    if math.isfinite(tr.dt) and abs(tr.dt - cfg.dt) > 0.01 * cfg.dt:
        raise ValueError(f"the logs' control period is {tr.dt:.3f} s, the model's {cfg.dt} s")
    model = make_environment_model(cfg)
    T = len(tr)
    n_train = T - math.floor(holdout * T)
    err_nom, err_learn = [], []
    for i in range(T):
        ctx = EnvContext(u_hist=tr.u_hist[i], kappa=float(tr.kappa[i]))
        if i >= n_train:  # predict first, then learn: a held-out one-step error
            pred = model.mean(tr.x[i], tr.u[i][None, :], ctx)[0]
            nominal = unicycle_lane_step(tr.x[i], tr.u[i][None, :], cfg.dt)[0]
            err_learn.append(pred - tr.x_next[i])
            err_nom.append(nominal - tr.x_next[i])
        model.observe(tr.x[i], tr.u[i], ctx, tr.x_next[i])
        if progress is not None:
            progress(i + 1)

    def rms(errs: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        if not errs:
            return np.full(2, math.nan)
        e = np.array(errs)
        e[:, 1] = _wrap(e[:, 1])
        return np.asarray(np.sqrt(np.mean(e**2, axis=0)), dtype=np.float64)

    return FitReport(model, n_train, T - n_train, rms(err_nom), rms(err_learn), model.rejected)


def fit_generative_model(tr: Transitions, sigma: float = 0.1) -> LinearStateModel:
    """The authors' q(x'|x,u) regression refitted on real transitions (least squares)."""
    features = np.c_[tr.x, tr.u, np.full(len(tr), tr.dt)]
    target = tr.x.copy()
    target[:, 1] = tr.x[:, 1] + _wrap(tr.x_next[:, 1] - tr.x[:, 1])  # unwrapped heading
    target[:, 0] = tr.x_next[:, 0]
    coef, intercept = fit_linear(features, target)
    return LinearStateModel(coef=coef, intercept=intercept, dt=tr.dt, sigma=sigma)
