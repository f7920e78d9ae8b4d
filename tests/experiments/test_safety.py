"""The safety experiment: its pushing operator and its outputs; the CBF keeps every run on the
lane where the weakened soft barrier lets some go."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fepilot.experiments.safety import VARIANTS, SafetySpec, run_safety
from fepilot.human.scripted import pushing_schedule
from fepilot.rover.preferences import Preference


def test_pushing_operator_alternates_bursts_and_forward() -> None:
    s = pushing_schedule(np.random.default_rng(0), 30.0)
    prefs = list(s.preferences)
    assert prefs[1::2] == [Preference.FORWARD] * len(prefs[1::2])
    assert set(prefs[0::2]) <= {Preference.LEFT, Preference.RIGHT}
    bursts = np.diff(np.array(s.times))[0::2]
    assert np.all((bursts >= 0.4 - 1e-9) & (bursts <= 0.8 + 1e-9))


def test_safety_experiment_outputs_and_the_cbf_holds(tmp_path: Path) -> None:
    m = run_safety(SafetySpec(seeds=(0, 1, 2, 3), duration=40.0), tmp_path, progress=False)
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert set(data["variants"]) == {name for name, _ in VARIANTS}
    assert (tmp_path / "safety.png").read_bytes()[:4] == b"\x89PNG"
    for name in ("cbf-paper", "both-paper", "cbf-weak", "both-weak"):
        s = data["variants"][name]["summary"]
        assert s["runs_with_departure"] == 0 and s["min_margin_m"] > 0
    assert data["variants"]["soft-weak"]["summary"]["runs_with_departure"] > 0
    assert "cbf-weak" in m["text"]
