"""Parameter studies (``fepilot sweep``): the spec, its cells, rows against the runner itself,
resume, failing cells, a LocalCluster and a real scheduler with two worker processes."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

import fepilot
from fepilot.cli import main
from fepilot.experiments.metrics import compute_metrics, grid_tolerance
from fepilot.experiments.runner import Testbed, run_experiment
from fepilot.experiments.sweep import (
    SweepSpec,
    check_spec,
    run_cell,
    run_study,
    schedule_of,
)
from fepilot.experiments.sweep_spec import METRICS, Cell
from fepilot.experiments.sweep_table import read_csv_rows
from fepilot.human.scripted import load_scenario, pushing_schedule, random_conflicting_schedule
from fepilot.rover.controller import Controller
from fepilot.rover.params import load_preset
from fepilot.sim.vehicle import SensingNoise, VehicleConfig
from tests.support import wait_until

TINY = """
experiment = "lap"
duration = 4
seeds = [0, 1]
[grid]
sigma_v = [0.1, 0.2]
sigma_omega = [1.0, 2.0]
"""
#: Columns that differ from run to run of the same cell (wall time, process).
VOLATILE = ("elapsed_s", "worker")


def spec_of(text: str, tmp: Path | None = None) -> SweepSpec:
    return SweepSpec.from_toml(text, base=tmp or ".")


def stable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The tiny study run in this process (``--workers 0``)."""
    out = tmp_path_factory.mktemp("serial")
    return run_study(spec_of(TINY), out, workers=0, progress=False)


# ---------------------------------------------------------------------- the spec
def test_spec_of_the_tracker_example() -> None:
    s = spec_of(TINY)
    assert s.experiment == "lap" and s.seeds == (0, 1) and s.fixed == {"duration": 4}
    assert s.grid == {"sigma_v": (0.1, 0.2), "sigma_omega": (1.0, 2.0)}
    assert s.swept == ("sigma_v", "sigma_omega") and s.plot_axes == s.swept
    assert s.figures == "none" and s.metrics == ("agreement", "in_lane_fraction", "min_margin_m")


def test_spec_accepts_cli_names_with_dashes_and_a_set_table() -> None:
    s = spec_of("""
        sensing-noise = [0.02, 0.1]
        wheel_noise = 0.0
        speed-gain = 0.8
        [set]
        gamma_d = 3.0
        [grid]
        on-unknown = ["stop", "slow"]
        """)
    assert s.fixed == {"sensing_noise": [0.02, 0.1], "wheel_noise": 0.0, "speed_gain": 0.8,
                       "gamma_d": 3.0}
    assert s.grid == {"on_unknown": ("stop", "slow")}


