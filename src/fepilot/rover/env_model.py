"""The rover's learnable environment model: a bank of actuation filters with model selection.

Each candidate b of a grid of actuation models (dead time delta_b, lag tau_b) filters the
command sequence into the mean command over the period, u_bar = sum_j c_j(delta_b, tau_b)
u_{k-j} (``fepilot.rover.actuation``), and predicts y = x' - x = Theta phi(x, u_bar, ctx) + e
with the F = 4 features of ``FEATURES``; each has its own conjugate MNIW posterior
(``fepilot.core.bayes.MNIWBank``, batched), and the bank's weights are the models' posterior
probabilities (their evidence). Predictions are the moment-matched mixture over the bank. With
delta = tau = 0 and Theta0 the mean is the paper's exact one-step unicycle. Derivation and
physical reading: docs/learning.md.
"""

from __future__ import annotations

import dataclasses
import math
import zipfile
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.bayes import MNIWBank, MNIWPosterior, RejectedUpdate
from fepilot.core.config import check_keys
from fepilot.rover.actuation import EnvContext, actuation_taps
from fepilot.rover.model import write_npz_deterministic

FloatArray = NDArray[np.float64]

__all__ = ["ESTIMATORS", "FEATURES", "FILE_VERSION", "GAINS", "ROWS", "EnvContext",
           "LearnableLaneModel", "LearnedLaneModel", "LearnedLaneModelConfig",
           "load_environment_model", "make_environment_model", "nominal_theta",
           "nominal_theta_dict"]

#: The feature order of phi(x, u_bar, ctx) (docs/learning.md, "Features").
FEATURES: tuple[str, ...] = ("S", "w", "s", "k")
#: The rows of Theta: the components of x = (d, phi).
ROWS: tuple[str, ...] = ("d", "phi")
#: Physical gains as single coefficients: name -> (row, feature).
GAINS: dict[str, tuple[str, str]] = {
    "speed_gain": ("d", "S"),  # dimensionless
    "turn_gain": ("phi", "w"),  # dimensionless
    "trim_rate": ("phi", "s"),  # rad/m
    "curvature_coupling": ("phi", "k"),  # dimensionless, physically -speed_gain
}
#: The learners of p(x'|x,u) (``LearnedLaneModelConfig.estimator``).
ESTIMATORS: tuple[str, ...] = ("filter", "regression")
#: Version of the .npz layout written by ``save``.
FILE_VERSION = 2
_D, _F = len(ROWS), len(FEATURES)
_GAIN_INDEX = {name: (ROWS.index(r), FEATURES.index(f)) for name, (r, f) in GAINS.items()}
_FILE_KEYS = ("M", "V", "Psi", "nu", "n", "trace_V_max", "log_w", "M0", "V0", "Psi0", "nu0",
              "dt", "history", "delays", "lags", "features", "version")


def nominal_theta() -> FloatArray:
    """Theta0 (2, 4): 1 on (d, S) and (phi, w), so mu_p is the exact unicycle."""
    theta = np.zeros((_D, _F))
    theta[0, FEATURES.index("S")] = 1.0
    theta[1, FEATURES.index("w")] = 1.0
    return theta


def _theta_dict(M: FloatArray, delay: float, lag: float) -> dict[str, float]:
    out = {f"theta_{r}_{f}": float(M[i, j]) for i, r in enumerate(ROWS)
           for j, f in enumerate(FEATURES)}
    return {**out, "theta_delay": float(delay), "theta_lag": float(lag)}


def nominal_theta_dict() -> dict[str, float]:
    """``theta_dict()`` of the paper's fixed unicycle: Theta0, delay 0 s, lag 0 s."""
    return _theta_dict(nominal_theta(), 0.0, 0.0)


def _scalar(a: NDArray[Any], name: str) -> float:
    """The one number of a stored array (``write_npz_deterministic`` stores scalars as (1,))."""
    if a.size != 1:
        raise ValueError(f"{name} must hold one number, got shape {a.shape}")
    return float(a.reshape(-1)[0])


def _wrap(a: FloatArray) -> FloatArray:
    """Angle to (-pi, pi]."""
    return np.asarray(np.pi - np.mod(np.pi - a, 2.0 * np.pi), dtype=np.float64)


def normalized_log(log_w: FloatArray) -> FloatArray:
    """log w - log sum exp(log w): log weights normalized to probabilities (log-sum-exp)."""
    top = float(np.max(log_w))
    return np.asarray(log_w - (top + math.log(float(np.sum(np.exp(log_w - top))))),
                      dtype=np.float64)


def _floats(name: str, value: Any) -> tuple[float, ...]:
    vals = tuple(float(v) for v in value)
    if not vals or not all(math.isfinite(v) and v >= 0 for v in vals) or len(set(vals)) < len(
            vals):
        raise ValueError(f"LearnedLaneModelConfig.{name} must be distinct finite numbers >= 0, "
                         f"got {value!r}")
    return vals


