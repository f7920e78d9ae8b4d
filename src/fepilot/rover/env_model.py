"""The rover's learnable environment model p(x'|x,u) = N(mu_p(x, u; Theta), Sigma).

mu_p(x, u) = x + Theta phi(x, u, ctx), with the F = 8 features of ``FEATURES`` and Theta
learned online by conjugate Bayesian linear regression (``fepilot.core.bayes``) on the
target y = x' - x (heading difference wrapped to (-pi, pi]). At the prior mean Theta0 the
mean is the paper's exact one-step unicycle. Derivation and physical reading:
docs/learning.md.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.bayes import MNIWPosterior, RejectedUpdate
from fepilot.core.config import check_keys
from fepilot.rover.model import write_npz_deterministic

FloatArray = NDArray[np.float64]

#: The feature order of phi(x, u, ctx) (docs/learning.md, "Features").
FEATURES: tuple[str, ...] = ("S", "S_prev", "w", "w_prev", "s", "s_prev", "k", "k_prev")
#: The rows of Theta: the components of x = (d, phi).
ROWS: tuple[str, ...] = ("d", "phi")
#: Physical gains as sums of two coefficients: name -> (row, feature, feature).
GAINS: dict[str, tuple[str, str, str]] = {
    "speed_gain": ("d", "S", "S_prev"),  # dimensionless
    "turn_gain": ("phi", "w", "w_prev"),  # dimensionless
    "trim_rate": ("phi", "s", "s_prev"),  # rad/m
    "curvature_coupling": ("phi", "k", "k_prev"),  # dimensionless, physically -speed_gain
}
#: Version of the .npz layout written by ``save``.
FILE_VERSION = 1
_D, _F = len(ROWS), len(FEATURES)
_GAIN_INDEX = {name: (ROWS.index(r), FEATURES.index(a), FEATURES.index(b))
               for name, (r, a, b) in GAINS.items()}
_FILE_KEYS = ("M", "V", "Psi", "nu", "n", "M0", "V0", "Psi0", "nu0", "dt", "features",
              "version")


def nominal_theta() -> FloatArray:
    """Theta0 (2, 8): 1 on (d, S) and (phi, w), so mu_p is the exact unicycle."""
    theta = np.zeros((_D, _F))
    theta[0, FEATURES.index("S")] = 1.0
    theta[1, FEATURES.index("w")] = 1.0
    return theta


def _theta_dict(M: FloatArray) -> dict[str, float]:
    return {f"theta_{r}_{f}": float(M[i, j]) for i, r in enumerate(ROWS)
            for j, f in enumerate(FEATURES)}


def nominal_theta_dict() -> dict[str, float]:
    """``theta_dict()`` of the nominal model Theta0 (the paper's fixed unicycle)."""
    return _theta_dict(nominal_theta())


def _scalar(a: NDArray[Any], name: str) -> float:
    """The one number of a stored array (``write_npz_deterministic`` stores scalars as (1,))."""
    if a.size != 1:
        raise ValueError(f"{name} must hold one number, got shape {a.shape}")
    return float(a.reshape(-1)[0])


def _wrap(a: FloatArray) -> FloatArray:
    """Angle to (-pi, pi]."""
    return np.asarray(np.pi - np.mod(np.pi - a, 2.0 * np.pi), dtype=np.float64)


@dataclass(frozen=True)
class EnvContext:
    """What the features need beyond (x, u); one context for all states of a call.

    Attributes
    ----------
    u_prev : (float, float)
        The command (v, omega) sent in the previous period (m/s, rad/s); a length-2 tuple
        or array, stored as a tuple of floats.
    kappa : float
        Road curvature at the robot, 1/m (positive to the left); NaN (unknown) is read as 0.
    """

    u_prev: tuple[float, float] | FloatArray = (0.0, 0.0)
    kappa: float = 0.0

    def __post_init__(self) -> None:
        u_prev = np.asarray(self.u_prev, dtype=np.float64)
        if u_prev.shape != (2,) or not np.all(np.isfinite(u_prev)):
            raise ValueError(f"u_prev must be 2 finite numbers, got {self.u_prev!r}")
        kappa = float(self.kappa)
        if math.isnan(kappa):
            kappa = 0.0  # unknown curvature: the paper's straight-lane model
        if not math.isfinite(kappa):
            raise ValueError(f"kappa must be finite or NaN, got {self.kappa!r}")
        object.__setattr__(self, "u_prev", (float(u_prev[0]), float(u_prev[1])))
        object.__setattr__(self, "kappa", kappa)


@dataclass(frozen=True)
class LearnedLaneModelConfig:
    """Prior and online-learning settings of :class:`LearnedLaneModel`.

    The prior (docs/learning.md, "The prior"): Theta | Sigma ~ MN(Theta0, Sigma, V0) with
    V0 = diag(prior_std^2 / sigma_home(j)^2), sigma_home = sigma_d for S, S_prev and sigma_phi
    for the others, and Sigma ~ IW(Psi0, nu0) with Psi0 = (nu0 - 3) diag(sigma_d^2, sigma_phi^2)
    so that E[Sigma] = diag(sigma_d^2, sigma_phi^2).
    """

    dt: float = 0.2  # control period, s
    prior_std: float = 0.5  # prior std of each coefficient in its home row, dimensionless
    sigma_d: float = 0.02  # prior guess of the one-step noise std of d, m
    sigma_phi: float = 0.08  # prior guess of the one-step noise std of phi, rad
    nu0: float = 5.0  # inverse-Wishart degrees of freedom, > D + 1 = 3 (D + 3: weak)
    forget: float = 1.0  # forgetting factor lambda in (2/3, 1]; 1 is exact Bayes
    gate: float | None = 25.0  # Mahalanobis^2 outlier threshold; None or inf disables
    gate_patience: int = 5  # consecutive gated observations after which the gate opens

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

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearnedLaneModelConfig:
        """Build from a mapping (a TOML table); an unknown key is an error naming it."""
        check_keys(cls, data)
        return cls(**dict(data))

    def prior(self) -> MNIWPosterior:
        """The MNIW prior described in the class docstring."""
        sigma_home = np.where(np.isin(FEATURES, ("S", "S_prev")), self.sigma_d, self.sigma_phi)
        V0 = np.diag(self.prior_std**2 / sigma_home**2)  # Var Theta_ij = E[Sigma_ii] V0_jj
        Psi0 = (self.nu0 - _D - 1) * np.diag([self.sigma_d**2, self.sigma_phi**2])
        return MNIWPosterior.prior(nominal_theta(), V0, Psi0, self.nu0)


class LearnedLaneModel:
    """p(x'|x,u) = N(x + Theta phi(x, u, ctx), Sigma), learned online (docs/learning.md).

    Parameters
    ----------
    config : LearnedLaneModelConfig, optional
    prior : MNIWPosterior, optional
        Overrides ``config.prior()`` (``load`` uses the file's prior); must be (2, 8).

    Attributes
    ----------
    posterior, prior : MNIWPosterior
    dt : float
        Control period, s.
    sigma : float
        sqrt of the mean diagonal of E[Sigma] (the scalar of the isotropic protocol).
    accepted, rejected : int
        Observations accepted / refused (gated or ``RejectedUpdate``) since construction.
    last_rejection : str or None
        Why the last observation was refused (None after an accepted one).
    """

    def __init__(
        self, config: LearnedLaneModelConfig | None = None, prior: MNIWPosterior | None = None
    ) -> None:
        self.config = config or LearnedLaneModelConfig()
        self.prior = self.config.prior() if prior is None else prior
        if self.prior.M.shape != (_D, _F):
            raise ValueError(f"prior must be ({_D}, {_F}), got {self.prior.M.shape}")
        self.dt = float(self.config.dt)
        self.reset()

    def _sigma(self) -> float:
        return float(np.sqrt(np.mean(np.diag(self.posterior.expected_sigma()))))

    def reset(self) -> None:
        """Back to the prior; the counters restart."""
        self.posterior: MNIWPosterior = self.prior
        self.accepted = 0
        self.rejected = 0
        self.last_rejection: str | None = None
        self._gated_run = 0
        self.sigma = self._sigma()

    def features(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None
    ) -> FloatArray:
        """phi(x, u, ctx) in the order of ``FEATURES``.

        Parameters
        ----------
        x : array (N, 2) or (2,)
            Lane poses (d, phi), m and rad.
        u : array (M, 2)
            Actions (v, omega), m/s and rad/s.
        ctx : EnvContext, optional
            Previous command and curvature (default: zeros).

        Returns
        -------
        array (N, M, 8), or (M, 8) for a single state
        """
        ctx = ctx or EnvContext()
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        if x.shape[-1:] != (2,) or x.ndim > 2 or u.ndim != 2 or u.shape[1] != 2:
            raise ValueError(f"x must be (N, 2) or (2,) and u (M, 2), got {x.shape}, {u.shape}")
        single = x.ndim == 1
        heading = (x[None, :] if single else x)[:, 1:2]  # (N, 1)
        dt = self.dt
        v, omega = u[:, 0], u[:, 1]  # (M,)
        v_prev, omega_prev = ctx.u_prev
        half = 0.5 * omega * dt  # h = omega dt / 2
        half_prev = 0.5 * omega_prev * dt
        S = v * dt * np.sinc(half / np.pi) * np.sin(heading + half)  # unicycle's delta d
        S_prev = v_prev * dt * np.sinc(half_prev / np.pi) * np.sin(heading + half_prev)
        cols = (S, S_prev, omega * dt, omega_prev * dt, v * dt, v_prev * dt,
                ctx.kappa * v * dt, ctx.kappa * v_prev * dt)
        shape = (heading.shape[0], u.shape[0])
        out = np.stack([np.broadcast_to(c, shape) for c in cols], axis=-1)  # (N, M, F)
        return out[0] if single else out

    def mean(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None) -> FloatArray:
        """mu_p = x + M phi(x, u, ctx) under the posterior mean, (N, M, 2) or (M, 2)."""
        x = np.asarray(x, dtype=np.float64)
        delta = np.einsum("...f,df->...d", self.features(x, u, ctx), self.posterior.M)
        return np.asarray(x[..., None, :] + delta, dtype=np.float64)

    def predict(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Moment-matched predictive: mean (N, M, 2) and covariance (N, M, 2, 2).

        For a single state (2,), (M, 2) and (M, 2, 2).
        """
        x = np.asarray(x, dtype=np.float64)
        delta, cov = self.posterior.predictive(self.features(x, u, ctx))  # (Eq. predictive)
        return np.asarray(x[..., None, :] + delta, dtype=np.float64), cov

    def info_gain(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None) -> FloatArray:
        """IG(x, u) = I(x'; Theta | Sigma), nats, (N, M) or (M,) (Eq. info_gain)."""
        return self.posterior.information_gain(self.features(x, u, ctx))

    def observe(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None, x_next: ArrayLike
    ) -> bool:
        """Learn from one transition x -(u)-> x_next, each (2,); True if accepted.

        Refused (False, posterior kept, reason in ``last_rejection``) when the update raises
        :class:`RejectedUpdate`, or when the Mahalanobis^2 of y under the predictive exceeds
        ``config.gate`` -- unless ``gate_patience`` consecutive observations were gated: then
        the gate stays open until an observation passes it again (docs, "Gating").
        """
        x, u, x_next = (np.asarray(a, dtype=np.float64) for a in (x, u, x_next))
        if x.shape != (2,) or u.shape != (2,) or x_next.shape != (2,):
            raise ValueError(f"x, u, x_next must be (2,), got {x.shape}, {u.shape}, {x_next.shape}")
        try:
            with np.errstate(invalid="ignore"):  # non-finite input: rejected by update
                phi = self.features(x, u[None, :], ctx)[0]  # (F,)
                y = x_next - x
                y[1] = _wrap(y[1])  # heading difference in (-pi, pi]
            gate = self.config.gate
            finite = bool(np.all(np.isfinite(phi)) and np.all(np.isfinite(y)))
            if finite and gate is not None and math.isfinite(gate):
                m2 = self.posterior.mahalanobis2(phi, y)
                if m2 <= gate:
                    self._gated_run = 0
                elif self._gated_run < self.config.gate_patience:
                    self._gated_run += 1
                    raise RejectedUpdate(
                        f"gated: Mahalanobis^2 {m2:.3g} > gate {gate:g} "
                        f"({self._gated_run} in a row)"
                    )
            posterior = self.posterior.update(phi, y, forget=self.config.forget)
        except RejectedUpdate as exc:
            self.rejected += 1
            self.last_rejection = str(exc)
            return False
        self.posterior = posterior
        self.accepted += 1
        self.last_rejection = None
        self.sigma = self._sigma()
        return True

    @property
    def theta(self) -> FloatArray:
        """The posterior mean of Theta, (2, 8)."""
        return self.posterior.M

    def theta_dict(self) -> dict[str, float]:
        """{"theta_d_S": ..., "theta_phi_w": ...}: every coefficient, by row and feature."""
        return _theta_dict(self.posterior.M)

    def gains(self) -> dict[str, float]:
        """The physical gains of ``GAINS`` (sums of a coefficient and its _prev partner)."""
        M = self.posterior.M
        return {name: float(M[i, a] + M[i, b]) for name, (i, a, b) in _GAIN_INDEX.items()}

    def gain_std(self) -> dict[str, float]:
        """Posterior std of each gain: var(a + b) = (V_aa + V_bb + 2 V_ab) Psi_ii / (nu - 3)."""
        V, E_sigma = self.posterior.V, self.posterior.expected_sigma()
        return {name: float(np.sqrt(E_sigma[i, i] * (V[a, a] + V[b, b] + 2 * V[a, b])))
                for name, (i, a, b) in _GAIN_INDEX.items()}

    def save(self, path: str | Path) -> None:
        """Write posterior, prior, dt and feature names to an .npz, byte-deterministically."""
        post, prior = self.posterior, self.prior
        arrays: dict[str, NDArray[Any]] = {
            "M": post.M, "V": post.V, "Psi": post.Psi, "nu": np.array(post.nu),
            "n": np.array(post.n, dtype=np.int64), "M0": prior.M, "V0": prior.V,
            "Psi0": prior.Psi, "nu0": np.array(prior.nu), "dt": np.array(self.dt),
            "features": np.array(FEATURES, dtype="<U16"),
            "version": np.array(FILE_VERSION, dtype=np.int64),
        }
        write_npz_deterministic(Path(path), **cast(dict[str, FloatArray], arrays))

    @classmethod
    def load(
        cls, path: str | Path, config: LearnedLaneModelConfig | None = None
    ) -> LearnedLaneModel:
        """Read a file written by ``save``; the file's prior and dt win over ``config``'s.

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        ValueError
            If it is not a valid model file, its features differ from ``FEATURES``, or its
            dt differs from ``config.dt``.
        """
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"environment model file not found: {p}")
        try:
            with np.load(p, allow_pickle=False) as data:
                missing = [k for k in _FILE_KEYS if k not in data.files]
                if missing:
                    raise ValueError(f"lacks {missing} (has {sorted(data.files)})")
                a = {k: np.array(data[k]) for k in _FILE_KEYS}
        except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
            raise ValueError(f"environment model file {p} is not valid: {exc}") from exc
        names = tuple(str(f) for f in a["features"].reshape(-1))
        if names != FEATURES:
            raise ValueError(
                f"environment model file {p}: feature set mismatch, file has "
                f"{json.dumps(names)}, this model uses {json.dumps(FEATURES)}"
            )
        try:
            version = _scalar(a["version"], "version")
            if version != FILE_VERSION:
                raise ValueError(f"version {version:g}, expected {FILE_VERSION}")
            dt = _scalar(a["dt"], "dt")
            cfg = config or LearnedLaneModelConfig(dt=dt)
            if cfg.dt != dt:
                raise ValueError(f"dt = {dt} s in the file but {cfg.dt} s in the config")
            prior = MNIWPosterior.prior(a["M0"], a["V0"], a["Psi0"], _scalar(a["nu0"], "nu0"))
            n = _scalar(a["n"], "n")
            posterior = MNIWPosterior(M=a["M"], V=a["V"], Psi=a["Psi"], nu=_scalar(a["nu"], "nu"),
                                      n=int(n) if n.is_integer() else -1,
                                      trace_V_max=prior.trace_V_max)
            model = cls(cfg, prior=prior)
            model.posterior = posterior
            model.sigma = model._sigma()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"environment model file {p}: {exc}") from exc
        return model