@pytest.mark.parametrize(("text", "named"), [
    ("sigma_vv = 0.3", "'sigma_vv'"),                         # unknown, with a suggestion
    ("[grid]\nsigam_omega = [1.0]", "'sigam_omega'"),
    ("[random]\nn = 2\nbogus = [0, 1]", "'bogus'"),
    ("[set]\ndelay = 0.1", "'delay'"),                         # [set] is for rover parameters
    ("sensing-noise = [0.0, 0.0]\nsensing_noise = [0.0, 0.0]", "sensing_noise"),
    ("sigma_v = 0.2\n[grid]\nsigma_v = [0.1]", "'sigma_v'"),   # fixed and swept
    ("[grid]\nsigma_v = []", "sigma_v"),
    ("[grid]\nsigma_v = 0.1", "sigma_v"),
    ("[grid]\nsigma_v = [0.1, 0.1]", "sigma_v"),
    ("[grid]\nseeds = [0, 1]", "'seeds'"),
    ("[grid]\nexperiment = ['lap']", "'experiment'"),
    ("[random]\nn = 2\nmetrics = ['laps']", "'metrics' belongs at the top level"),
    ("seeds = 3", "seeds"),
    ("seeds = [0, 0]", "seeds"),
    ("seeds = [0.5]", "seed"),
    ("experiment = 'safety'", "experiment"),
    ("[random]\nn = 3\nsigma_v = [0.3, 0.1]", "sigma_v"),
    ("[random]\nn = 3\nsigma_v = {low = 0.0, high = 1.0, log = true}", "sigma_v"),
    ("[random]\nn = 3\nsigma_v = {low = 0.1, hi = 1.0}", "'hi'"),
    ("[random]\nsigma_v = [0.1, 1.0]", "n"),
    ("metrics = ['speed']", "'speed'"),
    ("axes = ['sigma_v']", "'sigma_v'"),
    ("figures = 'some'", "figures"),
    ("x = [", "not valid TOML"),
])
def test_spec_errors_name_the_key(text: str, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        spec_of(text)


def test_fixed_values_are_checked_before_any_cell_runs(tmp_path: Path) -> None:
    for text, named in (("sigma_v = -1.0", "sigma_v"), ("delay = 'long'", "delay"),
                        ("perception = 'sonar'", "perception"), ("preset = 'nope'", "nope"),
                        ("schedule = 'missing.toml'", "missing.toml")):
        with pytest.raises((ValueError, FileNotFoundError), match=named):
            check_spec(spec_of(text, tmp_path))
    assert not (tmp_path / "results.csv").exists()
    check_spec(spec_of("[grid]\ndelay = ['long', 0.1]\nsigma_v = [-1.0, 0.2]"))  # in the cells


# ---------------------------------------------------------------------- expansion
def test_grid_expansion_counts_and_order() -> None:
    s = spec_of("seeds = [3, 4]\n[grid]\nsigma_v = [0.1, 0.2]\ndelay = [0.0, 0.1, 0.2]")
    cells = s.cells()
    assert len(cells) == len(s) == 2 * 3 * 2
    assert [c.index for c in cells] == list(range(12))
    assert [c.seed for c in cells[:4]] == [3, 4, 3, 4]  # seeds innermost
    combos = {(c.options["sigma_v"], c.options["delay"]) for c in cells}
    assert combos == {(v, d) for v in (0.1, 0.2) for d in (0.0, 0.1, 0.2)}
    assert len({c.cell_id for c in cells}) == 12
    assert [c.cell_id for c in spec_of(s.text).cells()] == [c.cell_id for c in cells]  # stable


def test_random_expansion_draws_in_the_ranges() -> None:
    s = spec_of("""
        seeds = [0, 1, 2]
        [grid]
        schedule = ["lap", "conflicting"]
        [random]
        n = 5
        seed = 7
        sigma_v = [0.05, 0.5]
        sigma_omega = {low = 0.5, high = 8.0, log = true}
        horizon = [1, 3]
        sampler = {choices = ["argmax", "random"]}
        """)
    cells = s.cells()
    assert len(cells) == len(s) == 2 * 5 * 3
    draws = [c.options for c in cells[::3]]
    assert all(0.05 <= d["sigma_v"] <= 0.5 and 0.5 <= d["sigma_omega"] <= 8.0 for d in draws)
    assert all(isinstance(d["horizon"], int) and d["horizon"] in (1, 2, 3) for d in draws)
    assert {d["sampler"] for d in draws} <= {"argmax", "random"}
    # the same draws for every grid combination, and again from the same spec
    assert [d["sigma_v"] for d in draws[:5]] == [d["sigma_v"] for d in draws[5:]]
    assert [c.cell_id for c in spec_of(s.text).cells()] == [c.cell_id for c in cells]
    other = spec_of(s.text.replace("seed = 7", "seed = 8")).cells()
    assert other[0].options["sigma_v"] != cells[0].options["sigma_v"]


# ---------------------------------------------------------------------- rows vs the runner
def _direct(params: dict[str, Any], seed: int, duration: float, schedule: Any = None,
            testbed: Testbed | None = None) -> Any:
    ctrl = Controller(load_preset("full_lap", **params))
    return run_experiment(ctrl, schedule or load_scenario("lap"), kind="lap", duration=duration,
                          seed=seed, testbed=testbed or Testbed())


def _agreement(r: Any) -> float:
    a = r.arrays
    tol_v, tol_w = grid_tolerance(r)
    m = a["preference"] != "none"
    ok = (np.abs(a["chosen_v"] - a["gesture_v"]) <= tol_v) & (
        np.abs(a["chosen_omega"] - a["gesture_omega"]) <= tol_w)
    return float(np.mean(ok[m]))


def test_serial_study_rows_are_the_runner_s_metrics(serial: Any) -> None:
    out = serial.out
    assert serial.ran == 8 and serial.skipped == 0 and serial.failed == 0
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert stable(rows) == stable(serial.rows)
    assert len(rows) == 8 and [r["index"] for r in rows] == list(range(8))
    assert stable(read_csv_rows(out / "results.csv")) == stable(rows)
    for row in rows:
        r = _direct({"sigma_v": row["sigma_v"], "sigma_omega": row["sigma_omega"]},
                    row["seed"], 4.0)
        m = compute_metrics(r)
        for key in ("d_mean", "phi_std", "in_lane_fraction", "lane_departures", "distance_m",
                    "laps", "steps"):
            assert row[key] == m[key], key
        assert row["min_margin_m"] == pytest.approx(0.105 - float(np.max(np.abs(r.path_d))),
                                                    abs=1e-12)
        assert row["agreement"] == pytest.approx(_agreement(r), abs=1e-12)
        assert row["error"] is None and row["preset"] == "full_lap" and row["schedule"] == "lap"
    assert set(METRICS) <= set(rows[0])


def test_serial_study_figures_and_summary(serial: Any) -> None:
    out = serial.out
    assert [p.name for p in serial.figures] == ["sweep.png", "tradeoff.png"]
    for p in serial.figures:
        assert p.read_bytes()[:4] == b"\x89PNG"
    with open(out / "summary.csv", newline="") as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 4 and {s["runs"] for s in summary} == {"2"}
    first = [r["agreement"] for r in serial.rows if r["sigma_v"] == 0.1
             and r["sigma_omega"] == 1.0]
    assert float(summary[0]["agreement_mean"]) == pytest.approx(np.mean(first))
    assert float(summary[0]["agreement_std"]) == pytest.approx(np.std(first))
    assert (out / "spec.toml").read_text() == TINY
    assert "8 cell(s) of lap" in serial.text and "0 failed" in serial.text


def test_cell_options_reach_the_testbed_and_the_schedule_generators() -> None:
    cell = Cell(0, "lap", 3, {"schedule": "pushing", "duration": 6, "delay": 0.1,
                              "sensing_noise": [0.02, 0.1], "wheel_noise": 0.0, "sigma_v": 0.3})
    row = run_cell(cell)
    assert row["error"] is None
    sched = pushing_schedule(np.random.default_rng(10_003), 6.0)
    assert schedule_of("pushing", 3, 6.0) == sched
    tb = Testbed(vehicle=VehicleConfig(wheel_noise_std=0.0, delay=0.1),
                 sensing=SensingNoise(d_std=0.02, phi_std=0.1))
    m = compute_metrics(_direct({"sigma_v": 0.3}, 3, 6.0, sched, tb))
    assert row["d_mean"] == m["d_mean"] and row["in_lane_fraction"] == m["in_lane_fraction"]
    assert row["sensing_noise"] == "[0.02, 0.1]"  # lists are JSON text in the table
    a, b = schedule_of("conflicting", 0, 30.0), schedule_of("conflicting", 1, 30.0)
    assert a == random_conflicting_schedule(np.random.default_rng(10_000), 30.0) and a != b


def test_a_bad_option_value_is_an_error_row_naming_it() -> None:
    row = run_cell(Cell(0, "lap", 0, {"delay": "long", "duration": 2}))
    assert "delay" in row["error"] and "d_mean" not in row and row["seed"] == 0


# ---------------------------------------------------------------------- resume, failures
def test_resume_skips_finished_cells(tmp_path: Path, serial: Any) -> None:
    spec = spec_of(TINY)
    with pytest.raises(ValueError, match="--resume"):
        run_study(spec, serial.out, workers=0, progress=False)
    again = run_study(spec, serial.out, workers=0, resume=True, progress=False)
    assert again.ran == 0 and again.skipped == 8
    assert again.rows == serial.rows  # nothing re-run: the same wall times, the same workers
    # a study cut short: three rows and a torn fourth line in the CSV, no Parquet yet
    out = tmp_path / "cut"
    out.mkdir()
    lines = (serial.out / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:4]) + lines[4][:30])
    done = run_study(spec, out, workers=0, resume=True, progress=False)
    assert done.ran == 5 and done.skipped == 3
    assert stable(done.rows) == stable(serial.rows)
    # one more seed: only its four cells run
    more = run_study(spec_of(TINY.replace("[0, 1]", "[0, 1, 2]")), out, workers=0,
                     resume=True, progress=False)
    assert more.ran == 4 and more.skipped == 8 and len(more.rows) == 12
    assert len(pq.read_table(out / "results.parquet")) == 12


