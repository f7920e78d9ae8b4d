"""The spec of a parameter study (docs/sweep.md): a TOML file whose top-level keys are the
experiment and its options by their ``fepilot experiment`` names, ``seeds`` a list, ``[grid]``
lists of values whose every combination is run and ``[random]`` ``n`` draws from ranges::

    experiment = "lap"
    duration = 20
    seeds = [0, 1]
    [grid]
    sigma_v = [0.1, 0.2]
    sigma_omega = [1.0, 2.0]

A key is an option of ``fepilot experiment`` (dashes or underscores: ``sensing-noise`` =
``sensing_noise``) or a rover parameter (a ``RoverParams`` field). A spec expands into cells,
one run each: every grid combination times every random draw times every seed.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fepilot.rover.params import RoverParams

__all__ = ["DEFAULT_METRICS", "GENERATORS", "METRICS", "OPTIONS", "Cell", "Range", "SweepSpec"]

#: The experiments a study runs (the ones ``fepilot experiment`` runs one seed at a time).
EXPERIMENTS: tuple[str, ...] = ("lap", "straight")
#: Options of ``fepilot experiment`` a study may fix or sweep (CLI names, underscored), with
#: what their value is.
OPTIONS: dict[str, str] = {
    "preset": "rover preset name or .toml file (default: the experiment's)",
    "schedule": "scenario name, .toml/.csv file, or a generator: conflicting, pushing, random",
    "duration": "simulated seconds (default: the schedule's, else 60)",
    "perception": "truth or vision",
    "on_unknown": "stop or slow",
    "sensing_noise": "[d_std, phi_std], m and rad (default [0.01, 0.05])",
    "wheel_noise": "wheel speed noise std, m/s (default 0.01)",
    "trim": "wheel gain mismatch (default 0)",
    "delay": "actuation delay, s, a multiple of 0.01 (default 0)",
    "speed_gain": "body speed per commanded m/s (default 1)",
    "turn_gain": "turn rate per commanded rad/s (default 1)",
    "lag_v": "first-order lag of the body speed, s (default 0)",
    "lag_omega": "first-order lag of the turn rate, s (default 0)",
    "ideal": "true: no noise at all",
    "clockwise": "true: drive the loop clockwise",
    "learn": "off or online",
    "env_model": "saved environment-model posterior (env_model.npz)",
}
#: Keys about the study itself (top level only).
STUDY_KEYS: tuple[str, ...] = ("experiment", "seeds", "name", "description", "metrics", "axes",
                               "figures", "mcap", "set", "grid", "random")
#: Schedule generators: a random schedule per seed (drawn with seed 10_000 + seed).
GENERATORS: dict[str, str] = {
    "conflicting": "random_conflicting_schedule: Left/Right 70 %, Forward 30 %, holds ~3 s",
    "pushing": "pushing_schedule: short Left/Right bursts, each followed by Forward",
    "random": "random_schedule: Forward, Left, Right equally likely, holds ~3 s",
}
#: The numeric metrics of a row (``run_cell``), any of which a study's figures may show.
METRICS: tuple[str, ...] = (
    "steps", "duration_s", "d_mean", "d_std", "phi_mean", "phi_std", "d_true_mean",
    "d_true_std", "phi_true_mean", "phi_true_std", "max_abs_d_true", "min_margin_m",
    "in_lane_fraction", "lane_departures", "distance_m", "progress_m", "laps",
    "barrier_fraction", "invalid_measurements", "agreement", "agreement_F", "agreement_L",
    "agreement_R", "agreement_S", "turn_agreement",
)
#: What the figures show by default: agreement with the operator against safety.
DEFAULT_METRICS: tuple[str, ...] = ("agreement", "in_lane_fraction", "min_margin_m")
ROVER_FIELDS: frozenset[str] = frozenset(RoverParams.field_names())
_FIGURES = ("none", "first", "all")
_RANGE_KEYS = ("low", "high", "log", "choices")


def canonical(key: str) -> str:
    """A key's canonical name: dashes become underscores (``sensing-noise``: ``sensing_noise``)."""
    return key.replace("-", "_")


def _check_name(key: str, where: str) -> str:
    name = canonical(key)
    if name in STUDY_KEYS:
        raise ValueError(f"sweep: {key!r} belongs at the top level, not as a {where}")
    if name not in OPTIONS and name not in ROVER_FIELDS:
        from fepilot.core.config import check_keys

        check_keys(f"sweep {where}", {name: None}, known=(*OPTIONS, *ROVER_FIELDS))
    return name


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return value


