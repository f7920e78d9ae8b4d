"""Langevin sampling of a density exp(-Phi(u)) on a box (the paper's Remark on Langevin dynamics).

The Remark samples pi*(u|x) ∝ exp(-Phi(x, u)), Phi = l~ - log q, by simulating
du = -grad_u Phi dt + sqrt(2) dW. Discretized with a step h this is the unadjusted Langevin
algorithm (ULA), u' = u - h grad Phi(u) + sqrt(2 h) xi, whose stationary law is biased by O(h);
a Metropolis-Hastings test on the same proposal (MALA) removes the bias. Both are model-agnostic
here: they see only callables Phi and grad Phi, and run many chains (and, when the callables
take a batch, many states) at once.

The action set is a box [lower, upper]; a proposal that leaves it is folded back by reflection
at the faces. For MALA the acceptance ratio uses the exact density of that folded proposal, a
sum of Gaussian images (the method of images), so the chain is reversible with respect to
exp(-Phi) restricted to the box: the Metropolis-Hastings ratio with the true proposal density
gives detailed balance whatever the proposal is.

Shapes: ``...`` is a batch of independent targets (e.g. S states), C the chains, m the dimension
of u, K the samples kept per chain. Phi maps (..., C, m) -> (..., C); grad Phi maps
(..., C, m) -> (..., C, m).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from fepilot.core.config import check_keys

FloatArray = NDArray[np.float64]
Potential = Callable[[FloatArray], FloatArray]
PotentialAndGradient = Callable[[FloatArray], tuple[FloatArray, FloatArray]]

METHODS: tuple[str, ...] = ("mala", "ula")
INITS: tuple[str, ...] = ("cells", "uniform", "center")
#: Gaussian images are summed out to this many proposal standard deviations (R).
IMAGE_REACH = 8.0


@dataclass(frozen=True)
class LangevinConfig:
    """Settings of the Langevin sampler.

    Attributes
    ----------
    method : {"mala", "ula"}
        Metropolis-adjusted (unbiased) or unadjusted (bias O(step)) Langevin.
    step : float
        Time step h of the discretized dynamics (> 0). With ``precondition`` it is in units of
        the squared box width per coordinate, i.e. the step of coordinate i is h (upper_i -
        lower_i)^2; otherwise it is the paper's du = -grad Phi dt + sqrt(2) dW with dt = h.
    steps : int
        Steps simulated after burn-in (>= 1).
    burn_in : int
        Steps discarded first (>= 0).
    thin : int
        Keep every ``thin``-th state after burn-in (>= 1); K = steps // thin per chain.
    chains : int
        Chains run when no start is given (>= 1).
    precondition : bool
        Scale the dynamics by the box widths (a constant diagonal mass matrix; the stationary
        density is unchanged). Needed when the coordinates have very different ranges.
    init : {"cells", "uniform", "center"}
        Start used when none is given: draws from a piecewise-constant approximation of
        exp(-Phi) on ``init_cells`` cells per coordinate (stratified, usually already close to
        the target), uniform draws in the box, or the box centre.
    init_cells : int
        Cells per coordinate for ``init="cells"`` (>= 1).
    """

    method: str = "mala"
    step: float = 0.05
    steps: int = 5
    burn_in: int = 0
    thin: int = 5
    chains: int = 1000
    precondition: bool = True
    init: str = "cells"
    init_cells: int = 16

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"LangevinConfig.method must be one of {METHODS}, got {self.method!r}")
        if self.init not in INITS:
            raise ValueError(f"LangevinConfig.init must be one of {INITS}, got {self.init!r}")
        if isinstance(self.step, bool) or not isinstance(self.step, (int, float)):
            raise ValueError(f"LangevinConfig.step must be a number, got {self.step!r}")
        if not (0.0 < float(self.step) < math.inf):
            raise ValueError(f"LangevinConfig.step must be positive and finite, got {self.step!r}")
        object.__setattr__(self, "step", float(self.step))
        for name, low in (("steps", 1), ("burn_in", 0), ("thin", 1), ("chains", 1),
                          ("init_cells", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(
                    f"LangevinConfig.{name} must be an integer >= {low}, got {value!r}")
        if self.thin > self.steps:
            raise ValueError(
                f"LangevinConfig.thin ({self.thin}) must not exceed steps ({self.steps})")
        if not isinstance(self.precondition, bool):
            raise ValueError(
                f"LangevinConfig.precondition must be a bool, got {self.precondition!r}")

    @property
    def kept(self) -> int:
        """Samples kept per chain, K = steps // thin."""
        return self.steps // self.thin

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> LangevinConfig:
        """Build from a mapping; an unknown key raises ``ValueError`` naming it."""
        check_keys(cls, values)
        return cls(**dict(values))


