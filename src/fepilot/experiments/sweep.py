"""Parameter studies on a distributed engine (docs/sweep.md): a grid or random study over rover
parameters, testbed options, schedules and seeds, each cell one run of ``fepilot experiment``
(``run_cell``, in the worker's process), on Dask: a ``LocalCluster`` of worker processes, an
existing scheduler, or a plain loop in this process. Rows go to the results table as cells
finish (``ResultsTable``); a study is resumable by cell id; a failing cell is a row with its
``error`` and does not stop the study. The study's figures: ``sweep_figures``.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fepilot.experiments.sweep_spec import (
    GENERATORS,
    METRICS,
    OPTIONS,
    ROVER_FIELDS,
    Cell,
    SweepSpec,
    scalar,
)
from fepilot.experiments.sweep_table import ResultsTable

__all__ = ["OPTIONS", "Cell", "StudyReport", "SweepSpec", "check_spec", "dask_client",
           "failed_row", "missing_modules", "parameters_row", "row_metrics", "run_cell",
           "run_result", "run_study", "schedule_of"]

_VEHICLE = ("speed_gain", "turn_gain", "lag_v", "lag_omega", "trim", "delay")
_NUMBERS = ("duration", "wheel_noise", *_VEHICLE)
_CHOICES = {"perception": ("truth", "vision"), "on_unknown": ("stop", "slow"),
            "learn": ("off", "online")}


def missing_modules(distributed: bool = True) -> list[str]:
    """The packages of the ``sweep`` extra that cannot be imported (pyarrow; distributed too
    unless the study runs in this process)."""
    names = ["pyarrow", *(("distributed",) if distributed else ())]
    out = []
    for name in names:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            out.append(name)
    return out


# ---------------------------------------------------------------------- one cell
def _resolve(path: str, base: str) -> str:
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else Path(base) / p)


def _check_option(name: str, value: Any) -> None:
    """A ``ValueError`` naming the option if its value has the wrong kind."""
    if name in _NUMBERS and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ValueError(f"option {name!r} must be a number, got {value!r}")
    if name in ("ideal", "clockwise") and not isinstance(value, bool):
        raise ValueError(f"option {name!r} must be true or false, got {value!r}")
    if name in _CHOICES and value not in _CHOICES[name]:
        raise ValueError(f"option {name!r} must be one of {_CHOICES[name]}, got {value!r}")
    if name in ("preset", "schedule", "env_model") and not isinstance(value, str):
        raise ValueError(f"option {name!r} must be a string, got {value!r}")
    if name == "sensing_noise" and not (
            isinstance(value, list | tuple) and len(value) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
        raise ValueError(f"option 'sensing_noise' must be [d_std, phi_std], got {value!r}")


def _campaign(cell: Cell) -> Any:
    """The ``CampaignSpec`` of ``fepilot experiment`` with this cell's options (schedule
    generators aside)."""
    from fepilot.drive.loop import LEARNED_GENERATIVE_STATE, learnable
    from fepilot.experiments.campaign import CampaignSpec

    opts = cell.options
    for name, value in opts.items():
        _check_option(name, value)
    rover = {k: v for k, v in opts.items() if k in ROVER_FIELDS}
    env_model = opts.get("env_model")
    env_model = None if env_model is None else _resolve(env_model, cell.base)
    learn = opts.get("learn", "off")
    if learnable(learn, env_model):
        rover.setdefault("generative_state", LEARNED_GENERATIVE_STATE)  # as the CLI does
    preset = opts.get("preset")
    if preset is not None and preset.endswith(".toml"):
        preset = _resolve(preset, cell.base)
    schedule = opts.get("schedule")
    if schedule is not None and Path(schedule).suffix.lower() in (".toml", ".csv"):
        schedule = _resolve(schedule, cell.base)
    noise = opts.get("sensing_noise")
    return CampaignSpec(
        kind=cell.experiment, preset=preset, overrides=rover,
        schedule=None if schedule in GENERATORS else schedule,
        duration=None if opts.get("duration") is None else float(opts["duration"]),
        perception=opts.get("perception", "truth"), on_unknown=opts.get("on_unknown", "stop"),
        sensing_noise=None if noise is None else (float(noise[0]), float(noise[1])),
        wheel_noise=opts.get("wheel_noise"), ideal=opts.get("ideal", False),
        clockwise=opts.get("clockwise", False), progress=False, learn=learn,
        env_model=env_model, vehicle={k: float(opts[k]) for k in _VEHICLE if k in opts})


def schedule_of(name: str, seed: int, duration: float) -> Any:
    """A generator's schedule for a seed (drawn with ``seed 10_000 + seed``, as the safety
    experiment draws its pushing operator)."""
    from fepilot.human.scripted import (
        pushing_schedule,
        random_conflicting_schedule,
        random_schedule,
    )

    rng = np.random.default_rng(10_000 + seed)
    make: dict[str, Callable[..., Any]] = {"conflicting": random_conflicting_schedule,
                                           "pushing": pushing_schedule,
                                           "random": random_schedule}
    return make[name](rng, duration)


def run_result(cell: Cell) -> Any:
    """Run the cell's experiment in this process and return its ``RunResult``."""
    from fepilot.drive.config import SafeReaction
    from fepilot.drive.loop import environment_model
    from fepilot.experiments.runner import DEFAULT_PRESET, run_experiment
    from fepilot.experiments.sensors import make_sensor
    from fepilot.rover.controller import Controller
    from fepilot.rover.params import load_preset

    spec = _campaign(cell)
    params = load_preset(spec.preset or DEFAULT_PRESET[spec.kind], **spec.overrides)
    generator = cell.options.get("schedule")
    if generator in GENERATORS:
        schedule = schedule_of(generator, cell.seed, spec.duration or 60.0)
    else:
        schedule = spec.load_schedule()
    duration = spec.duration or schedule.duration or 60.0
    testbed = spec.testbed()
    sensor = make_sensor(spec.perception, noise=testbed.sensing)
    controller = Controller(params, environment_model=environment_model(
        params.dt, spec.learn, spec.env_model))
    return run_experiment(controller, schedule, kind=spec.kind, duration=duration,
                          seed=cell.seed, testbed=testbed, sensor=sensor,
                          safe=SafeReaction(spec.on_unknown), learn=spec.learn)