def test_limit_runs_a_trial_that_resume_finishes(tmp_path: Path, serial: Any) -> None:
    spec = spec_of(TINY)
    trial = run_study(spec, tmp_path, workers=0, progress=False, limit=3)
    assert trial.ran == 3 and len(trial.rows) == 3
    rest = run_study(spec, tmp_path, workers=0, resume=True, progress=False)
    assert rest.ran == 5 and rest.skipped == 3
    assert stable(rest.rows) == stable(serial.rows)
    with pytest.raises(ValueError, match="limit"):
        run_study(spec, tmp_path / "x", workers=0, progress=False, limit=0)


def test_a_failing_cell_is_recorded_and_the_study_goes_on(tmp_path: Path) -> None:
    spec = spec_of(TINY.replace("[0.1, 0.2]", "[-1.0, 0.2]"))
    report = run_study(spec, tmp_path, workers=0, progress=False)
    assert report.ran == 8 and report.failed == 4
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    for r in rows:
        if r["sigma_v"] < 0:
            assert "sigma_v" in r["error"] and r["d_mean"] is None
        else:
            assert r["error"] is None and r["in_lane_fraction"] == 1.0
    assert "first failure" in report.text and "sigma_v" in report.text
    assert report.figures  # drawn from the finished cells
    retry = run_study(spec, tmp_path, workers=0, resume=True, progress=False)
    assert retry.ran == 4 and retry.skipped == 4 and retry.failed == 4  # failed cells re-run


