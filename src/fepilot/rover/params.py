"""The rover's parameters: one frozen dataclass, loaded from TOML presets shipped in the package.

Every field is overridable (``Controller.from_preset(name, sigma_v=0.3)``); an unknown name or
a value of the wrong type or range is a ``ValueError`` that names the field.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from fepilot.core.config import check_keys
from fepilot.core.loss import EXPECTATIONS
from fepilot.core.pooling import POOLINGS

SAMPLERS: tuple[str, ...] = ("argmax", "random", "langevin")
LANGEVIN_METHODS: tuple[str, ...] = ("mala", "ula")
LANGEVIN_PICKS: tuple[str, ...] = ("mode", "sample")
GENERATIVE_STATES: tuple[str, ...] = ("model", "environment")
SAFETIES: tuple[str, ...] = ("soft", "cbf", "both")
TRUSTS: tuple[str, ...] = ("fixed", "learned")


@dataclass(frozen=True)
class RoverParams:
    """Parameters of the lane-following instance (NOTES.md, "Published parameter table")."""

    dt: float = 0.2  # control period, s (5 Hz)
    # Action set U = [0, v_max] x [-omega_max, omega_max] and its grid.
    v_max: float = 0.25  # m/s
    omega_max: float = 2.5  # rad/s
    M_v: int = 11  # linear velocity bins
    M_omega: int = 21  # angular velocity bins
    grid_endpoint: bool = True  # True: the paper's grid (ends included); False: the code's
    feasibility_filter: bool = True  # keep only actions the wheels can produce
    wheel_base: float = 0.1  # L, m
    wheel_speed_max: float = 0.3  # wheel saturation, m/s
    wheel_deadband: float = 0.07  # motor deadband, m/s
    wheel_limit_inclusive: bool = False  # is |v_wheel| == wheel_speed_max feasible? (code: no)
    # Preferences -> u_ref.
    v_ref: float = 0.2  # Forward, m/s
    omega_ref: float = 2.0  # Left (+) / Right (-), rad/s
    # q(u|x): Gaussian around u_ref truncated to the grid.
    sigma_v: float = 0.2  # m/s
    sigma_omega: float = 2.0  # rad/s
    # p(x'|x,u) and q(x'|x,u): isotropic Gaussians.
    sigma_p: float = 0.1  # std of the environment model
    sigma_q: float = 0.1  # std of the generative state model
    model: str = ""  # path of the generative model .npz; "" = the shipped default
    # State cost c(x) = c_err + c_barrier.
    d_scale: float = 0.105  # m, half a lane
    phi_scale: float = 0.4  # rad
    gamma_d: float = 7.0
    gamma_phi: float = 2.0
    gamma_c: float = 2.5
    gamma_barrier: float = 20.0
    beta: float = 10.0
    d_th: float = 0.8  # barrier threshold on |d / d_scale|
    # Action cost c_u(u) = -gamma_progress min(v, v_ref) / v_ref: a reward for driving on, up to
    # the cruise speed v_ref. The paper sets c_u = 0 (the default); *_progress presets use it.
    gamma_progress: float = 0.0
    # How E_p[c(X')] is evaluated: "mean" (authors' code) or "gauss-hermite" (Eq. twisted_cost).
    expectation: str = "mean"
    gh_order: int = 7  # Gauss-Hermite nodes per dimension
    # Sampling from pi*: "argmax" (the paper), "random" (a draw on the grid) or "langevin"
    # (continuous actions on the box by Langevin chains, Remark on Langevin dynamics).
    sampler: str = "argmax"
    langevin_method: str = "mala"  # "mala" (exact) or "ula" (unadjusted, bias O(step))
    langevin_step: float = 0.05  # step size, in units of the squared box width per coordinate
    langevin_steps: int = 5  # steps per control step from the stratified start (thin = steps)
    langevin_burn_in: int = 0  # steps discarded first
    langevin_chains: int = 1000  # chains per control step (one kept state each)
    langevin_pick: str = "mode"  # "mode" (highest-density sample) or "sample" (one draw)
    # Weight of the exploration term -explore * IG(x, u) in l~ (docs/learning.md); used only with
    # a learnable environment model, 0 = certainty equivalence.
    explore: float = 0.0
    # The generative state model q(x'|x,u) beside a learned environment model: "model" (the
    # regression file, as in the paper) or "environment" (mu_q = the learned mu_p, so that
    # KL(p || q) keeps only its covariance part; docs/learning.md, "The generative model").
    generative_state: str = "model"
    # Safety (docs/safety.md): "soft" (the paper's barrier term in c(x)), "cbf" (a hard
    # discrete-time CBF constraint on the actions instead) or "both".
    safety: str = "soft"
    cbf_alpha: float = 0.3  # h(x') >= (1 - alpha) h(x), alpha in (0, 1]
    cbf_d_max: float = 0.105  # m: h(x) = 1 - (d / d_max)^2, the lane's half-width
    cbf_epsilon: float = 0.0  # 0: on the predicted mean; > 0: P(...) >= 1 - epsilon under p
    # m: the std of d' the chance constraint uses with the fixed unicycle (the paper's sigma_p
    # is a tuning constant as wide as the half-lane); a learned model brings its own
    cbf_sigma_d: float = 0.02
    # Look-ahead (docs/horizon.md): H = 1 is the paper's one-step policy; H > 1 adds the
    # cost-to-go of a backward recursion on a horizon_grid x horizon_grid (d, phi) grid.
    horizon: int = 1
    horizon_grid: int = 41
    # Curvature preview (docs/horizon.md): the fixed environment model turns the lane frame with
    # the road's curvature reported by the pose source (a map, the road-shape estimate), and the
    # look-ahead uses its preview at the next H - 1 steps; False = the paper's straight road.
    preview: bool = False
    # The gap to the robot ahead (docs/fleet.md): a headway term and a barrier on the predicted
    # gap g' (Eq. gap_cost); zero without a front sensor's reading.
    gamma_gap: float = 4.0
    gamma_gap_barrier: float = 40.0
    gap_safe: float = 0.35  # m: below it the headway term grows
    gap_min: float = 0.12  # m: the gap the barrier keeps
    # Several operators (docs/pooling.md, docs/trust.md): how their q_i(u|x) are pooled, and
    # whether each one's trust (sigma_v, sigma_omega, pooling weight) stays at the values above
    # ("fixed", equal weights) or is learned by free energy ("learned") over a sliding window.
    pooling: str = "geometric"
    trust: str = "fixed"
    trust_window: int = 50  # steps (10 s at dt = 0.2 s)
    trust_grid: int = 9  # candidate values per spread, geometric between the bounds
    trust_sigma_v_min: float = 0.05  # m/s
    trust_sigma_v_max: float = 1.0
    trust_sigma_omega_min: float = 0.5  # rad/s
    trust_sigma_omega_max: float = 10.0
    trust_weight_min: float = 0.05  # the floor of a learned pooling weight

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            want = {"float": float, "int": int, "bool": bool, "str": str}[str(f.type)]
            if want is float and isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, f.name, float(value))
                value = float(value)
            if not isinstance(value, want) or (want is not bool and isinstance(value, bool)):
                raise ValueError(
                    f"parameter {f.name!r} must be of type {want.__name__}, got {value!r}"
                )
            if want is float and value != value:  # NaN
                raise ValueError(f"parameter {f.name!r} must be a number, got NaN")
        positive = (
            "dt", "v_max", "omega_max", "wheel_base", "wheel_speed_max", "v_ref", "omega_ref",
            "sigma_v", "sigma_omega", "sigma_p", "sigma_q", "d_scale", "phi_scale", "beta",
            "langevin_step",
        )
        for name in positive:
            value = getattr(self, name)
            if not (0.0 < value < float("inf")):
                raise ValueError(f"parameter {name!r} must be positive and finite, got {value!r}")
        nonneg = (
            "wheel_deadband", "gamma_d", "gamma_phi", "gamma_barrier", "d_th", "gamma_progress",
            "explore", "gamma_gap", "gamma_gap_barrier",
        )
        for name in nonneg:
            value = getattr(self, name)
            if not (0.0 <= value < float("inf")):
                raise ValueError(f"parameter {name!r} must be >= 0 and finite, got {value!r}")
        for name in ("M_v", "M_omega", "gh_order", "langevin_steps", "langevin_chains"):
            if getattr(self, name) < 1:
                raise ValueError(f"parameter {name!r} must be >= 1, got {getattr(self, name)!r}")
        if self.expectation not in EXPECTATIONS:
            raise ValueError(
                f"parameter 'expectation' must be one of {EXPECTATIONS}, got {self.expectation!r}"
            )
        if self.horizon < 1 or self.horizon_grid < 2:
            raise ValueError(f"parameter 'horizon' must be >= 1 and 'horizon_grid' >= 2, got "
                             f"{self.horizon!r}, {self.horizon_grid!r}")
        if not 0.0 < self.gap_min < self.gap_safe < float("inf"):
            raise ValueError(f"parameters 'gap_min' < 'gap_safe' must be positive, got "
                             f"{self.gap_min!r}, {self.gap_safe!r}")
        if self.pooling not in POOLINGS:
            raise ValueError(f"parameter 'pooling' must be one of {POOLINGS}, got {self.pooling!r}")
        if self.trust not in TRUSTS:
            raise ValueError(f"parameter 'trust' must be one of {TRUSTS}, got {self.trust!r}")
        if self.trust_window < 1 or self.trust_grid < 2:
            raise ValueError(f"parameters 'trust_window' must be >= 1 and 'trust_grid' >= 2, got "
                             f"{self.trust_window!r}, {self.trust_grid!r}")
        for lo, hi in (("trust_sigma_v_min", "trust_sigma_v_max"),
                       ("trust_sigma_omega_min", "trust_sigma_omega_max")):
            if not 0.0 < getattr(self, lo) < getattr(self, hi) < float("inf"):
                raise ValueError(f"parameters {lo!r} < {hi!r} must be positive and finite, got "
                                 f"{getattr(self, lo)!r}, {getattr(self, hi)!r}")
        if not 0.0 <= self.trust_weight_min <= 0.5:
            raise ValueError(f"parameter 'trust_weight_min' must be in [0, 0.5], got "
                             f"{self.trust_weight_min!r}")
        if self.safety not in SAFETIES:
            raise ValueError(f"parameter 'safety' must be one of {SAFETIES}, got {self.safety!r}")
        if not 0.0 < self.cbf_alpha <= 1.0:
            raise ValueError(f"parameter 'cbf_alpha' must be in (0, 1], got {self.cbf_alpha!r}")
        if not (0.0 < self.cbf_d_max < float("inf")):
            raise ValueError(f"parameter 'cbf_d_max' must be positive, got {self.cbf_d_max!r}")
        if not (0.0 < self.cbf_sigma_d < float("inf")):
            raise ValueError(f"parameter 'cbf_sigma_d' must be positive, got {self.cbf_sigma_d!r}")
        if not 0.0 <= self.cbf_epsilon < 1.0:
            raise ValueError(f"parameter 'cbf_epsilon' must be in [0, 1), got "
                             f"{self.cbf_epsilon!r}")
        if self.generative_state not in GENERATIVE_STATES:
            raise ValueError(f"parameter 'generative_state' must be one of {GENERATIVE_STATES}, "
                             f"got {self.generative_state!r}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"parameter 'sampler' must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.langevin_burn_in < 0:
            raise ValueError(
                f"parameter 'langevin_burn_in' must be >= 0, got {self.langevin_burn_in!r}")
        if self.langevin_method not in LANGEVIN_METHODS:
            raise ValueError(f"parameter 'langevin_method' must be one of {LANGEVIN_METHODS}, "
                             f"got {self.langevin_method!r}")
        if self.langevin_pick not in LANGEVIN_PICKS:
            raise ValueError(f"parameter 'langevin_pick' must be one of {LANGEVIN_PICKS}, "
                             f"got {self.langevin_pick!r}")

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """All parameter names."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_mapping(cls, values: dict[str, Any], source: str = "parameters") -> RoverParams:
        """Build from a flat mapping; unknown keys raise ``ValueError`` naming them."""
        try:
            check_keys(cls, values)
        except ValueError as exc:
            raise ValueError(f"{exc} in {source}".replace("unknown RoverParams key",
                                                           "unknown parameter")) from None
        return cls(**values)

    @classmethod
    def from_toml(cls, text: str, source: str = "TOML") -> RoverParams:
        """Parse a flat TOML document of parameters (a ``[rover]`` table is also accepted)."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{source} is not valid TOML: {exc}") from exc
        if set(data) == {"rover"} and isinstance(data["rover"], dict):
            data = data["rover"]
        return cls.from_mapping(data, source)

    def replace(self, **overrides: Any) -> RoverParams:
        """A copy with some fields changed (validated; unknown names rejected)."""
        return RoverParams.from_mapping({**dataclasses.asdict(self), **overrides}, "overrides")

    def to_toml(self) -> str:
        """The full configuration as TOML (loadable with :meth:`from_toml`)."""
        lines = []
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, str):
                text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
            else:
                text = repr(value)
            lines.append(f"{f.name} = {text}")
        return "\n".join(lines) + "\n"


def preset_names() -> tuple[str, ...]:
    """Names of the presets shipped in the package."""
    folder = resources.files("fepilot.rover") / "presets"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def load_preset(name: str, **overrides: Any) -> RoverParams:
    """Load a shipped preset by name, or a TOML file by path, then apply overrides.

    Raises
    ------
    ValueError
        For an unknown preset, an unknown parameter or an invalid value.
    """
    path = Path(name)
    if name.endswith(".toml") and path.is_file():
        text, source = path.read_text(), str(path)
    else:
        names = preset_names()
        if name not in names:
            raise ValueError(f"unknown preset {name!r}: choose one of {', '.join(names)}")
        res = resources.files("fepilot.rover") / "presets" / f"{name}.toml"
        text, source = res.read_text(), f"preset {name!r}"
    base = RoverParams.from_toml(text, source)
    return base.replace(**overrides) if overrides else base