@dataclass(frozen=True)
class Range:
    """Where a ``[random]`` key's values are drawn from.

    Attributes
    ----------
    low, high : float
        Bounds (uniform; integers inclusive when both are integers).
    log : bool
        Uniform in log space (``low > 0``).
    integer : bool
        Draw an integer in [low, high] (both bounds integers, no ``log``).
    choices : tuple
        Instead of bounds: draw one of these, equally likely.
    """

    low: float = 0.0
    high: float = 1.0
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    @classmethod
    def parse(cls, name: str, value: Any) -> Range:
        """``[low, high]``, ``{low, high, log}`` or ``{choices = [...]}``; errors name the key."""
        what = f"[random] {name}"
        if isinstance(value, list):
            if len(value) != 2:
                raise ValueError(f"{what} must be [low, high] or a table, got {value!r}")
            value = {"low": value[0], "high": value[1]}
        if not isinstance(value, dict):
            raise ValueError(f"{what} must be [low, high] or a table, got {value!r}")
        for key in value:
            if key not in _RANGE_KEYS:
                raise ValueError(f"unknown key {key!r} in {what} (known: "
                                 f"{', '.join(_RANGE_KEYS)})")
        if "choices" in value:
            choices = value["choices"]
            if set(value) != {"choices"} or not isinstance(choices, list) or not choices:
                raise ValueError(f"{what}: choices must be a non-empty list, alone")
            return cls(choices=tuple(choices))
        lo, hi, log = value.get("low"), value.get("high"), value.get("log", False)
        for v, k in ((lo, "low"), (hi, "high")):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{what}: {k} must be a finite number, got {v!r}")
        if not isinstance(log, bool):
            raise ValueError(f"{what}: log must be true or false, got {log!r}")
        if not lo < hi or (log and lo <= 0):  # type: ignore[operator]
            raise ValueError(f"{what}: needs low < high{' and low > 0 with log' if log else ''}, "
                             f"got {lo!r}, {hi!r}")
        if isinstance(lo, int) and isinstance(hi, int) and not log:
            return cls(low=lo, high=hi, integer=True)
        return cls(low=float(lo), high=float(hi), log=log)  # type: ignore[arg-type]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value (floats rounded to 6 significant digits, for a readable table)."""
        if self.choices:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.integer:
            return int(rng.integers(int(self.low), int(self.high) + 1))
        if self.log:
            x = math.exp(rng.uniform(math.log(self.low), math.log(self.high)))
        else:
            x = float(rng.uniform(self.low, self.high))
        return float(f"{x:.6g}")


