"""The joint filter: the rover's latent lane pose and its gains, learned from a noisy pose.

The lane pose the robot reports is the true pose plus measurement noise, and in closed loop
the command reacts to that noise; a regression of the measured increments then mistakes the
noise for motion. This learner keeps the true pose latent: for each actuation model b of the
bank (``LearnableLaneModel``), an extended Kalman filter over xi = (d, phi, theta), theta =
(speed gain, turn gain, trim rate, curvature coupling), with the lane-frame unicycle of
``lane_step`` as its dynamics, the measured pose as its observation, the innovations'
densities as the models' evidence, and the process and measurement noise from the
one-step residuals' variance split into process and measurement noise by a few hypotheses,
each weighed by its evidence too. Derivation: docs/learning.md, "The joint filter".
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fepilot.core.bayes import RejectedUpdate
from fepilot.core.kalman import FilterBank, noise_split
from fepilot.rover.actuation import EnvContext
from fepilot.rover.env_model import (
    FEATURES,
    ROWS,
    LearnableLaneModel,
    LearnedLaneModelConfig,
    _scalar,
    _wrap,
    normalized_log,
    read_model_file,
)
from fepilot.rover.model import write_npz_deterministic

FloatArray = NDArray[np.float64]

__all__ = ["FILTER_FILE_VERSION", "PARAMETERS", "FilteredLaneModel", "lane_step"]

#: theta: the gains the filter learns, in this order (docs/learning.md, "Features").
PARAMETERS: tuple[str, ...] = ("speed_gain", "turn_gain", "trim_rate", "curvature_coupling")
#: theta0: the paper's unicycle on a straight lane.
NOMINAL: tuple[float, ...] = (1.0, 1.0, 0.0, 0.0)
#: Where each parameter sits in the (2, 4) Theta of ``ROWS`` x ``FEATURES``.
_SLOTS = ((0, FEATURES.index("S")), (1, FEATURES.index("w")), (1, FEATURES.index("s")),
          (1, FEATURES.index("k")))
#: Version of the .npz layout written by ``FilteredLaneModel.save``.
FILTER_FILE_VERSION = 3
#: The policy's mixture leaves out models this much less probable than the MAP (relative
#: error of the mixture below B times this).
MIXTURE_FLOOR = 1e-9
#: 1 - kappa d is kept above this (a pose beyond the curve's centre is not a lane pose).
_MIN_FRAME = 0.1
_N = 2 + len(PARAMETERS)  # the filter's state (d, phi, theta)
_FILE_KEYS = ("estimator", "mean", "cov", "mean0", "cov0", "log_w", "gamma_sum", "gamma_n",
              "noise_splits", "accepted", "dt", "history", "delays", "lags", "parameters",
              "version")


def _sinc_and_slope(h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """sin(h)/h and its derivative (h cos h - sin h)/h^2, with their series near 0."""
    small = np.abs(h) < 1e-4
    hs = np.where(small, 1.0, h)
    sc = np.where(small, 1.0 - h * h / 6.0, np.sin(hs) / hs)
    slope = np.where(small, -h / 3.0, (hs * np.cos(hs) - np.sin(hs)) / (hs * hs))
    return sc, slope


def lane_step(x: ArrayLike, u_bar: ArrayLike, kappa: float, theta: ArrayLike,
              dt: float) -> tuple[FloatArray, FloatArray]:
    """The next lane pose under gains theta, and its Jacobian in (d, phi, theta) (Eq. lane_step).

    Delta phi = (g_w w + t v + c v kappa cos(phi) / (1 - kappa d)) dt and Delta d = g_v v dt
    sinc(Delta phi / 2) sin(phi + Delta phi / 2), with (v, w) the period's mean command and
    theta = (g_v, g_w, t, c). At theta0 = (1, 1, 0, 0) on a straight lane it is the exact
    unicycle of ``unicycle_lane_step``. Arrays broadcast against each other.

    Parameters
    ----------
    x : array (..., 2)
        Lane poses (d, phi), m and rad.
    u_bar : array (..., 2)
        Mean commands (v, omega) of the period, m/s and rad/s.
    kappa : float
        Road curvature, 1/m (positive to the left).
    theta : array (..., 4)
        The gains, in the order of ``PARAMETERS``.
    dt : float
        Control period, s.

    Returns
    -------
    x_next : array (..., 2)
    J : array (..., 2, 6)
        d x_next / d (d, phi, g_v, g_w, t, c).
    """
    x, u_bar, theta = (np.asarray(a, dtype=np.float64) for a in (x, u_bar, theta))
    d, phi = x[..., 0], x[..., 1]
    v, w = u_bar[..., 0], u_bar[..., 1]
    g_v, g_w, trim, c = (theta[..., i] for i in range(4))
    frame = 1.0 - kappa * d
    clamped = frame < _MIN_FRAME
    a = kappa / np.maximum(frame, _MIN_FRAME)  # the lane's turn per metre along the robot's path
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    dphi = (g_w * w + trim * v + c * a * v * cos_phi) * dt
    h = 0.5 * dphi  # the heading relative to the lane at mid-period is phi + h
    sc, slope = _sinc_and_slope(h)
    s_mid, c_mid = np.sin(phi + h), np.cos(phi + h)
    reach = g_v * v * dt
    dd = reach * sc * s_mid
    J = np.zeros((*dphi.shape, 2, 6))
    # d Delta phi / d (d, phi, g_v, g_w, t, c); g_v does not enter Delta phi
    j_phi = J[..., 1, :]
    j_phi[..., 0] = c * v * cos_phi * dt * np.where(clamped, 0.0, kappa * a / np.maximum(
        frame, _MIN_FRAME))
    j_phi[..., 1] = -c * a * v * sin_phi * dt
    j_phi[..., 3] = w * dt
    j_phi[..., 4] = v * dt
    j_phi[..., 5] = a * v * cos_phi * dt
    # d Delta d: its direct dependence on phi and g_v, and through h = Delta phi / 2
    half_dd_dh = 0.5 * reach * (slope * s_mid + sc * c_mid)
    J[..., 0, :] = half_dd_dh[..., None] * j_phi
    J[..., 0, 1] += reach * sc * c_mid
    J[..., 0, 2] += v * dt * sc * s_mid
    J[..., 0, 0] += 1.0
    J[..., 1, 1] += 1.0
    x_next = np.stack([d + dd, phi + dphi], axis=-1)
    return x_next, J


class FilteredLaneModel(LearnableLaneModel):
    """p(x'|x,u) from the joint filter of the latent pose and the gains (docs/learning.md).

    The bank is every pair (noise hypothesis h, actuation model b), h-major: G = H B filters,
    one set of weights over all of them. What the policy and the logs see (``weights``,
    ``theta``, ``predict``, ``actuation``) is the most probable noise hypothesis's slice of B
    actuation models, weighted within it.

    Parameters
    ----------
    config : LearnedLaneModelConfig, optional
        ``prior_std`` is the prior std of every gain around theta0; ``sigma_d``, ``sigma_phi``
        the prior guess of the one-step residual std (worth ``noise_weight`` observations,
        remembered with ``noise_forget``), ``noise_splits`` the hypotheses rho; ``window`` and
        ``evidence_window`` must be 1 (the filter models the measurement noise itself).

    Attributes
    ----------
    bank : FilterBank
        The G beliefs over (d, phi, theta), (G, 6) and (G, 6, 6).
    log_w_all : array (G,)
        Normalized log posterior probabilities of the (h, b) pairs.
    splits : array (H, 2)
        The noise hypotheses (rho_d, rho_phi): the measurement noise's share of the one-step
        variance of d and of phi, every pair of ``config.noise_splits``.
    sigma : float
        sqrt of the mean of the process noise Q (the scalar of the isotropic protocol).
    accepted, rejected, skipped : int
        Observations learned from / refused (gated, non-finite, numerically broken) / outside
        the operating region (``config.min_speed``).
    last_rejection : str or None
    """

    estimator = "filter"

    def __init__(self, config: LearnedLaneModelConfig | None = None) -> None:
        super().__init__(config)
        cfg = self.config
        if cfg.window != 1 or cfg.evidence_window != 1:
            raise ValueError("window and evidence_window belong to the regression estimator; "
                             "the joint filter needs 1 for both")
        rho = np.array(cfg.noise_splits)
        # the hypotheses: every pair (rho_d, rho_phi) of the grid, rho_d-major, (H, 2)
        self.splits = np.stack(np.meshgrid(rho, rho, indexing="ij"), axis=-1).reshape(-1, 2)
        self._gamma0 = np.array([cfg.sigma_d, cfg.sigma_phi]) ** 2  # prior one-step variance
        self.mean0 = np.array([0.0, 0.0, *NOMINAL])
        _, R0 = noise_split(self._gamma0, 0.5)
        self.cov0 = np.diag([*R0, *[cfg.prior_std**2] * len(PARAMETERS)])
        self.reset()

    @property
    def H(self) -> int:
        """Number of noise hypotheses."""
        return int(self.splits.shape[0])

    def reset(self) -> None:
        """Back to the prior (every filter, uniform weights, the noise prior); counters restart."""
        G = self.H * self.B
        self.bank = FilterBank.repeat(self.mean0, self.cov0, G, 2)
        self.log_w_all = np.full(G, -math.log(G))
        w = self.config.noise_weight
        self.gamma_sum, self.gamma_n = w * self._gamma0, float(w)
        self.accepted = self.rejected = self.skipped = 0
        self.last_rejection = None
        self._gated_run = 0
        self._chain_end: FloatArray | None = None
        self.sigma = self._sigma()

    # -- the slice the policy sees ---------------------------------------------------------
    @property
    def log_w_all(self) -> FloatArray:
        """Normalized log posterior probabilities of the G filters, (G,); -inf for a filter
        dropped by Occam's window."""
        return self._log_w_all

    @log_w_all.setter
    def log_w_all(self, value: FloatArray) -> None:
        self._log_w_all = value
        lw = value.reshape(self.H, self.B)
        self._noise_index = int(np.argmax(np.logaddexp.reduce(lw, axis=1)))
        self._log_w = normalized_log(lw[self._noise_index])

    @property
    def noise_index(self) -> int:
        """The most probable noise hypothesis h (its marginal over the actuation models)."""
        return self._noise_index

    @property
    def log_w(self) -> FloatArray:
        """Log weights of the B actuation models within the MAP noise hypothesis (normalized)."""
        return self._log_w

    def _rows(self) -> slice:
        h = self.noise_index
        return slice(h * self.B, (h + 1) * self.B)

    @property
    def gamma0(self) -> FloatArray:
        """The one-step residual variance of (d, phi) now, (2,): m^2, rad^2."""
        return np.asarray(self.gamma_sum / self.gamma_n, dtype=np.float64)

    def noise_cov(self, h: int | None = None) -> tuple[FloatArray, FloatArray]:
        """(Q, R) of hypothesis h (default the MAP): process and measurement noise variances
        of (d, phi), each (2,) (Eq. noise_split)."""
        rho = self.splits[self.noise_index if h is None else h]
        return noise_split(self.gamma0, rho)

    def _sigma(self) -> float:
        return float(np.sqrt(np.mean(self.noise_cov()[0])))

    @property
    def theta_mean(self) -> FloatArray:
        """Each actuation model's posterior mean of the gains (MAP noise hypothesis), (B, 4)."""
        return np.asarray(self.bank.mean[self._rows(), 2:], dtype=np.float64)

    def _theta_stack(self) -> tuple[FloatArray, FloatArray]:
        rows = self._rows()
        M = np.zeros((self.B, len(ROWS), len(FEATURES)))
        var = np.zeros_like(M)
        P = np.diagonal(self.bank.cov[rows], axis1=1, axis2=2)[:, 2:]  # (B, 4)
        for k, (i, j) in enumerate(_SLOTS):
            M[:, i, j] = self.bank.mean[rows, 2 + k]
            var[:, i, j] = P[:, k]
        return M, var

    def _step(self, x: FloatArray, u: ArrayLike, ctx: EnvContext | None, held: bool,
              models: NDArray[np.intp] | slice = slice(None)) -> tuple[FloatArray, FloatArray]:
        """x' - x (B', K, 2) and d x' / d theta (B', K, 2, 4) for states x (N, 2) and actions u
        (M, 2), K = N M, under the mean gains of the actuation models ``models`` (B' of them)."""
        ctx = ctx or EnvContext()
        u_bar = self.mean_command(u, ctx, held)[models]  # (B', M, 2)
        nxt, J = lane_step(x[None, :, None, :], u_bar[:, None], ctx.kappa,
                           self.theta_mean[models][:, None, None, :], self.dt)  # (B', N, M, ...)
        B, K = u_bar.shape[0], x.shape[0] * u_bar.shape[1]
        return (nxt - x[None, :, None, :]).reshape(B, K, 2), J[..., 2:].reshape(B, K, 2, 4)

    def _theta_spread(self, J: FloatArray, w: FloatArray | None = None,
                      models: NDArray[np.intp] | slice = slice(None)) -> FloatArray:
        """J_b P_thth,b J_b^T for the actuation models ``models`` and every action, (B', K, 2,
        2); with weights w (B',), their weighted sum over the models, (K, 2, 2)."""
        B, K = J.shape[:2]
        P = self.bank.cov[self._rows(), 2:, 2:][models]  # (B', 4, 4)
        JP = (J.reshape(B, K * 2, 4) @ P).reshape(B, K, 2, 4)  # one (2K x 4) product per model
        out = np.empty((K, 2, 2) if w is not None else (B, K, 2, 2))
        for i in range(2):  # the three distinct entries of a symmetric 2 x 2
            for j in range(i, 2):
                c = np.sum(JP[:, :, i] * J[:, :, j], axis=-1)  # (B', K)
                out[..., i, j] = c if w is None else w @ c
                out[..., j, i] = out[..., i, j]
        return out

    def _mixture(self, x: FloatArray, u: ArrayLike, ctx: EnvContext | None,
                 held: bool, cov: bool) -> tuple[FloatArray, FloatArray | None]:
        """Mixture mean of x' - x (N, M, 2) and covariance (N, M, 2, 2) for a known pose x:
        C_b = J_b P_thth,b J_b^T + Q (Eq. filter_predictive), mixed by Eq. mixture over the
        models of weight >= ``MIXTURE_FLOOR`` times the largest (the rest renormalized away)."""
        xs = self._states(x)
        N, M_ = xs.shape[0], np.shape(u)[0]
        w = self.weights
        models = np.flatnonzero(w >= MIXTURE_FLOOR * np.max(w))
        w = w[models] / np.sum(w[models])
        delta_b, J = self._step(xs, u, ctx, held, models)
        delta, spread = self._spread(delta_b, cov, w)
        if spread is None:
            return delta.reshape(N, M_, 2), None
        within = self._theta_spread(J, w, models)  # sum_b w_b J_b P_b J_b^T
        out = np.asarray(within + spread + np.diag(self.noise_cov()[0]), dtype=np.float64)
        return delta.reshape(N, M_, 2), out.reshape(N, M_, 2, 2)

    def info_gain(self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None = None) -> FloatArray:
        """sum_b w_b IG_b, IG_b = 1/2 log det(I + (Q + R)^-1 J_b P_thth,b J_b^T), nats, (N, M)
        or (M,): the information about theta of the next measured pose (Eq. filter_info)."""
        xs = self._states(x)
        N, M_ = xs.shape[0], np.shape(u)[0]
        _, J = self._step(xs, u, ctx, held=False)
        Q, R = self.noise_cov()
        A = self._theta_spread(J) / (Q + R)[None, None, :, None]  # (Q + R)^-1 A, diagonal
        det = (1.0 + A[..., 0, 0]) * (1.0 + A[..., 1, 1]) - A[..., 0, 1] * A[..., 1, 0]
        ig = (self.weights @ (0.5 * np.log(det))).reshape(N, M_)
        return np.asarray(ig[0] if np.ndim(x) == 1 else ig, dtype=np.float64)

    # -- learning --------------------------------------------------------------------------
    def _break(self) -> None:
        self._chain_end = None

    def _refuse(self, why: str) -> bool:
        self.rejected += 1
        self.last_rejection = why
        self._break()
        return False

    def observe(
        self, x: ArrayLike, u: ArrayLike, ctx: EnvContext | None, x_next: ArrayLike
    ) -> bool:
        """Learn from one transition x -(u)-> x_next, each (2,); True if accepted.

        A transition that starts where the last accepted one ended continues the chain: the
        filters' latent poses carry over. Otherwise every latent pose restarts at x with its
        hypothesis's measurement noise. Then each filter predicts (Eq. ekf_predict) and is
        corrected by x_next (Eq. ekf_update); its weight learns the innovation's density (Eq.
        ekf_evidence). Refused (False, beliefs and weights kept, the chain broken, the reason
        in ``last_rejection``) for non-finite input, a gated observation (docs, "Gating") or
        a numerically broken update; skipped outside the operating region.
        """
        x, u, x_next = self._check_transition(x, u, x_next)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))
                and np.all(np.isfinite(x_next))):
            return self._refuse("non-finite transition")
        if not self._driving(u, ctx):
            self._break()
            return False
        ctx = ctx or EnvContext()
        H, B = self.H, self.B
        Q, R = noise_split(self.gamma0[None, :], self.splits)  # (H, 2) each
        Qg, Rg = np.repeat(Q, B, axis=0), np.repeat(R, B, axis=0)  # (G, 2), h-major
        Rm = Rg[:, :, None] * np.eye(2)  # (G, 2, 2)
        live = np.flatnonzero(np.isfinite(self.log_w_all))  # inside Occam's window
        Rm, Qg = Rm[live], Qg[live]
        follows = self._chain_end is not None and np.array_equal(self._chain_end, x)
        bank = self.bank.subset(live)
        bank = bank if follows else bank.reset_observed(x, Rm)
        lam = self.config.forget
        bank = bank.forget_parameters(lam, float(np.trace(self.cov0[2:, 2:])))
        u_bar = np.tile(self.mean_command(u[None, :], ctx)[:, 0], (H, 1))  # (G, 2)
        nxt, J = lane_step(bank.mean[:, :2], u_bar[live], ctx.kappa, bank.mean[:, 2:], self.dt)
        try:
            pred = bank.predict(nxt, J, Qg[:, :, None] * np.eye(2))  # (Eq. ekf_predict)
            e = x_next - nxt
            e[:, 1] = _wrap(e[:, 1])
            new, log_p, m2 = pred.correct(e, Rm)  # (Eq. ekf_update, Eq. ekf_evidence)
            if not np.all(np.isfinite(log_p)):
                raise RejectedUpdate("non-finite predictive density")
            m2_all = np.zeros(H * B)  # (the dropped filters have weight 0)
            m2_all[live] = m2
            self._gate(m2_all.reshape(H, B)[self.noise_index])
        except RejectedUpdate as exc:
            return self._refuse(str(exc))
        # the one-step residual of the measured pose under the MAP filter's gains (Eq.
        # noise_split): its variance is the noise the hypotheses split
        g = self._rows().start + self.map_index
        guess, _ = lane_step(x, u_bar[g], ctx.kappa, self.bank.mean[g, 2:], self.dt)
        r = x_next - guess
        r[1] = float(_wrap(np.array(r[1])))
        nf = self.config.noise_forget
        self.gamma_sum, self.gamma_n = nf * self.gamma_sum + r * r, nf * self.gamma_n + 1.0
        # log w_g <- lam log w_g + log p_g(z'), over the live filters (Eq. evidence, forget_w)
        lw = np.full(H * B, -np.inf)
        lw[live] = lam * self.log_w_all[live] + log_p
        lw = normalized_log(lw)
        if lam == 1.0 and self.config.prune_below > 0:  # Occam's window (docs)
            lw[lw < np.max(lw) + math.log(self.config.prune_below)] = -np.inf
        self.log_w_all = lw
        self.bank = self.bank.replaced(live, new)
        self._chain_end = x_next.copy()
        self.accepted += 1
        self.last_rejection = None
        self.sigma = self._sigma()
        return True

    def save(self, path: str | Path) -> None:
        """Write beliefs, weights, noise, prior, grid and dt to an .npz (version 3)."""
        cfg = self.config
        arrays: dict[str, NDArray[Any]] = {
            "estimator": np.array("filter", dtype="<U16"), "mean": self.bank.mean,
            "cov": self.bank.cov, "mean0": self.mean0, "cov0": self.cov0,
            "log_w": self.log_w_all, "gamma_sum": self.gamma_sum,
            "gamma_n": np.array(self.gamma_n), "noise_splits": np.array(cfg.noise_splits),
            "accepted": np.array(self.accepted, dtype=np.int64),
            "dt": np.array(self.dt), "history": np.array(self.history, dtype=np.int64),
            "delays": np.array(cfg.delays), "lags": np.array(cfg.lags),
            "parameters": np.array(PARAMETERS, dtype="<U32"),
            "version": np.array(FILTER_FILE_VERSION, dtype=np.int64),
        }
        write_npz_deterministic(Path(path), **cast(dict[str, FloatArray], arrays))

    @classmethod
    def load(cls, path: str | Path,
             config: LearnedLaneModelConfig | None = None) -> FilteredLaneModel:
        """Read a file written by ``save``; its grid, noise hypotheses, history and prior win
        over ``config``'s (which provides forget, the gate and the noise memory).

        Raises
        ------
        FileNotFoundError
            If there is no such file.
        ValueError
            If it is not a valid joint-filter file or its dt differs from ``config.dt``.
        """
        p = Path(path)
        a = read_model_file(p, _FILE_KEYS)
        try:
            kind = str(a["estimator"].reshape(-1)[0])
            if kind != "filter" or _scalar(a["version"], "version") != FILTER_FILE_VERSION:
                raise ValueError("not a version-3 joint-filter file")
            names = tuple(str(n) for n in a["parameters"].reshape(-1))
            if names != PARAMETERS:
                raise ValueError(f"parameters {list(names)}, this model learns "
                                 f"{list(PARAMETERS)}")
            dt = _scalar(a["dt"], "dt")
            cfg = config or LearnedLaneModelConfig(dt=dt)
            if cfg.dt != dt:
                raise ValueError(f"dt = {dt} s in the file but {cfg.dt} s in the config")
            cfg = dataclasses.replace(cfg, estimator="filter", window=1, evidence_window=1,
                                      history=int(_scalar(a["history"], "history")),
                                      delays=tuple(a["delays"].tolist()),
                                      lags=tuple(a["lags"].tolist()),
                                      noise_splits=tuple(a["noise_splits"].tolist()))
            model = cls(cfg)
            G = model.H * model.B
            bank = FilterBank(a["mean"], a["cov"], 2)
            log_w = np.asarray(a["log_w"], dtype=np.float64)
            if bank.mean.shape != (G, _N) or log_w.shape != (G,):
                raise ValueError(f"beliefs {bank.mean.shape} and weights {log_w.shape} do not "
                                 f"fit the {G} filters of the grid")
            # -inf: a filter dropped by Occam's window
            if not (np.all((log_w < np.inf) & ~np.isnan(log_w)) and np.any(np.isfinite(log_w))
                    and abs(np.logaddexp.reduce(log_w)) < 1e-9):
                raise ValueError("log_w is not a normalized log-probability vector")
            if not (np.all(np.isfinite(bank.mean)) and np.all(np.isfinite(bank.cov))):
                raise ValueError("non-finite beliefs")
            np.linalg.cholesky(bank.cov)
            gamma_sum = np.asarray(a["gamma_sum"], dtype=np.float64).reshape(-1)
            gamma_n = _scalar(a["gamma_n"], "gamma_n")
            if gamma_sum.shape != (2,) or not (np.all(gamma_sum > 0) and gamma_n > 0):
                raise ValueError("the noise estimate is malformed")
            model.mean0 = np.asarray(a["mean0"], dtype=np.float64).reshape(_N)
            model.cov0 = np.asarray(a["cov0"], dtype=np.float64).reshape(_N, _N)
            model.bank, model.log_w_all = bank, log_w
            model.gamma_sum, model.gamma_n = gamma_sum, gamma_n
            model.accepted = int(_scalar(a["accepted"], "accepted"))
            model.sigma = model._sigma()
        except np.linalg.LinAlgError:
            raise ValueError(f"environment model file {p}: covariances not positive "
                             "definite") from None
        except (TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"environment model file {p}: {exc}") from exc
        return model
