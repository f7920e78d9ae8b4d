"""fepilot experiment trust: the outputs it promises, and trust moving the right way."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fepilot.cli import main
from fepilot.experiments.trust import VARIANTS, TrustSpec, run_trust


@pytest.fixture(scope="module")
def trust_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("trust")
    res = run_trust(TrustSpec(seeds=(3, 4), duration=30.0), out, progress=False)
    return out, res


def test_every_variant_writes_its_folder(trust_run: tuple[Path, dict]) -> None:
    out, res = trust_run
    assert (out / "trust.png").stat().st_size > 10_000
    for name, _, _ in VARIANTS:
        folder = out / name
        m = json.loads((folder / "metrics.json").read_text())
        assert m == json.loads(json.dumps(res["variants"][name]))
        for key in ("d_mean", "in_lane_fraction", "total_lane_departures", "min_margin_m",
                    "runs_with_departure", "per_run"):
            assert key in m, key
        for op in ("cooperative", "adversarial"):
            o = m["operators"][op]
            for key in ("sigma_v_end", "sigma_omega_end", "weight_end", "agreement"):
                assert o[key] is not None, (name, op, key)
        for png in ("trust.png", "lane_pose.png", "agreement.png"):
            assert (folder / png).stat().st_size > 10_000


def test_fixed_trust_keeps_the_preset(trust_run: tuple[Path, dict]) -> None:
    _, res = trust_run
    for name in ("fixed", "weak-fixed"):
        for o in res["variants"][name]["operators"].values():
            assert (o["sigma_v_end"], o["sigma_omega_end"], o["weight_end"]) == (0.2, 2.0, 0.5)


def test_learned_trust_sides_with_the_cooperative_operator(trust_run: tuple[Path, dict]) -> None:
    """The adversary's pushes conflict with the lane-keeping cost: a wider sigma_omega and a
    smaller weight than the operator asking for Forward, every seed."""
    _, res = trust_run
    for run in res["variants"]["learned"]["per_run"]:
        coop, adv = run["operators"]["cooperative"], run["operators"]["adversarial"]
        assert adv["sigma_omega_end"] > coop["sigma_omega_end"]
        assert adv["weight_end"] < coop["weight_end"]
        assert adv["weight_end"] + coop["weight_end"] == pytest.approx(1.0)
        assert adv["weight_end"] >= 0.05 - 1e-12  # the configured floor


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t"
    assert main(["experiment", "trust", "--runs", "1", "--duration", "6", "--quiet",
                 "--out", str(out), "--set", "pooling=arithmetic"]) == 0
    text = capsys.readouterr().out
    assert "weak-learned" in text and "adversarial" in text
    assert json.loads((out / "learned" / "metrics.json").read_text())["pooling"] == "arithmetic"
    assert np.isfinite(json.loads((out / "fixed" / "metrics.json").read_text())["d_mean"]["mean"])
    assert main(["experiment", "trust", "--runs", "1", "--duration", "2", "--quiet",
                 "--out", str(out), "--set", "sigma_v=0.3"]) == 2
    assert "only --set pooling" in capsys.readouterr().err
