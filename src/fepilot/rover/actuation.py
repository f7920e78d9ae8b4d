"""Actuation filters: how a first-order-plus-dead-time robot spreads a command over periods.

A command u_k is held over period k = [k dt, (k + 1) dt]. The robot's body speed and turn rate
follow it through a dead time delta and a first-order lag tau (both rates the same filter). Over
period k their mean is the FIR filter u_bar_k = sum_{j=0..H} c_j u_{k-j} (Eq. taps in
docs/learning.md), with c_j the exact mean over [0, dt] of the response to a command held over
the period j periods back. Pure functions, batched over candidate (delta, tau), and the
context that carries the command history into the learnable model (``EnvContext``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_HISTORY", "EnvContext", "actuation_taps", "step_integral"]

#: Length of ``EnvContext``'s default command history.
DEFAULT_HISTORY = 8

#: Taps smaller than this are rounding residue of an exact 0 and are set to 0.
TAP_SNAP = 1e-12


def step_integral(t: ArrayLike, delay: ArrayLike, lag: ArrayLike) -> FloatArray:
    """R(t) = int_0^t r(s) ds of the unit-step response r of the dead-time-plus-lag filter.

    r(t) = 1 - exp(-(t - delay) / lag) for t > delay, else 0 (lag = 0: a pure delay), so with
    s = max(t - delay, 0): R(t) = s + lag expm1(-s / lag) (Eq. step_integral).

    Parameters
    ----------
    t, delay, lag : arrays, broadcastable
        Time since the step, dead time and time constant, s (delay, lag >= 0).

    Returns
    -------
    array, the broadcast shape
        R(t), s.
    """
    t, delay, lag = (np.asarray(a, dtype=np.float64) for a in (t, delay, lag))
    s = np.maximum(t - delay, 0.0)
    safe = np.where(lag > 0, lag, 1.0)
    tail = np.where(lag > 0, safe * np.expm1(-s / safe), 0.0)  # -lag (1 - exp(-s / lag))
    return np.asarray(s + tail, dtype=np.float64)


def actuation_taps(delay: ArrayLike, lag: ArrayLike, dt: float, history: int) -> FloatArray:
    """The taps c_0..c_H of u_bar_k = sum_j c_j u_{k-j}, normalized to sum 1 (Eq. taps).

    c_j = [R((j + 1) dt) - 2 R(j dt) + R((j - 1) dt)] / dt (R = 0 for t <= 0), the mean over
    period k of a unit command held over period k - j; the tail beyond H is folded into c_H,
    which makes the taps sum to 1 exactly (a command held for H + 1 periods has acted fully).

    Parameters
    ----------
    delay, lag : arrays (...), broadcastable
        Dead time and lag time constant, s (>= 0).
    dt : float
        Control period, s (> 0).
    history : int
        H, the number of previous commands the filter sees (>= 0).

    Returns
    -------
    array (..., H + 1)
        Dimensionless, non-negative, sum 1 along the last axis; delay = lag = 0 gives exactly
        (1, 0, ..., 0).
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if int(history) != history or history < 0:
        raise ValueError(f"history must be an integer >= 0, got {history!r}")
    delay, lag = np.broadcast_arrays(np.asarray(delay, dtype=np.float64),
                                     np.asarray(lag, dtype=np.float64))
    if np.any(~np.isfinite(delay) | (delay < 0)) or np.any(~np.isfinite(lag) | (lag < 0)):
        raise ValueError("delay and lag must be finite and >= 0")
    j = np.arange(-1, history + 1, dtype=np.float64)  # t = (j + 1) dt for j = -1..H
    R = step_integral((j + 1.0) * dt, delay[..., None], lag[..., None])  # (..., H + 2)
    R = np.concatenate([np.zeros((*R.shape[:-1], 1)), R], axis=-1)  # R(-dt) = 0 in front
    c = (R[..., 2:] - 2.0 * R[..., 1:-1] + R[..., :-2]) / dt  # second differences (..., H + 1)
    c = np.where(np.abs(c) < TAP_SNAP, 0.0, c)  # rounding of exact zeros (a pure delay's taps)
    tail = 1.0 - np.sum(c[..., :-1], axis=-1)  # the truncated tail, folded into c_H
    c[..., -1] = np.where(np.abs(tail) < TAP_SNAP, 0.0, tail)
    return np.asarray(c, dtype=np.float64)


def _history(u_hist: Any) -> tuple[tuple[float, float], ...]:
    a = np.asarray(u_hist, dtype=np.float64)
    if a.size == 0:
        return ()
    if a.shape == (2,):
        a = a[None, :]  # a single previous command
    if a.ndim != 2 or a.shape[1] != 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"u_hist must be finite (H, 2) commands, got {u_hist!r}")
    return tuple((float(v), float(w)) for v, w in a)


@dataclass(frozen=True)
class EnvContext:
    """What the features need beyond (x, u); one context for all states of a call.

    Attributes
    ----------
    u_hist : (H, 2) array or sequence of (v, omega)
        The previous commands, most recent first: u_{k-1}, u_{k-2}, ... (m/s, rad/s). Any
        length: the model pads with zeros or truncates to its ``history``; a single (2,)
        command is one period of history. Stored as a tuple of (v, omega) tuples.
    kappa : float
        Road curvature at the robot, 1/m (positive to the left); NaN (unknown) is read as 0.
    kappa_ahead : tuple of float
        The road's curvature at the next control steps' stations (a preview: a map, the
        road-shape estimate), 1/m; empty when unknown (docs/horizon.md, "Curvature preview").
    """

    u_hist: Any = field(default_factory=lambda: ((0.0, 0.0),) * DEFAULT_HISTORY)
    kappa: float = 0.0
    kappa_ahead: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        kappa = float(self.kappa)
        if math.isnan(kappa):
            kappa = 0.0  # unknown curvature: the paper's straight-lane model
        if not math.isfinite(kappa):
            raise ValueError(f"kappa must be finite or NaN, got {self.kappa!r}")
        object.__setattr__(self, "u_hist", _history(self.u_hist))
        object.__setattr__(self, "kappa", kappa)
        ahead = tuple(0.0 if math.isnan(float(k)) else float(k) for k in self.kappa_ahead)
        if not all(math.isfinite(k) for k in ahead):
            raise ValueError(f"kappa_ahead must be finite or NaN, got {self.kappa_ahead!r}")
        object.__setattr__(self, "kappa_ahead", ahead)

    @property
    def u_prev(self) -> tuple[float, float]:
        """u_{k-1}, the most recent previous command ((0, 0) for an empty history)."""
        return self.u_hist[0] if self.u_hist else (0.0, 0.0)

    def history(self, H: int) -> FloatArray:
        """The history as an (H, 2) array, zero-padded or truncated."""
        out = np.zeros((H, 2))
        n = min(H, len(self.u_hist))
        if n:
            out[:n] = self.u_hist[:n]
        return out