@dataclass(frozen=True)
class LangevinResult:
    """Samples of exp(-Phi) on the box and the sampler's diagnostics.

    Attributes
    ----------
    samples : array (..., K, C, m)
        Kept states, in time order.
    phi : array (..., K, C)
        Phi at the kept states.
    final : array (..., C, m)
        The last state of every chain.
    acceptance : array (..., C)
        Fraction of accepted proposals per chain after burn-in (ULA accepts every finite move).
    config : LangevinConfig
    """

    samples: FloatArray
    phi: FloatArray
    final: FloatArray
    acceptance: FloatArray
    config: LangevinConfig

    @property
    def acceptance_rate(self) -> float:
        """Mean acceptance over all chains and targets."""
        return float(np.mean(self.acceptance))

    def flat(self) -> FloatArray:
        """All samples as (..., K * C, m), the first C being the first kept state of each chain."""
        s = self.samples
        return s.reshape(*s.shape[:-3], s.shape[-3] * s.shape[-2], s.shape[-1])

    def flat_phi(self) -> FloatArray:
        """Phi of :meth:`flat`'s samples, (..., K * C)."""
        p = self.phi
        return p.reshape(*p.shape[:-2], p.shape[-2] * p.shape[-1])

    def mode(self) -> FloatArray:
        """The kept sample of lowest Phi (highest density), (..., m)."""
        flat, phi = self.flat(), self.flat_phi()
        idx = np.argmin(phi, axis=-1)
        return np.take_along_axis(flat, idx[..., None, None], axis=-2)[..., 0, :]