@dataclass(frozen=True)
class LearnedLaneModelConfig:
    """Prior, actuation bank and online-learning settings of :class:`LearnedLaneModel`.

    The prior of every model of the bank (docs/learning.md, "The prior"):
    Theta | Sigma ~ MN(Theta0, Sigma, V0), V0 = diag(prior_std^2 / sigma_home(j)^2) with
    sigma_home = sigma_d for S and sigma_phi for w, s, k, and Sigma ~ IW(Psi0, nu0) with
    Psi0 = (nu0 - 3) diag(sigma_d^2, sigma_phi^2), so that E[Sigma] = diag(sigma_d^2,
    sigma_phi^2). The bank is the grid ``delays`` x ``lags`` (delay-major), uniform prior.
    """

    dt: float = 0.2  # control period, s
    prior_std: float = 0.5  # prior std of each coefficient in its home row, dimensionless
    sigma_d: float = 0.02  # prior guess of the one-step noise std of d, m
    sigma_phi: float = 0.08  # prior guess of the one-step noise std of phi, rad
    nu0: float = 5.0  # inverse-Wishart degrees of freedom, > D + 1 = 3 (D + 3: weak)
    forget: float = 1.0  # forgetting factor lambda in (2/3, 1]; 1 is exact Bayes
    gate: float | None = 25.0  # Mahalanobis^2 outlier threshold; None or inf disables
    gate_patience: int = 5  # consecutive gated observations after which the gate opens
    history: int = 8  # H: previous commands the actuation filters see (periods)
    delays: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)  # candidate delta, s
    lags: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)  # candidate tau, s
    # Learn only while driving: the commanded speed of this and of the previous period at
    # least this (m/s). Slower, the motors' deadband rules and the model is not linear.
    min_speed: float = 0.1
    # W: consecutive transitions summed into one learning increment x_{k+W} - x_k (docs,
    # "Multi-step increments"); 1 learns from every one-step increment.
    window: int = 1
    # E: the actuation models' evidence is scored on E-increment predictions from the bank as
    # it was E increments ago (docs, "The evidence window"); 1 scores every increment.
    evidence_window: int = 1
    # Which learner ``make_environment_model`` builds: "filter", the joint filter of the latent
    # pose and the gains (docs, "The joint filter"), or "regression", the conjugate regression
    # of the measured increments (``LearnedLaneModel``).
    estimator: str = "filter"
    # The joint filter's noise (docs, "The joint filter"): the one-step residual variance,
    # a running mean with this memory and ``noise_weight`` pseudo-observations of sigma_d^2,
    # sigma_phi^2, is split into process and measurement noise by each hypothesis rho (the
    # measurement noise's share); the hypotheses are weighed by their evidence.
    noise_weight: float = 20.0
    noise_forget: float = 0.98
    noise_splits: tuple[float, ...] = (0.3, 0.6, 0.85, 0.95, 0.99)
    # The joint filter's Occam's window: with forget = 1, a filter whose weight falls below
    # this times the largest is dropped for good (docs, "Occam's window"); 0 keeps them all.
    prune_below: float = 1e-12

    def __post_init__(self) -> None:
        for name in ("dt", "prior_std", "sigma_d", "sigma_phi"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"LearnedLaneModelConfig.{name} must be > 0, got {value!r}")
        if not self.nu0 > _D + 1:
            raise ValueError(f"nu0 must be > D + 1 = {_D + 1}, got {self.nu0}")
        # nu -> 1 / (1 - lambda) under forgetting; it must stay > D + 1 (docs, "Forgetting").
        if not _D / (_D + 1) < self.forget <= 1.0:
            raise ValueError(f"forget must be in ({_D}/{_D + 1}, 1], got {self.forget}")
        if self.gate is not None and not self.gate > 0:
            raise ValueError(f"gate must be > 0, None or inf, got {self.gate}")
        if int(self.gate_patience) != self.gate_patience or self.gate_patience < 0:
            raise ValueError(f"gate_patience must be an integer >= 0, got {self.gate_patience}")
        if not (math.isfinite(self.min_speed) and self.min_speed >= 0):
            raise ValueError(f"min_speed must be a finite number >= 0, got {self.min_speed!r}")
        if int(self.window) != self.window or self.window < 1:
            raise ValueError(f"window must be an integer >= 1, got {self.window!r}")
        if int(self.evidence_window) != self.evidence_window or self.evidence_window < 1:
            raise ValueError(f"evidence_window must be an integer >= 1, "
                             f"got {self.evidence_window!r}")
        if int(self.history) != self.history or self.history < 1:
            raise ValueError(f"history must be an integer >= 1, got {self.history!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if not (math.isfinite(self.noise_weight) and self.noise_weight > 0):
            raise ValueError(f"noise_weight must be > 0, got {self.noise_weight!r}")
        if not 0.0 < self.noise_forget <= 1.0:
            raise ValueError(f"noise_forget must be in (0, 1], got {self.noise_forget!r}")
        splits = tuple(float(r) for r in self.noise_splits)
        if not splits or len(set(splits)) < len(splits) or not all(0 < r < 1 for r in splits):
            raise ValueError(f"noise_splits must be distinct numbers in (0, 1), "
                             f"got {self.noise_splits!r}")
        object.__setattr__(self, "noise_splits", splits)
        if not 0.0 <= self.prune_below < 1.0:
            raise ValueError(f"prune_below must be in [0, 1), got {self.prune_below!r}")
        object.__setattr__(self, "delays", _floats("delays", self.delays))
        object.__setattr__(self, "lags", _floats("lags", self.lags))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearnedLaneModelConfig:
        """Build from a mapping (a TOML table); an unknown key is an error naming it."""
        check_keys(cls, data)
        return cls(**dict(data))

    def prior(self) -> MNIWPosterior:
        """The MNIW prior of each model, described in the class docstring."""
        sigma_home = np.where(np.array(FEATURES) == "S", self.sigma_d, self.sigma_phi)
        V0 = np.diag(self.prior_std**2 / sigma_home**2)  # Var Theta_ij = E[Sigma_ii] V0_jj
        Psi0 = (self.nu0 - _D - 1) * np.diag([self.sigma_d**2, self.sigma_phi**2])
        return MNIWPosterior.prior(nominal_theta(), V0, Psi0, self.nu0)

    def grid(self) -> tuple[FloatArray, FloatArray]:
        """The bank's candidate (delay, lag), each (B,), delay-major, s."""
        delay, lag = np.meshgrid(self.delays, self.lags, indexing="ij")
        return delay.reshape(-1), lag.reshape(-1)


class LearnableLaneModel(ABC):
    """What every learnable p(x'|x,u) of a bank of actuation models shares (docs/learning.md).

    The bank is the grid ``config.delays`` x ``config.lags``; each model b filters the command
    sequence into the period's mean command (Eq. taps) and has its own belief about the gains;
    ``log_w`` are the models' normalized log posterior probabilities. Subclasses provide the
    belief: :class:`LearnedLaneModel` (conjugate regression of the measured increments) and
    :class:`fepilot.rover.env_filter.FilteredLaneModel` (the joint filter of the latent pose).

    Attributes
    ----------
    config : LearnedLaneModelConfig
    delays, lags : arrays (B,)
        Each model's (delta, tau), s.
    taps : array (B, H + 1)
        Each model's actuation filter c_j(delta_b, tau_b).
    dt : float
        Control period, s.
    log_w : array (B,)
    """

    #: The learner's name in ``ESTIMATORS`` (what ``LearnedLaneModelConfig.estimator`` builds).
    estimator: str = ""
    sigma: float
    accepted: int
    rejected: int
    skipped: int
    last_rejection: str | None
    _gated_run: int  # consecutive gated observations (docs, "Gating")

    def __init__(self, config: LearnedLaneModelConfig | None = None) -> None:
        self.config = config or LearnedLaneModelConfig()
        self.dt = float(self.config.dt)
        self.history = int(self.config.history)
        self.delays, self.lags = self.config.grid()
        self.taps = actuation_taps(self.delays, self.lags, self.dt, self.history)  # (Eq. taps)

    @property
    def B(self) -> int:
        """Number of actuation models in the bank."""
        return int(self.delays.shape[0])

    @property
    @abstractmethod
    def log_w(self) -> FloatArray:
        """Normalized log posterior probabilities of the B actuation models, (B,)."""

    @property
    def weights(self) -> FloatArray:
        """Posterior probabilities w_b of the models, (B,)."""
        return np.asarray(np.exp(self.log_w), dtype=np.float64)

    @property
    def map_index(self) -> int:
        """Index of the most probable actuation model."""
        return int(np.argmax(self.log_w))

    def _average(self, a: FloatArray) -> FloatArray:
        """sum_b w_b a_b, as a_ref + sum_b w_b (a_b - a_ref) (ref the MAP): exact if all agree."""
        ref = a[self.map_index]
        return np.asarray(ref + np.tensordot(self.weights, a - ref, axes=(0, 0)),
                          dtype=np.float64)

    def _gate(self, m2: FloatArray) -> None:
        """Raise RejectedUpdate if the weight-averaged Mahalanobis^2 exceeds the gate (docs,
        "Gating"), unless ``gate_patience`` observations in a row were gated."""
        gate = self.config.gate
        if gate is None or not math.isfinite(gate):
            return
        m2_bar = float(self.weights @ m2)
        if m2_bar <= gate:
            self._gated_run = 0
        elif self._gated_run < self.config.gate_patience:
            self._gated_run += 1
            raise RejectedUpdate(f"gated: Mahalanobis^2 {m2_bar:.3g} > gate {gate:g} "
                                 f"({self._gated_run} in a row)")

    def _driving(self, u: FloatArray, ctx: EnvContext | None) -> bool:
        """Whether the transition is in the operating region (docs, "The operating region");
        if not, it is counted in ``skipped`` and ``last_rejection`` says why."""
        v_prev = (ctx or EnvContext()).u_prev[0]
        if u[0] >= self.config.min_speed and v_prev >= self.config.min_speed:
            return True
        self.skipped += 1  # crawling or turning in place: the deadband, not the model
        self.last_rejection = (f"not driving: v = {u[0]:.3g}, previous {v_prev:.3g} m/s "
                               f"< min_speed {self.config.min_speed:g}")
        return False

    def mean_command(self, u: ArrayLike, ctx: EnvContext | None = None,
                     held: bool = False) -> FloatArray:
        """u_bar_b = c_b0 u + sum_{j>=1} c_bj u_{k-j} for every model and action (Eq. taps).

        Parameters
        ----------
        u : array (M, 2)
            Actions (v, omega), m/s and rad/s.
        ctx : EnvContext, optional
            The previous commands (default: zeros).
        held : bool
            The action held through the filter: u_bar = u (the taps sum to 1).

        Returns
        -------
        array (B, M, 2)
        """
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 2 or u.shape[1] != 2:
            raise ValueError(f"u must be (M, 2), got {u.shape}")
        if held:
            return np.broadcast_to(u, (self.B, *u.shape))
        past = self.taps[:, 1:] @ (ctx or EnvContext()).history(self.history)  # (B, 2)
        return np.asarray(self.taps[:, :1, None] * u[None] + past[:, None, :], dtype=np.float64)

    @staticmethod
    def _states(x: ArrayLike) -> FloatArray:
        xs = np.asarray(x, dtype=np.float64)
        if xs.shape[-1:] != (2,) or xs.ndim > 2:
            raise ValueError(f"x must be (N, 2) or (2,), got {xs.shape}")
        return xs.reshape(-1, 2)

    @staticmethod
    def _check_transition(x: ArrayLike, u: ArrayLike,
                          x_next: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        x, u, x_next = (np.asarray(a, dtype=np.float64) for a in (x, u, x_next))
        if x.shape != (2,) or u.shape != (2,) or x_next.shape != (2,):
            raise ValueError(f"x, u, x_next must be (2,), got {x.shape}, {u.shape}, {x_next.shape}")
        return x, u, x_next

    @abstractmethod
    def _mixture(self, x: FloatArray, u: ArrayLike, ctx: EnvContext | None,
                 held: bool, cov: bool) -> tuple[FloatArray, FloatArray | None]:
        """Mixture mean of x' - x (N, M, 2) and, if ``cov``, covariance (N, M, 2, 2)."""

    def _spread(self, delta_b: FloatArray, cov: bool,
                w: FloatArray | None = None) -> tuple[FloatArray, FloatArray | None]:
        """The mixture mean sum_b w_b mu_b (K, D) of the models' means ``delta_b`` (B, K, D),
        and, if ``cov``, the spread between them sum_b w_b (mu_b - mu)(mu_b - mu)^T (K, D, D)
        (Eq. mixture); ``w`` defaults to ``weights``. The mean is computed as mu_ref + sum_b
        w_b (mu_b - mu_ref), ref the MAP model: exact when every model agrees."""
        w = self.weights if w is None else w
        ref = int(np.argmax(w))
        B, K, D = delta_b.shape
        dev = delta_b - delta_b[ref]
        delta = delta_b[ref] + (w @ dev.reshape(B, -1)).reshape(K, D)
        if not cov:
            return delta, None
        dev = dev - (delta - delta_b[ref])  # mu_b - mu, (B, K, D)
        out = np.empty((K, D, D))
        for i in range(D):  # D = 2: three products, each a (B,) @ (B, K) contraction
            for j in range(i, D):
                out[:, i, j] = w @ (dev[..., i] * dev[..., j])
                out[:, j, i] = out[:, i, j]
        return delta, out

    def mean(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None,
             held: bool = False) -> FloatArray:
        """mu_p: the mixture's predicted next pose, (N, M, 2) or (M, 2).

        ``held``: the action held through the actuation filter (u_bar = u for every model),
        the steady effect the policy chooses between (docs, "The mixture prediction").
        """
        x = np.asarray(x, dtype=np.float64)
        delta, _ = self._mixture(x, u, ctx, held, cov=False)
        out = x.reshape(-1, 1, 2) + delta
        return np.asarray(out[0] if x.ndim == 1 else out, dtype=np.float64)

    def predict(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None, held: bool = False
    ) -> tuple[FloatArray, FloatArray]:
        """Moment-matched mixture predictive: mean (N, M, 2) and covariance (N, M, 2, 2).

        mean = x + sum_b w_b mu_b, cov = sum_b w_b (C_b + (mu_b - mu)(mu_b - mu)^T), with
        (mu_b, C_b) each model's predictive moments (Eq. mixture). For a single state (2,):
        (M, 2) and (M, 2, 2). ``held`` as in :meth:`mean` (what the policy uses).
        """
        x = np.asarray(x, dtype=np.float64)
        delta, cov = self._mixture(x, u, ctx, held, cov=True)
        assert cov is not None
        mean = x.reshape(-1, 1, 2) + delta
        if x.ndim == 1:
            return np.asarray(mean[0], dtype=np.float64), cov[0]
        return np.asarray(mean, dtype=np.float64), cov

    @abstractmethod
    def info_gain(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None) -> FloatArray:
        """Expected information about the gains of the next observation, nats, (N, M)."""

    @abstractmethod
    def observe(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None, x_next: ArrayLike
    ) -> bool:
        """Learn from one transition x -(u)-> x_next, each (2,); True if accepted."""

    @abstractmethod
    def _theta_stack(self) -> tuple[FloatArray, FloatArray]:
        """Each model's posterior mean and variance of Theta, each (B, 2, 4)."""

    @property
    def theta(self) -> FloatArray:
        """The mixture mean of Theta (2, 4) in the layout of ``ROWS`` x ``FEATURES``."""
        return self._average(self._theta_stack()[0])

    def theta_dict(self) -> dict[str, float]:
        """{"theta_d_S": ..., "theta_phi_k": ..., "theta_delay": s, "theta_lag": s}, means."""
        w = self.weights
        return _theta_dict(self.theta, float(w @ self.delays), float(w @ self.lags))

    def gains(self) -> dict[str, float]:
        """The physical gains of ``GAINS``: mixture means of single coefficients."""
        theta = self.theta
        return {name: float(theta[i, j]) for name, (i, j) in _GAIN_INDEX.items()}

    def gain_std(self) -> dict[str, float]:
        """Mixture std of each gain: sqrt(sum_b w_b (Var_b + (m_b - m)^2)), within + between."""
        M, var = self._theta_stack()
        total = self._average(var + (M - self._average(M)) ** 2)  # (D, F)
        return {name: float(np.sqrt(total[i, j])) for name, (i, j) in _GAIN_INDEX.items()}

    def actuation(self) -> dict[str, Any]:
        """The actuation posterior: MAP and mean (and std) of delay and lag, s, and the weights.

        Keys: delay_map, lag_map, weight_map, delay_mean, lag_mean, delay_std, lag_std
        (floats) and weights, delays, lags (arrays (B,)).
        """
        w, b = self.weights, self.map_index
        mean_d, mean_l = float(w @ self.delays), float(w @ self.lags)
        return {
            "delay_map": float(self.delays[b]), "lag_map": float(self.lags[b]),
            "weight_map": float(w[b]), "delay_mean": mean_d, "lag_mean": mean_l,
            "delay_std": math.sqrt(max(float(w @ (self.delays - mean_d) ** 2), 0.0)),
            "lag_std": math.sqrt(max(float(w @ (self.lags - mean_l) ** 2), 0.0)),
            "weights": w, "delays": self.delays.copy(), "lags": self.lags.copy(),
        }

    @abstractmethod
    def save(self, path: str | Path) -> None:
        """Write the posterior to an .npz, deterministically."""


class LearnedLaneModel(LearnableLaneModel):
    """p(x'|x,u) learned by conjugate regression of the measured increments (docs/learning.md).

    Parameters
    ----------
    config : LearnedLaneModelConfig, optional
    prior : MNIWPosterior, optional
        The prior of every model; overrides ``config.prior()`` (``load`` uses the file's);
        must be (2, 4).

    Attributes
    ----------
    bank : MNIWBank
        The B posteriors, (B, 2, 4) etc.
    log_w : array (B,)
        Log posterior probabilities of the models (normalized).
    prior : MNIWPosterior
    sigma : float
        sqrt of the mean diagonal of the mixture's E[Sigma] (the scalar of the isotropic
        protocol).
    accepted, rejected : int
        Observations accepted / refused (gated or ``RejectedUpdate``) since construction.
    last_rejection : str or None
        Why the last observation was refused (None after an accepted one).
    """

    estimator = "regression"

    def __init__(
        self, config: LearnedLaneModelConfig | None = None, prior: MNIWPosterior | None = None
    ) -> None:
        super().__init__(config)
        self.prior = self.config.prior() if prior is None else prior
        if self.prior.M.shape != (_D, _F):
            raise ValueError(f"prior must be ({_D}, {_F}), got {self.prior.M.shape}")
        self.reset()

    @property
    def log_w(self) -> FloatArray:
        """Normalized log posterior probabilities of the B actuation models, (B,)."""
        return self._log_w

    @log_w.setter
    def log_w(self, value: FloatArray) -> None:
        self._log_w = value

    def _sigma(self) -> float:
        S = self._average(self.bank.expected_sigma())
        return float(np.sqrt(np.mean(np.diag(S))))

    def reset(self) -> None:
        """Back to the prior (every model, uniform weights); the counters restart."""
        self.bank: MNIWBank = MNIWBank.repeat(self.prior, self.B)
        self.log_w = np.full(self.B, -math.log(self.B))  # uniform prior
        self.accepted = 0
        self.rejected = 0
        self.skipped = 0  # transitions outside the linear region (config.min_speed)
        self._window: tuple[FloatArray, FloatArray, FloatArray, int] | None = None
        self.pending = 0  # transitions waiting in the current window
        self._evidence: tuple[MNIWBank, FloatArray, FloatArray, FloatArray, int] | None = None
        self.last_rejection: str | None = None
        self._gated_run = 0
        self.sigma = self._sigma()

    def _phi(self, x: FloatArray, u: ArrayLike, ctx: EnvContext | None,
             held: bool) -> FloatArray:
        """Features (B', N, M, F) for states x (N, 2); B' = 1 when ``held`` (all models agree)."""
        ctx = ctx or EnvContext()
        heading = x[None, :, 1:2]  # (1, N, 1)
        u_bar = self.mean_command(u, ctx, held)  # (B, M, 2)
        if held:
            u_bar = u_bar[:1]
        dt = self.dt
        v, omega = u_bar[:, None, :, 0], u_bar[:, None, :, 1]  # (B', 1, M)
        half = 0.5 * omega * dt  # h_bar = omega_bar dt / 2
        S = v * dt * np.sinc(half / np.pi) * np.sin(heading + half)  # the unicycle's delta d
        out = np.empty((*S.shape, _F))
        out[..., 0] = S
        out[..., 1] = omega * dt  # w
        out[..., 2] = v * dt  # s
        out[..., 3] = ctx.kappa * v * dt  # k
        return out

    def features(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None, held: bool = False
    ) -> FloatArray:
        """phi_b(x, u_bar_b, ctx) in the order of ``FEATURES``, for every model.

        Parameters
        ----------
        x : array (N, 2) or (2,)
            Lane poses (d, phi), m and rad.
        u : array (M, 2)
            Actions (v, omega), m/s and rad/s.
        ctx : EnvContext, optional
            Previous commands and curvature (default: zeros).
        held : bool
            The action held through the filter (u_bar = u for every model).

        Returns
        -------
        array (B, N, M, 4), or (B, M, 4) for a single state
        """
        xs = self._states(x)
        out = np.broadcast_to(self._phi(xs, u, ctx, held), (self.B, xs.shape[0],
                                                             np.shape(u)[0], _F))
        return out[:, 0] if np.ndim(x) == 1 else out

    def _mixture(self, x: FloatArray, u: ArrayLike, ctx: EnvContext | None,
                 held: bool, cov: bool) -> tuple[FloatArray, FloatArray | None]:
        """Mixture mean of y (N, M, D) and, if ``cov``, covariance (N, M, D, D) (Eq. mixture)."""
        phi = self._phi(self._states(x), u, ctx, held)  # (B', N, M, F)
        _, N, M_, F = phi.shape
        K, B = N * M_, self.B
        flat = phi.reshape(-1, K, F)  # (B', K, F)
        delta_b = np.matmul(flat, np.swapaxes(self.bank.M, 1, 2))  # M_b phi_b, (B, K, D)
        delta, spread = self._spread(delta_b, cov)
        if spread is None:
            return delta.reshape(N, M_, _D), None
        c = 1.0 + np.sum(np.matmul(flat, self.bank.V) * flat, axis=-1)  # 1 + phi^T V_b phi
        S = self.bank.expected_sigma().reshape(B, _D * _D)  # E[Sigma_b]
        out = ((self.weights[:, None] * c).T @ S).reshape(K, _D, _D) + spread  # sum_b w_b C_b
        return delta.reshape(N, M_, _D), out.reshape(N, M_, _D, _D)

    def info_gain(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None) -> FloatArray:
        """sum_b w_b IG_b(x, u), IG_b = I(x'; Theta_b | Sigma_b, b), nats, (N, M) or (M,).

        The features are those of the next observation (not held) (Eq. info_gain_bank).
        """
        xs = self._states(x)
        phi = self._phi(xs, u, ctx, held=False)  # (B, N, M, F)
        ig = self.bank.information_gain(phi)  # (B, N, M)
        out = (self.weights @ ig.reshape(self.B, -1)).reshape(ig.shape[1:])
        return np.asarray(out[0] if np.ndim(x) == 1 else out, dtype=np.float64)

    def observe(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None, x_next: ArrayLike
    ) -> bool:
        """Learn from one transition x -(u)-> x_next, each (2,); True if accepted.

        Every model is updated with its own features (Eq. recursive) and its weight with its
        predictive density of y (Eq. evidence). Refused (False, bank and weights kept, reason
        in ``last_rejection``) when an update raises :class:`RejectedUpdate`, or when the
        weight-averaged Mahalanobis^2 of y exceeds ``config.gate`` -- unless ``gate_patience``
        consecutive observations were gated: then the gate stays open until an observation
        passes it again (docs, "Gating"). Skipped (False, counted in ``skipped``) when the
        commanded speed of this or the previous period is below ``config.min_speed``: crawling
        and turning in place are ruled by the motors' deadband, which the linear model is not
        (docs, "The operating region").
        """
        x, u, x_next = self._check_transition(x, u, x_next)
        if not self._driving(u, ctx):
            self._window = None
            return False
        with np.errstate(invalid="ignore"):  # non-finite input: rejected below
            phi = self.features(x, u[None, :], ctx)[:, 0]  # (B, F)
        # A chain of W transitions is one increment: y = x_{k+W} - x_k, phi = sum of the
        # W per-step features (Eq. window). A transition that does not start where the last
        # one ended starts a new chain.
        win = self._window
        if win is None or not np.array_equal(win[1], x):
            win = (x.copy(), x, np.zeros_like(phi), 0)
        start, _, phi_sum, n = win
        phi_sum = phi_sum + phi
        n += 1
        if n < self.config.window:
            self._window = (start, x_next.copy(), phi_sum, n)
            self.pending = n
            self.last_rejection = None
            return True
        self._window = None
        self.pending = 0
        return self._update(start, phi_sum, x_next, n)

    def _update(self, x0: FloatArray, phi: FloatArray, x_end: FloatArray, n: int) -> bool:
        """One Bayesian update of every model with the increment x_end - x0 over ``n`` periods
        and the summed features ``phi`` (B, F)."""
        lam = self.config.forget
        try:
            with np.errstate(invalid="ignore"):  # non-finite input: rejected below
                y = x_end - x0
                y[1] = _wrap(y[1])  # heading difference in (-pi, pi]
            log_p, m2 = self.bank.predictive_stats(phi, y)  # (Eq. evidence)
            if not np.all(np.isfinite(log_p)):
                raise RejectedUpdate("non-finite predictive density")
            self._gate(m2)  # the weight-averaged Mahalanobis^2 (docs, "Gating")
            bank = self.bank.update(phi, y, forget=lam)
        except RejectedUpdate as exc:
            self.rejected += n
            self.last_rejection = str(exc)
            return False
        E = self.config.evidence_window
        score: FloatArray | None = log_p  # what the weights learn from this increment
        if E > 1:  # score the models on the E-increment prediction (Eq. evidence_window)
            ev = self._evidence
            if ev is None or not np.array_equal(ev[3], x0):
                ev = (self.bank, x0.copy(), np.zeros_like(phi), x0, 0)
            bank0, start, phi_e, _, m = ev
            phi_e, m = phi_e + phi, m + 1
            if m < E:
                self._evidence = (bank0, start, phi_e, x_end.copy(), m)
                score = None
            else:
                self._evidence = None
                y_e = x_end - start
                y_e[1] = _wrap(y_e[1])
                score, _ = bank0.predictive_stats(phi_e, y_e)
                lam = lam**E
        if score is not None:
            # log w_b <- lam log w_b + log p_b(y), normalized (Eq. evidence; forget_w)
            self.log_w = normalized_log(lam * self.log_w + score)
        self.bank = bank
        self.accepted += n
        self.last_rejection = None
        self.sigma = self._sigma()
        return True

    def _theta_stack(self) -> tuple[FloatArray, FloatArray]:
        return self.bank.M, self.bank.theta_var()

    @property
    def map_posterior(self) -> MNIWPosterior:
        """The posterior of the most probable actuation model."""
        return self.bank[self.map_index]

    def save(self, path: str | Path) -> None:
        """Write bank, weights, prior, grid, dt and feature names to an .npz, deterministically."""
        bank, prior, cfg = self.bank, self.prior, self.config
        arrays: dict[str, NDArray[Any]] = {
            "M": bank.M, "V": bank.V, "Psi": bank.Psi, "nu": bank.nu,
            "n": np.array(bank.n, dtype=np.int64), "trace_V_max": np.asarray(bank.trace_V_max),
            "log_w": self.log_w, "M0": prior.M, "V0": prior.V, "Psi0": prior.Psi,
            "nu0": np.array(prior.nu), "dt": np.array(self.dt),
            "history": np.array(self.history, dtype=np.int64),
            "delays": np.array(cfg.delays), "lags": np.array(cfg.lags),
            "features": np.array(FEATURES, dtype="<U16"),
            "version": np.array(FILE_VERSION, dtype=np.int64),
        }
        write_npz_deterministic(Path(path), **cast(dict[str, FloatArray], arrays))

    @classmethod
    def load(
        cls, path: str | Path, config: LearnedLaneModelConfig | None = None
    ) -> LearnedLaneModel:
        """Read a file written by ``save``; its prior, grid and history win over ``config``'s.

        ``config`` provides forget and the gate; its dt must equal the file's.

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        ValueError
            If it is not a valid version-2 model file (a version-1 file, of the 8-feature model
            without the actuation bank, is refused with a message saying so), its features
            differ from ``FEATURES``, or its dt differs from ``config.dt``.
        """
        def check(files: dict[str, NDArray[Any]]) -> None:
            if "estimator" in files:
                raise ValueError("it is a joint-filter file: read it with "
                                 "load_environment_model or FilteredLaneModel.load")
            if "version" in files and _scalar(files["version"], "version") == 1:
                raise ValueError(
                    "it is a version-1 file (the 8-feature model without the actuation "
                    f"bank), this model reads version {FILE_VERSION}: learn it anew")

        p = Path(path)
        a = read_model_file(p, _FILE_KEYS, check)
        names = tuple(str(f) for f in a["features"].reshape(-1))
        if names != FEATURES:
            raise ValueError(f"environment model file {p}: feature set mismatch, file has "
                             f"{list(names)}, this model uses {list(FEATURES)}")
        try:
            version = _scalar(a["version"], "version")
            if version != FILE_VERSION:
                raise ValueError(f"version {version:g}, expected {FILE_VERSION}")
            dt = _scalar(a["dt"], "dt")
            cfg = config or LearnedLaneModelConfig(dt=dt)
            if cfg.dt != dt:
                raise ValueError(f"dt = {dt} s in the file but {cfg.dt} s in the config")
            cfg = dataclasses.replace(cfg, history=int(_scalar(a["history"], "history")),
                                      delays=tuple(a["delays"].tolist()),
                                      lags=tuple(a["lags"].tolist()))
            prior = MNIWPosterior.prior(a["M0"], a["V0"], a["Psi0"], _scalar(a["nu0"], "nu0"))
            model = cls(cfg, prior=prior)
            n = _scalar(a["n"], "n")
            bank = MNIWBank(M=a["M"], V=a["V"], Psi=a["Psi"], nu=a["nu"],
                            n=int(n) if n.is_integer() else -1, trace_V_max=a["trace_V_max"])
            log_w = np.asarray(a["log_w"], dtype=np.float64)
            if len(bank) != model.B or log_w.shape != (model.B,):
                raise ValueError(f"the bank has {len(bank)} models and {log_w.shape} weights, "
                                 f"the grid {model.B}")
            if not (np.all(np.isfinite(log_w)) and abs(np.logaddexp.reduce(log_w)) < 1e-9):
                raise ValueError("log_w is not a normalized finite log-probability vector")
            model.bank, model.log_w = bank, log_w
            model.sigma = model._sigma()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"environment model file {p}: {exc}") from exc
        return model


def read_model_file(
    path: Path, keys: tuple[str, ...],
    check: Callable[[dict[str, NDArray[Any]]], None] | None = None,
) -> dict[str, NDArray[Any]]:
    """The arrays ``keys`` of a saved posterior (.npz without pickles), after ``check`` of all
    of them (which raises ValueError to refuse the file).

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ValueError
        If it is not a readable .npz, ``check`` refuses it, or a key is missing.
    """
    if not path.is_file():
        raise FileNotFoundError(f"environment model file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            files = {k: np.array(data[k]) for k in data.files}
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        raise ValueError(f"environment model file {path} is not valid: {exc}") from exc
    try:
        if check is not None:
            check(files)
        missing = [k for k in keys if k not in files]
        if missing:
            raise ValueError(f"lacks {missing} (has {sorted(files)})")
    except ValueError as exc:
        raise ValueError(f"environment model file {path} is not valid: {exc}") from exc
    return {k: files[k] for k in keys}


def make_environment_model(config: LearnedLaneModelConfig | None = None) -> LearnableLaneModel:
    """A fresh learnable p(x'|x,u) of ``config.estimator``: the joint filter ("filter",
    :class:`~fepilot.rover.env_filter.FilteredLaneModel`) or the regression
    (:class:`LearnedLaneModel`)."""
    cfg = config or LearnedLaneModelConfig()
    if cfg.estimator == "regression":
        return LearnedLaneModel(cfg)
    from fepilot.rover.env_filter import FilteredLaneModel

    return FilteredLaneModel(cfg)


def load_environment_model(path: str | Path,
                           config: LearnedLaneModelConfig | None = None) -> LearnableLaneModel:
    """Read a saved posterior of either learner; the file says which (``save`` of each).

    Raises
    ------
    FileNotFoundError, ValueError
        As the learner's ``load``.
    """
    p = Path(path)
    estimator = "regression"
    if p.is_file():
        try:
            with np.load(p, allow_pickle=False) as data:
                if "estimator" in data.files:
                    estimator = str(np.array(data["estimator"]).reshape(-1)[0])
        except (OSError, zipfile.BadZipFile, EOFError, ValueError):
            pass  # the learner's load says what is wrong with it
    if estimator == "filter":
        from fepilot.rover.env_filter import FilteredLaneModel

        return FilteredLaneModel.load(p, config)
    return LearnedLaneModel.load(p, config)