def row_metrics(result: Any) -> dict[str, Any]:
    """The metrics of a row: ``compute_metrics``' scalars, the minimum margin to the lane edge
    over the whole path (m; negative: the robot's centre left its lane) and the agreement with
    the operator: the share of steps with a preference (not ``none``) whose chosen action is
    u_ref (up to half a grid step in v and in omega, as ``compute_metrics``), overall and per
    preference (``agreement_F``, ...), and ``turn_agreement``: the share of Left and Right
    steps whose chosen omega turns the way asked (by more than half a grid step)."""
    from fepilot.experiments.metrics import compute_metrics, grid_tolerance

    m = compute_metrics(result)
    a = result.arrays
    _, tol_w = grid_tolerance(result)
    left, right = a["preference"] == "L", a["preference"] == "R"
    turns = int(np.sum(left) + np.sum(right))
    obeyed = np.sum(a["chosen_omega"][left] > tol_w) + np.sum(a["chosen_omega"][right] < -tol_w)
    out = {k: m[k] for k in METRICS if k in m}
    out["min_margin_m"] = float(result.track.lane_width / 2 - np.max(np.abs(result.path_d)))
    steps = agreed = 0.0
    for pref in ("F", "L", "R", "S"):
        a = m["agreement"].get(pref)
        out[f"agreement_{pref}"] = None if a is None else a["agreement"]
        if a is not None and a["agreement"] is not None:
            steps += a["steps"]
            agreed += a["steps"] * a["agreement"]
    out["agreement"] = agreed / steps if steps else None
    out["turn_agreement"] = float(obeyed / turns) if turns else None
    return out


def parameters_row(cell: Cell) -> dict[str, Any]:
    """The parameter columns of a cell's row: id, index, experiment, seed, preset and schedule
    (the experiment's defaults when not given) and every option and rover parameter set."""
    from fepilot.experiments.runner import DEFAULT_PRESET

    opts = cell.options
    return {"cell_id": cell.cell_id, "index": cell.index, "experiment": cell.experiment,
            "seed": cell.seed, "preset": opts.get("preset", DEFAULT_PRESET.get(cell.experiment)),
            "schedule": opts.get("schedule", cell.experiment),
            **{k: scalar(v) for k, v in opts.items() if k not in ("preset", "schedule")}}


