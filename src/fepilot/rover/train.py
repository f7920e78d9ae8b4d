"""Training the generative state model on synthetic unicycle transitions (closed form).

Data: states and actions drawn uniformly over the ranges of :class:`TrainingSpec`, the next
state from the *simplified* (forward-Euler) unicycle d' = d + v sin(phi) dt,
phi' = phi + omega dt, plus Gaussian noise; then ordinary least squares from
[d, phi, v, omega, dt] to [d', phi'] with an intercept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fepilot.rover.model import LinearStateModel


@dataclass(frozen=True)
class TrainingSpec:
    """Sampling ranges (uniform) and noise of the synthetic data set.

    Attributes
    ----------
    n_samples : int
        Number of transitions.
    d_range, phi_range, v_range, omega_range, dt_range : (float, float)
        Uniform ranges of d (m), phi (rad), v (m/s), omega (rad/s) and dt (s).
    noise_d, noise_phi : float
        Standard deviations of the additive Gaussian noise on d' (m) and phi' (rad).
    seed : int
        Seed of the generator: the same spec gives the same model, bit for bit.
    """

    n_samples: int = 20_000
    d_range: tuple[float, float] = (-0.15, 0.15)
    phi_range: tuple[float, float] = (-0.8, 0.8)
    v_range: tuple[float, float] = (0.0, 0.25)
    omega_range: tuple[float, float] = (-2.5, 2.5)
    dt_range: tuple[float, float] = (0.1, 0.3)
    noise_d: float = 0.002
    noise_phi: float = 0.005
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_samples < 6:
            raise ValueError(f"n_samples must be >= 6, got {self.n_samples}")
        for name in ("d_range", "phi_range", "v_range", "omega_range", "dt_range"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high, got {(lo, hi)}")


def synthetic_transitions(spec: TrainingSpec) -> tuple[np.ndarray, np.ndarray]:
    """Features (n, 5) = [d, phi, v, omega, dt] and targets (n, 2) = [d', phi']."""
    rng = np.random.default_rng(spec.seed)
    n = spec.n_samples
    ranges = (spec.d_range, spec.phi_range, spec.v_range, spec.omega_range, spec.dt_range)
    cols = [rng.uniform(lo, hi, size=n) for lo, hi in ranges]
    d, phi, v, omega, dt = cols
    d_next = d + v * np.sin(phi) * dt + rng.normal(0.0, spec.noise_d, n)  # simplified unicycle
    phi_next = phi + omega * dt + rng.normal(0.0, spec.noise_phi, n)
    return np.stack(cols, axis=-1), np.stack([d_next, phi_next], axis=-1)


def fit_linear(features: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ordinary least squares with intercept: returns coef (2, 5) and intercept (2,)."""
    X = np.hstack([features, np.ones((len(features), 1))])
    beta, *_ = np.linalg.lstsq(X, targets, rcond=None)  # (6, 2)
    return np.ascontiguousarray(beta[:-1].T), np.ascontiguousarray(beta[-1])


def train_model(
    spec: TrainingSpec | None = None, dt: float = 0.2, sigma: float = 0.1
) -> LinearStateModel:
    """Generate the synthetic data set and fit the regression in closed form."""
    features, targets = synthetic_transitions(spec or TrainingSpec())
    coef, intercept = fit_linear(features, targets)
    return LinearStateModel(coef=coef, intercept=intercept, dt=dt, sigma=sigma)