def _box(lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
    lo = np.atleast_1d(np.asarray(lower, dtype=np.float64))
    hi = np.atleast_1d(np.asarray(upper, dtype=np.float64))
    if lo.ndim != 1 or lo.shape != hi.shape:
        raise ValueError(f"lower and upper must be (m,) arrays, got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(f"the box must be finite with upper > lower, got {lo} and {hi}")
    return lo, hi


def reflect(z: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """Fold points of R^m into the box by repeated reflection at its faces (elementwise)."""
    width = upper - lower
    t = np.mod(z - lower, 2.0 * width)  # the fold has period 2 L
    return np.asarray(lower + np.where(t > width, 2.0 * width - t, t), dtype=np.float64)


def reflected_gaussian_logpdf(
    y: FloatArray, mean: FloatArray, std: FloatArray, lower: FloatArray, upper: FloatArray
) -> FloatArray:
    """log density at y in the box of reflect(mean + std * xi), xi ~ N(0, I), summed over m.

    By the method of images the folded density of one coordinate is
    sum_k [N(y + 2kL; mean, std^2) + N(2 lower - y + 2kL; mean, std^2)], L = upper - lower.
    Only the images that can lie within ``IMAGE_REACH`` standard deviations of the mean are
    summed: writing k = round((mean - lower) / 2L) + j, those are |j| <= 1 + R / 2L with
    R = IMAGE_REACH std; every image left out weighs less than exp(-R^2 / 2) = 1.3e-14 of a
    proposal density at its mode.

    Parameters
    ----------
    y, mean : array (..., m)
        Points in the box and unfolded proposal means.
    std : array (m,)
        Proposal standard deviations.
    lower, upper : array (m,)

    Returns
    -------
    array (...)
    """
    width = upper - lower
    reach = int(np.max(np.floor(1.0 + IMAGE_REACH * std / (2.0 * width))))
    period = 2.0 * width
    inv = 1.0 / std
    base = np.round((mean - lower) / period) * period - mean  # (..., m): the mean's period
    a = (y + base) * inv  # the two families of preimages of y, at j = 0, in units of std
    b = ((2.0 * lower - y) + base) * inv
    step = period * inv
    # Exponents -0.5 ((z - mean) / std)^2 of every image z; a few arrays, each (..., m).
    q = [-0.5 * (f + j * step) ** 2 if j else -0.5 * f * f
         for j in range(-reach, reach + 1) for f in (a, b)]
    top = q[0]
    for qi in q[1:]:
        top = np.maximum(top, qi)
    total = np.zeros_like(top)
    for qi in q:
        total += np.exp(qi - top)
    # Gaussian images, one coordinate at a time (independent noise, separable fold).
    log_1d = top + np.log(total)
    norm = float(np.sum(np.log(std * math.sqrt(2.0 * math.pi))))
    return np.asarray(np.sum(log_1d, axis=-1) - norm, dtype=np.float64)


def initial_states(
    phi: Potential,
    lower: ArrayLike,
    upper: ArrayLike,
    chains: int,
    rng: np.random.Generator,
    batch_shape: tuple[int, ...] = (),
    init: str = "cells",
    cells: int = 16,
) -> FloatArray:
    """Starting points (*batch_shape, chains, m) for the chains.

    ``"cells"`` evaluates Phi at the centres of ``cells`` per coordinate, draws cells with
    probability ∝ exp(-Phi(centre)) and a uniform point inside each drawn cell: a draw from a
    piecewise-constant approximation of the target, vectorized over the batch.
    """
    lo, hi = _box(lower, upper)
    m = lo.shape[0]
    shape = (*batch_shape, chains, m)
    if init == "uniform":
        return np.asarray(lo + (hi - lo) * rng.random(shape), dtype=np.float64)
    if init == "center":
        return np.broadcast_to(0.5 * (lo + hi), shape).copy()
    if init != "cells":
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    width = (hi - lo) / cells
    axes = [lo[i] + width[i] * (np.arange(cells) + 0.5) for i in range(m)]
    centres = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=-1)  # (G, m)
    values = np.asarray(phi(np.broadcast_to(centres, (*batch_shape, *centres.shape)).copy()))
    logits = np.where(np.isfinite(values), -values, -np.inf)  # exp(-Phi) at the cell centres
    log_norm = logsumexp(logits, axis=-1, keepdims=True)
    if np.any(~np.isfinite(log_norm)):
        raise ValueError("Phi is not finite at any cell centre of the box")
    cdf = np.cumsum(np.exp(logits - log_norm), axis=-1)  # (..., G)
    r = rng.random((*batch_shape, chains)) * cdf[..., -1:]
    idx = np.minimum(np.sum(cdf[..., None, :] <= r[..., :, None], axis=-1), len(centres) - 1)
    jitter = (rng.random(shape) - 0.5) * width  # uniform within the drawn cell
    return np.asarray(centres[idx] + jitter, dtype=np.float64)


def langevin_sample(
    phi: Potential,
    grad: Potential | None,
    lower: ArrayLike,
    upper: ArrayLike,
    rng: np.random.Generator,
    config: LangevinConfig | None = None,
    u0: ArrayLike | None = None,
    batch_shape: tuple[int, ...] = (),
    phi_and_grad: PotentialAndGradient | None = None,
) -> LangevinResult:
    """Sample exp(-Phi(u)) on the box [lower, upper] with many reflected Langevin chains.

    Parameters
    ----------
    phi : callable
        Phi, (..., C, m) -> (..., C); +inf or NaN marks a forbidden point (never accepted).
    grad : callable or None
        grad_u Phi, (..., C, m) -> (..., C, m); may be None when ``phi_and_grad`` is given.
    lower, upper : array (m,)
        The box.
    rng : numpy.random.Generator
        The only source of randomness.
    config : LangevinConfig, optional
    u0 : array (..., C, m), optional
        Starting points inside the box; default from ``config.init`` with ``config.chains``
        chains and the given ``batch_shape``.
    batch_shape : tuple of int
        Batch of independent targets when ``u0`` is not given.
    phi_and_grad : callable, optional
        Both at once (saves shared work), u -> (Phi, grad Phi).

    Returns
    -------
    LangevinResult
    """
    cfg = config if config is not None else LangevinConfig()
    lo, hi = _box(lower, upper)
    both: PotentialAndGradient
    if phi_and_grad is not None:
        both = phi_and_grad
    elif grad is not None:
        grad_fn: Potential = grad

        def both(u: FloatArray) -> tuple[FloatArray, FloatArray]:
            return np.asarray(phi(u), dtype=np.float64), np.asarray(grad_fn(u), dtype=np.float64)
    else:
        raise ValueError("give grad or phi_and_grad")
    if u0 is None:
        u = initial_states(phi, lo, hi, cfg.chains, rng, batch_shape, cfg.init, cfg.init_cells)
    else:
        u = np.array(u0, dtype=np.float64)
        if u.ndim < 2 or u.shape[-1] != lo.shape[0]:
            raise ValueError(f"u0 must be (..., C, {lo.shape[0]}), got shape {u.shape}")
        if not np.all((u >= lo) & (u <= hi)):
            raise ValueError("u0 must lie inside the box")
    h = cfg.step * ((hi - lo) ** 2 if cfg.precondition else np.ones_like(lo))  # (m,) steps
    std = np.sqrt(2.0 * h)  # noise of the Euler-Maruyama step, sqrt(2 h)
    mala = cfg.method == "mala"
    f, g = both(u)
    if not np.all(np.isfinite(f)) or not np.all(np.isfinite(g)):
        raise ValueError("Phi and its gradient must be finite at the starting points")
    K, C = cfg.kept, u.shape[-2]
    samples = np.empty((*u.shape[:-2], K, C, u.shape[-1]))
    phis = np.empty((*u.shape[:-2], K, C))
    accepted = np.zeros(u.shape[:-1])
    kept = 0
    for t in range(cfg.burn_in + cfg.steps):
        mean = u - h * g  # drift: Euler step of du = -grad Phi dt + sqrt(2) dW (Remark)
        y = reflect(mean + std * rng.standard_normal(u.shape), lo, hi)
        f_y, g_y = both(y)
        ok = np.isfinite(f_y) & np.all(np.isfinite(g_y), axis=-1)
        if mala:
            with np.errstate(invalid="ignore", over="ignore"):
                mean_y = np.where(ok[..., None], y - h * g_y, u)
                # q(y | u) and q(u | y) of the reflected proposal, in one call.
                log_fwd, log_bwd = reflected_gaussian_logpdf(
                    np.stack([y, u]), np.stack([mean, mean_y]), std, lo, hi)
                # Metropolis-Hastings: accept with min(1, pi(y) q(u|y) / (pi(u) q(y|u))).
                log_alpha = np.where(ok, f - f_y + log_bwd - log_fwd, -np.inf)
            ok = np.log(rng.random(f.shape)) < log_alpha
        u = np.where(ok[..., None], y, u)
        f = np.where(ok, f_y, f)
        g = np.where(ok[..., None], g_y, g)
        if t >= cfg.burn_in:
            accepted += ok
            if (t - cfg.burn_in + 1) % cfg.thin == 0 and kept < K:
                samples[..., kept, :, :] = u
                phis[..., kept, :] = f
                kept += 1
    return LangevinResult(
        samples=samples, phi=phis, final=u, acceptance=accepted / cfg.steps, config=cfg
    )