@dataclass(frozen=True)
class Cell:
    """One run of a study: the experiment, every option and rover parameter, the seed.

    Attributes
    ----------
    index : int
        Position in the study (grid combinations, then random draws, seeds innermost).
    experiment : str
    seed : int
    options : dict
        Every option and rover parameter set for this run, fixed and swept (canonical names).
    base : str
        Folder relative file names (schedule, preset, env_model) are resolved from.
    run_dir : str or None
        Where this run writes its own outputs (log, config, figures), None: nothing.
    figures, mcap : bool
        Per-run PNG figures, run.mcap (with ``run_dir``).
    """

    index: int
    experiment: str
    seed: int
    options: dict[str, Any]
    base: str = "."
    run_dir: str | None = None
    figures: bool = False
    mcap: bool = False

    @property
    def cell_id(self) -> str:
        """A stable id: a hash of the experiment, the options and the seed."""
        text = json.dumps({"experiment": self.experiment, "options": self.options,
                           "seed": self.seed}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepSpec:
    """A parameter study: what every cell shares, what varies, and over which seeds.

    Attributes
    ----------
    experiment : "lap" or "straight"
    seeds : tuple of int
    fixed : dict
        Options and rover parameters shared by every cell (canonical names).
    grid : dict of str to tuple
        Values whose every combination is run.
    random : dict of str to Range
        Ranges ``n_random`` cells are drawn from (seeded with ``random_seed``).
    n_random : int
        Random draws (0: no ``[random]`` table); each is crossed with every grid combination.
    random_seed : int
    name, description : str
    metrics : tuple of str
        Metrics the figures show (default: agreement, in-lane fraction, minimum margin).
    axes : tuple of str
        Swept keys the figures lay out (default: the first two swept keys).
    figures : "none", "first" or "all"
        Per-run outputs with figures: none (default), the first seed of each combination, all.
    mcap : bool
        Per-run run.mcap too.
    base : str
        Folder of the spec file (relative file names are resolved from it).
    text : str
        The spec's TOML source (written beside the results).
    """

    experiment: str = "lap"
    seeds: tuple[int, ...] = (0,)
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    random: dict[str, Range] = field(default_factory=dict)
    n_random: int = 0
    random_seed: int = 0
    name: str = "sweep"
    description: str = ""
    metrics: tuple[str, ...] = DEFAULT_METRICS
    axes: tuple[str, ...] = ()
    figures: str = "none"
    mcap: bool = False
    base: str = "."
    text: str = field(default="", compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"sweep: experiment must be one of {EXPERIMENTS}, got "
                             f"{self.experiment!r}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"sweep: seeds must be a non-empty list of distinct integers, got "
                             f"{list(self.seeds)}")
        for s in self.seeds:
            _int(s, "sweep: every seed")
        for name, values in self.grid.items():
            if not values:
                raise ValueError(f"sweep: [grid] {name} has no values")
        if bool(self.random) != (self.n_random > 0):
            raise ValueError("sweep: [random] needs n >= 1 and at least one range")
        both = (set(self.fixed) & set(self.swept)) | (set(self.grid) & set(self.random))
        if both:
            raise ValueError(f"sweep: {sorted(both)[0]!r} is both fixed and swept (or in [grid] "
                             f"and [random])")
        for m in self.metrics:
            if m not in METRICS:
                raise ValueError(f"sweep: unknown metric {m!r}; known: {', '.join(METRICS)}")
        if len(self.axes) > 2 or len(set(self.axes)) != len(self.axes):
            raise ValueError(f"sweep: axes names one or two distinct swept keys, got "
                             f"{list(self.axes)}")
        for a in self.axes:
            if a not in self.swept:
                raise ValueError(f"sweep: axes entry {a!r} is not a swept key (swept: "
                                 f"{', '.join(self.swept) or 'none'})")
        if self.figures not in _FIGURES:
            raise ValueError(f"sweep: figures must be one of {_FIGURES}, got {self.figures!r}")

    # ------------------------------------------------------------------ reading
    @classmethod
    def from_toml(cls, text: str, source: str = "spec", base: str | Path = ".") -> SweepSpec:
        """Parse a spec (module docstring); unknown keys and bad values are errors naming them.

        Parameters
        ----------
        text : str
            The TOML document.
        source : str
            Its name, for messages.
        base : str or Path
            Folder relative file names in the spec are resolved from.
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{source} is not valid TOML: {exc}") from exc
        study: dict[str, Any] = {}
        fixed: dict[str, Any] = {}
        given: dict[str, str] = {}  # canonical name -> the key as written

        def put(target: dict[str, Any], key: str, value: Any, where: str) -> str:
            name = _check_name(key, where)
            if name in given:
                raise ValueError(f"sweep: {key!r} and {given[name]!r} name the same key")
            given[name] = key
            target[name] = value
            return name

        for key, value in data.items():
            name = canonical(key)
            if name in STUDY_KEYS:
                if name in study:
                    raise ValueError(f"sweep: {key!r} is given twice")
                study[name] = value
            else:
                put(fixed, key, value, "key")
        overrides = study.pop("set", {})
        if not isinstance(overrides, dict):
            raise ValueError("sweep: [set] must be a table of rover parameters")
        for key, value in overrides.items():
            if canonical(key) not in ROVER_FIELDS:
                from fepilot.core.config import check_keys

                check_keys("rover parameter in [set]", {canonical(key): None}, ROVER_FIELDS)
            put(fixed, key, value, "[set] key")
        grid: dict[str, tuple[Any, ...]] = {}
        raw_grid = study.pop("grid", {})
        if not isinstance(raw_grid, dict):
            raise ValueError("sweep: [grid] must be a table of value lists")
        for key, values in raw_grid.items():
            name = put({}, key, None, "[grid] key")
            if not isinstance(values, list):
                raise ValueError(f"sweep: [grid] {key} must be a list of values, got {values!r}")
            if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
                raise ValueError(f"sweep: [grid] {key} repeats a value: {values!r}")
            grid[name] = tuple(values)
        random: dict[str, Range] = {}
        raw_random = study.pop("random", {})
        if not isinstance(raw_random, dict):
            raise ValueError("sweep: [random] must be a table")
        raw_random = dict(raw_random)
        n = _int(raw_random.pop("n", 0), "sweep: [random] n")
        rseed = _int(raw_random.pop("seed", 0), "sweep: [random] seed")
        for key, value in raw_random.items():
            name = put({}, key, None, "[random] key")
            random[name] = Range.parse(name, value)
        if raw_random and n < 1:
            raise ValueError("sweep: [random] needs n >= 1 (how many cells to draw)")
        seeds = study.pop("seeds", [0])
        if not isinstance(seeds, list):
            raise ValueError(f"sweep: seeds must be a list of integers, got {seeds!r}")
        out: dict[str, Any] = {k: study[k] for k in ("experiment", "name", "description",
                                                     "figures", "mcap") if k in study}
        for k in ("name", "description", "experiment", "figures"):
            if k in out and not isinstance(out[k], str):
                raise ValueError(f"sweep: {k} must be a string, got {out[k]!r}")
        if "mcap" in out and not isinstance(out["mcap"], bool):
            raise ValueError(f"sweep: mcap must be true or false, got {out['mcap']!r}")
        for k in ("metrics", "axes"):
            if k in study:
                v = study[k]
                if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                    raise ValueError(f"sweep: {k} must be a list of names, got {v!r}")
                out[k] = tuple(canonical(x) for x in v)
        return cls(seeds=tuple(seeds), fixed=fixed, grid=grid, random=random, n_random=n,
                   random_seed=rseed, base=str(base), text=text, **out)

    @classmethod
    def load(cls, path: str | Path) -> SweepSpec:
        """Read a spec file; relative file names in it are resolved from its folder."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"sweep spec {str(path)!r} not found")
        spec = cls.from_toml(p.read_text(encoding="utf-8"), source=str(p), base=p.parent)
        if spec.name == "sweep":
            spec = _replace(spec, name=p.stem)
        return spec

    # ------------------------------------------------------------------ expanding
    @property
    def swept(self) -> tuple[str, ...]:
        """The swept keys: the grid's, then the random ones, in the spec's order."""
        return (*self.grid, *self.random)

    @property
    def plot_axes(self) -> tuple[str, ...]:
        """The swept keys the figures lay out (``axes``, else the first two swept)."""
        return self.axes or self.swept[:2]

    def combinations(self) -> list[dict[str, Any]]:
        """The swept values of each combination (grid product x random draws), seeds apart."""
        rng = np.random.default_rng(self.random_seed)
        draws = [{k: r.draw(rng) for k, r in self.random.items()}
                 for _ in range(self.n_random)] or [{}]
        keys = list(self.grid)
        return [{**dict(zip(keys, values, strict=True)), **draw}
                for values in itertools.product(*self.grid.values()) for draw in draws]

    def __len__(self) -> int:
        n = math.prod(len(v) for v in self.grid.values())
        return n * max(self.n_random, 1) * len(self.seeds)

    def cells(self, out: str | Path | None = None) -> list[Cell]:
        """Every cell, in order; with ``out`` and per-run outputs asked for, each cell's
        ``run_dir`` is ``out/runs/<index>_<cell id>``."""
        cells: list[Cell] = []
        for combo in self.combinations():
            for j, seed in enumerate(self.seeds):
                options = {**self.fixed, **combo}
                keep = self.figures == "all" or (self.figures == "first" and j == 0)
                cell = Cell(len(cells), self.experiment, int(seed), options, self.base,
                            figures=keep)
                if out is not None and (keep or self.mcap):
                    cell = _replace(cell, run_dir=str(Path(out) / "runs" /
                                                      f"{cell.index:04d}_{cell.cell_id}"))
                cells.append(cell)
        return cells

    def columns(self) -> list[str]:
        """The results table's columns, in order."""
        names = ["cell_id", "index", "experiment", "seed", "preset", "schedule"]
        names += [k for k in (*self.fixed, *self.swept) if k not in names]
        return [*names, *METRICS, "error", "elapsed_s", "worker"]


def _replace(obj: Any, **changes: Any) -> Any:
    import dataclasses

    return dataclasses.replace(obj, **changes)


def describe_cells(spec: SweepSpec, cells: Sequence[Cell], limit: int = 10) -> str:
    """A listing of a study's cells (``fepilot sweep --dry-run``)."""
    swept = spec.swept
    head = (f"{spec.name}: {len(cells)} cell(s) of experiment {spec.experiment} = "
            f"{max(1, len(cells) // len(spec.seeds))} combination(s) x {len(spec.seeds)} "
            f"seed(s); swept: {', '.join(swept) or 'nothing'}")
    lines = [head]
    if spec.fixed:
        lines.append("fixed: " + ", ".join(f"{k} = {v!r}" for k, v in spec.fixed.items()))
    for c in cells[:limit]:
        vals = ", ".join(f"{k} = {c.options[k]!r}" for k in swept)
        lines.append(f"  {c.index:4d} {c.cell_id} seed {c.seed}" + (f": {vals}" if vals else ""))
    if len(cells) > limit:
        lines.append(f"  ... {len(cells) - limit} more")
    return "\n".join(lines)


def scalar(value: Any) -> Any:
    """A table cell's value: lists and tables as JSON text, scalars as they are."""
    if isinstance(value, list | tuple | Mapping):
        return json.dumps(value, sort_keys=True)
    return value
