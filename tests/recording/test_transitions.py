"""Transitions read back from logs: the same from log.csv and from MCAP, gaps respected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fepilot import Controller
from fepilot.experiments.output import write_log, write_mcap
from fepilot.experiments.runner import run_experiment
from fepilot.human.scripted import load_scenario
from fepilot.recording.csvlog import RunLog
from fepilot.recording.transitions import read_transitions


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    r = run_experiment(Controller.from_preset("full_lap"), load_scenario("lap"), kind="lap",
                       duration=6.0, seed=3)
    write_log(r, out / "log.csv")
    write_mcap(r, out / "run.mcap", images=False)
    return out


def test_csv_transitions_pair_consecutive_steps(run_dir: Path) -> None:
    from fepilot.recording.csvlog import read_log

    log = read_log(run_dir / "log.csv")
    tr = read_transitions([run_dir / "log.csv"], history=3)
    assert len(tr) == len(log["time"]) - 1 and tr.dt == pytest.approx(0.2)
    np.testing.assert_array_equal(tr.x[1:], tr.x_next[:-1])  # a chain of poses
    u = np.c_[log["chosen_v"], log["chosen_omega"]]
    np.testing.assert_array_equal(tr.u, u[:-1])
    np.testing.assert_array_equal(tr.u_hist[5, 0], u[4])  # most recent first
    np.testing.assert_array_equal(tr.u_hist[5, 2], u[2])
    np.testing.assert_array_equal(tr.u_hist[0], np.zeros((3, 2)))  # at rest before the start
    np.testing.assert_array_equal(tr.u_hist[1, 1:], np.zeros((2, 2)))
    np.testing.assert_array_equal(tr.kappa, np.nan_to_num(log["curvature"][:-1]))


def test_mcap_gives_the_csv_transitions(run_dir: Path) -> None:
    a = read_transitions([run_dir / "log.csv"])
    b = read_transitions([run_dir / "run.mcap"])
    assert len(a) == len(b)
    np.testing.assert_allclose(b.x, a.x)
    np.testing.assert_allclose(b.u, a.u)
    np.testing.assert_allclose(b.u_hist, a.u_hist)
    np.testing.assert_allclose(b.x_next, a.x_next)


def test_gaps_unknown_poses_and_episodes_break_the_chain(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    with RunLog(path, extra_columns=("known", "episode", "halt")) as log:
        for k in range(10):
            t = 0.2 * k + (1.0 if k >= 7 else 0.0)  # a missing second before step 7
            log.write(time=t, step=k, d=0.01 * k, phi=0.0, chosen_v=0.1, chosen_omega=0.5,
                      known=0 if k == 3 else 1, episode=1 if k >= 5 else 0, halt=0)
    tr = read_transitions([path], history=2)
    starts = sorted(round(float(x), 3) for x in tr.x[:, 0])
    assert starts == [0.0, 0.01, 0.05, 0.07, 0.08]  # 0->1, 1->2, 5->6, 7->8, 8->9
    i5 = starts.index(0.05)
    np.testing.assert_array_equal(tr.u_hist[np.argsort(tr.x[:, 0])][i5], np.zeros((2, 2)))


def test_bad_logs_are_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.csv"):
        read_transitions([tmp_path / "nope.csv"])
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"not a fepilot log\.csv"):
        read_transitions([bad])
    txt = tmp_path / "x.txt"
    txt.write_text("")
    with pytest.raises(ValueError, match=r"log\.csv or an \.mcap"):
        read_transitions([txt])