def test_an_interrupted_study_keeps_its_rows(tmp_path: Path, serial: Any,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import fepilot.experiments.sweep as sweep

    calls: list[int] = []

    def ctrl_c_on_the_fourth(cell: Cell) -> dict[str, Any]:
        calls.append(cell.index)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return run_cell(cell)

    monkeypatch.setattr(sweep, "run_cell", ctrl_c_on_the_fourth)
    with pytest.raises(KeyboardInterrupt):
        run_study(spec_of(TINY), tmp_path, workers=0, progress=False)
    assert len(read_csv_rows(tmp_path / "results.csv")) == 3
    assert len(pq.read_table(tmp_path / "results.parquet")) == 3  # written on the way out
    monkeypatch.undo()
    done = run_study(spec_of(TINY), tmp_path, workers=0, resume=True, progress=False)
    assert done.ran == 5 and stable(done.rows) == stable(serial.rows)


# ---------------------------------------------------------------------- Dask
@pytest.mark.timeout(300)
def test_local_cluster_with_two_workers_gives_the_serial_rows(tmp_path: Path,
                                                              serial: Any) -> None:
    report = run_study(spec_of(TINY), tmp_path, workers=2, progress=False)
    assert report.ran == 8 and report.failed == 0
    assert stable(report.rows) == stable(serial.rows)
    pids = {r["worker"].rsplit(":", 1)[1] for r in report.rows}
    assert str(os.getpid()) not in pids and 1 <= len(pids) <= 2


def _src_path() -> str:
    return str(Path(fepilot.__file__).resolve().parents[1])


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_real_scheduler_and_two_worker_processes(tmp_path: Path, serial: Any) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [_src_path(), *filter(None, [os.environ.get("PYTHONPATH")])])}
    info = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    log = open(tmp_path / "dask.log", "wb")  # closed in the finally
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(info)], env=env, stdout=log,
            stderr=subprocess.STDOUT))
        assert wait_until(lambda: info.is_file() and info.stat().st_size > 0, timeout=60), \
            "the scheduler did not start"
        time.sleep(0.2)  # the file is written in one go, but give it a moment to close
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                 "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"w{i}", "--local-directory", str(tmp_path / f"w{i}")],
                env=env, stdout=log, stderr=subprocess.STDOUT))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            pids = {str(pid) for pid in client.run(os.getpid).values()}
        assert len(pids) == 2
        spec = tmp_path / "tiny.toml"
        spec.write_text(TINY)
        out = tmp_path / "study"
        code = main(["sweep", str(spec), "--out", str(out), "--scheduler", address, "--quiet"])
        assert code == 0
        rows = pq.read_table(out / "results.parquet").to_pylist()
        assert stable(rows) == stable(serial.rows)
        assert {r["worker"].rsplit(":", 1)[1] for r in rows} <= pids
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


# ---------------------------------------------------------------------- figures, CLI
def test_one_axis_lines_and_random_scatter(tmp_path: Path) -> None:
    one = run_study(spec_of("duration = 2\nseeds = [0, 1]\n[grid]\ndelay = [0.0, 0.2]"),
                    tmp_path / "one", workers=0, progress=False)
    assert [p.name for p in one.figures] == ["sweep.png"]
    rnd = run_study(spec_of("duration = 2\nmetrics = ['lane_departures']\n[random]\nn = 3\n"
                            "sigma_v = [0.1, 0.3]\ngamma_d = [1.0, 7.0]"),
                    tmp_path / "rnd", workers=0, progress=False)
    assert [p.name for p in rnd.figures] == ["sweep.png"] and rnd.ran == 3
    for p in (*one.figures, *rnd.figures):
        assert p.read_bytes()[:4] == b"\x89PNG"


def test_cli_dry_run_errors_and_the_missing_extra(tmp_path: Path, capsys: Any,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    assert main(["sweep", str(spec), "--dry-run"]) == 0
    assert "8 cell(s)" in capsys.readouterr().out
    assert main(["sweep", str(spec), "--workers", "-1"]) == 2
    assert main(["sweep", str(spec), "--workers", "2", "--scheduler", "tcp://x:1"]) == 2
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    capsys.readouterr()
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "pip install 'fepilot[sweep]'" in capsys.readouterr().err
    one = tmp_path / "one.toml"
    one.write_text("duration = 2")
    assert main(["sweep", str(one), "--out", str(tmp_path / "o"), "--workers", "0",
                 "--quiet"]) == 0  # without Dask, in this process
    assert "1 cell(s) of lap" in capsys.readouterr().out
