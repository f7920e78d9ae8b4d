"""``fepilot policy`` and ``fepilot train-model`` end to end, in a subprocess."""

import json
import subprocess
import sys

import numpy as np

from fepilot import Controller


def fepilot(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fepilot", *args], capture_output=True,
                          text=True, timeout=120)


def test_policy_json_layout_and_values():
    out = fepilot("policy", "--preset", "full_lap", "--state", "0.03", "-0.1",
                  "--preference", "L", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["M"] == len(data["actions"]) == 107
    probs = np.array([a["prob"] for a in data["actions"]])
    np.testing.assert_allclose(probs.sum(), 1.0, rtol=1e-9)
    np.testing.assert_allclose(data["free_energy"], -np.log(data["Z"]), rtol=1e-9)
    a = data["actions"][0]
    assert set(a) == {"v", "omega", "prob", "log_q_u", "mu_p", "mu_q", "kl", "expected_cost",
                      "action_cost", "loss"}
    best = max(data["actions"], key=lambda r: r["prob"])
    assert data["chosen"] == {"v": best["v"], "omega": best["omega"]}
    want = Controller.from_preset("full_lap").act(np.array([0.03, -0.1]), "L")
    assert (data["chosen"]["v"], data["chosen"]["omega"]) == want


def test_policy_table_and_errors():
    out = fepilot("policy", "--preference", "S")
    assert out.returncode == 0 and "Stop bypasses" in out.stdout
    bad = fepilot("policy", "--set", "gamma_x=1")
    assert bad.returncode == 2 and "unknown parameter 'gamma_x'" in bad.stderr


def test_train_model_reproduces_shipped_file(tmp_path):
    from fepilot.rover.model import default_model_path

    out = fepilot("train-model", "--out", str(tmp_path / "m.npz"))
    assert out.returncode == 0, out.stderr
    # the same regression to rounding (the last bits depend on the machine's BLAS) ...
    with np.load(tmp_path / "m.npz") as ours, np.load(default_model_path()) as shipped:
        assert sorted(ours.files) == sorted(shipped.files)
        for key in shipped.files:
            np.testing.assert_allclose(ours[key], shipped[key], rtol=1e-12, atol=1e-14)
    # ... and the same bytes when trained twice on one machine
    again = fepilot("train-model", "--out", str(tmp_path / "again.npz"))
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "again.npz").read_bytes() == (tmp_path / "m.npz").read_bytes()


def test_train_model_from_logs_learns_a_mismatched_robot(tmp_path):
    """A log of the fixed controller on a robot unlike the unicycle: the model learned from its
    first 70 % predicts the last 30 % better than the nominal unicycle does."""
    from fepilot.experiments.adapt import MISMATCH
    from fepilot.experiments.output import write_log
    from fepilot.experiments.runner import REALISTIC_SENSING, Testbed, run_experiment
    from fepilot.human.scripted import load_scenario
    from fepilot.rover.env_filter import FilteredLaneModel
    from fepilot.rover.env_model import load_environment_model
    from fepilot.rover.model import LinearStateModel

    r = run_experiment(Controller.from_preset("full_lap"), load_scenario("lap"), kind="lap",
                       duration=60.0, seed=11,
                       testbed=Testbed(vehicle=MISMATCH, sensing=REALISTIC_SENSING))
    write_log(r, tmp_path / "log.csv")
    out = fepilot("train-model", "--from", str(tmp_path / "log.csv"), "--out",
                  str(tmp_path / "env_model.npz"), "--generative", str(tmp_path / "q.npz"),
                  "--quiet")
    assert out.returncode == 0, out.stderr
    model = load_environment_model(tmp_path / "env_model.npz")
    assert isinstance(model, FilteredLaneModel)  # the default learner
    assert model.accepted > 200  # transitions learned (the rest: crawling, turning in place)
    lines = {ln.split()[0]: ln for ln in out.stdout.splitlines() if ln.startswith("  ")}
    nominal, learned = (float(w) for w in lines["phi'"].replace("rad,", "").split()[3::2])
    assert learned < 0.8 * nominal, out.stdout
    q = LinearStateModel.load(tmp_path / "q.npz")
    shipped = LinearStateModel.load()  # trained on the nominal unicycle: d phi'/d omega = dt
    assert q.coef[1, 3] < 0.8 * shipped.coef[1, 3]  # the robot turns less: q learns it too
    bad = fepilot("train-model", "--from", str(tmp_path / "missing.csv"), "--out",
                  str(tmp_path / "x.npz"))
    assert bad.returncode != 0 and "missing.csv" in bad.stderr