def run_cell(cell: Cell) -> dict[str, Any]:
    """One row of the results table: the cell's parameters, its metrics (``row_metrics``),
    ``error`` (None, or the exception's type, message and last frames), the run's wall time
    and the worker that ran it. Never raises for a failing run."""
    t0 = time.perf_counter()
    row = parameters_row(cell)
    try:
        result = run_result(cell)
        row.update(row_metrics(result))
        if cell.run_dir is not None:
            from fepilot.experiments.output import write_run

            write_run(result, cell.run_dir, figures=cell.figures, mcap=cell.mcap)
        row["error"] = None
    except Exception as exc:
        row["error"] = error_text(exc)
    row["elapsed_s"] = time.perf_counter() - t0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def error_text(exc: BaseException) -> str:
    """``Type: message`` and where it was raised (the innermost frame)."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


def check_spec(spec: SweepSpec) -> None:
    """Fail early, with a ``ValueError`` naming the key, on a fixed (not swept) value that
    would fail every cell: a wrong kind of option value, an unknown preset, an invalid rover
    parameter, a missing schedule file."""
    from fepilot.experiments.runner import DEFAULT_PRESET
    from fepilot.rover.params import load_preset

    cell = Cell(0, spec.experiment, spec.seeds[0], dict(spec.fixed), spec.base)
    swept = set(spec.swept)
    c = _campaign(cell)  # checks the kind of every fixed option's value
    if not swept & ({"preset"} | ROVER_FIELDS):  # rover parameters are checked together
        load_preset(c.preset or DEFAULT_PRESET[c.kind], **c.overrides)
    if "schedule" not in swept and cell.options.get("schedule") not in GENERATORS:
        c.load_schedule()


# ---------------------------------------------------------------------- the study
@dataclass
class StudyReport:
    """The outcome of ``run_study``.

    Attributes
    ----------
    out : Path
    rows : list of dict
        The table's rows of this study's cells, in cell order.
    ran, skipped, failed : int
        Cells run now, skipped as finished before (``resume``), rows with an error.
    seconds : float
        Wall time of the runs made now.
    figures : list of Path
    text : str
        The printed summary.
    """

    out: Path
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    failed: int
    seconds: float
    figures: list[Path]
    text: str


def run_study(spec: SweepSpec, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = True,
              checkpoint: int = 10, limit: int | None = None) -> StudyReport:
    """Run every cell of ``spec`` not finished yet and write the table and the figures.

    Parameters
    ----------
    spec : SweepSpec
    out : str or Path
        The study's folder: results.csv, results.parquet, summary.csv, spec.toml, figures.
    workers : int, optional
        Worker processes of a ``LocalCluster`` (default: the number of cores); 0 runs the cells
        one after the other in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:PORT``) instead.
    resume : bool
        Keep the rows already in ``out`` and run only the cells without a finished row
        (failed cells run again). Without it, a folder with results is an error.
    progress : bool
        A progress bar (tqdm).
    checkpoint : int
        Rewrite results.parquet every this many cells.
    limit : int, optional
        Run at most this many of the cells still to do (a trial of the study; ``--resume``
        finishes it later).
    """
    from tqdm import tqdm

    from fepilot.experiments.sweep_figures import draw_figures, summary_text, write_summary

    if workers is not None and workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if workers is not None and scheduler is not None:
        raise ValueError("give either workers (a local cluster) or a scheduler address")
    missing = missing_modules(distributed=workers != 0 or scheduler is not None)
    if missing:
        raise ImportError(f"fepilot sweep needs {' and '.join(missing)}: "
                          f"pip install 'fepilot[sweep]'")
    check_spec(spec)
    out = Path(out)
    table = ResultsTable(out, spec.columns(), checkpoint=checkpoint,
                         numeric=(*METRICS, "elapsed_s"))
    if table.exists() and not resume:
        raise ValueError(f"{out} already holds results: pass --resume to finish that study, "
                         f"or choose another --out")
    previous = table.load() if resume else []
    done = {str(r["cell_id"]) for r in previous if not r.get("error")}
    cells = spec.cells(out)
    todo = [c for c in cells if c.cell_id not in done]
    finished = len(cells) - len(todo)
    if limit is not None:
        if limit < 1:
            raise ValueError(f"limit must be >= 1, got {limit}")
        todo = todo[:limit]
    table.start()
    if spec.text:
        (out / "spec.toml").write_text(spec.text, encoding="utf-8")
    t0 = time.perf_counter()
    ran = 0
    bar = tqdm(total=finished + len(todo), initial=finished, desc=spec.name, unit="run",
               disable=not progress)
    try:
        for row in _rows(todo, workers, scheduler):
            table.add(row)
            ran += 1
            bar.update(1)
            if row.get("error"):
                bar.set_postfix_str(f"{sum(1 for r in table.rows.values() if r.get('error'))}"
                                    " failed")
    finally:
        bar.close()
        seconds = time.perf_counter() - t0
        rows = table.write(c.cell_id for c in cells)
    ids = {c.cell_id for c in cells}
    mine = [r for r in rows if r["cell_id"] in ids]
    figures = draw_figures(spec, mine, out)
    write_summary(spec, mine, out / "summary.csv")
    failed = sum(1 for r in mine if r.get("error"))
    report = StudyReport(out, mine, ran, len(cells) - len(todo), failed, seconds, figures, "")
    report.text = summary_text(spec, report, extra=len(rows) - len(mine))
    return report


def _rows(todo: Sequence[Cell], workers: int | None,
          scheduler: str | None) -> Iterator[dict[str, Any]]:
    """The rows of ``todo`` as they finish: in this process (``workers == 0``) or on Dask."""
    if not todo:
        return
    if workers == 0 and scheduler is None:
        for cell in todo:
            yield run_cell(cell)
        return
    from distributed import as_completed

    with dask_client(workers, scheduler) as client:
        futures = client.map(run_cell, list(todo), key=[f"fepilot-cell-{c.cell_id}"
                                                         for c in todo])
        of = {f.key: c for f, c in zip(futures, todo, strict=True)}
        try:
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # the worker died, or the task could not be sent
                    row = failed_row(of[fut.key], exc)
                fut.release()
                yield row
        finally:
            client.cancel(futures)


def failed_row(cell: Cell, exc: BaseException) -> dict[str, Any]:
    """The row of a cell whose task never returned one."""
    return {**parameters_row(cell), "error": error_text(exc), "elapsed_s": None,
            "worker": None}


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler``, else on a new ``LocalCluster`` of
    ``workers`` single-threaded processes (default: one per core); closed on the way out,
    Ctrl-C included."""
    import logging

    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is not None:
        client = Client(scheduler, timeout=30)
    else:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

