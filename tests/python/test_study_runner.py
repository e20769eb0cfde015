"""Runner: outputs, resumption, seeding independent of --jobs, failures, config guard.

The trial back-end here is the test double of study_support (the real simulator is exercised in
test_study_e2e.py)."""
import json
import os

import pandas as pd
import pytest

import rgc
from rgc.study import config, runner

from study_support import config_rejecting_trial, failing_trial, synthetic_participants, synthetic_trial

SMALL = {"study": {"participants": 2, "conditions": ["baseline", "adaptive"], "regimes": [[0, 0], [1, 1]],
                   "ablations": []}}


def run(out, jobs=1, raw=SMALL, trial_fn=synthetic_trial, analyze=True):
    return runner.run_study(config.resolve(raw), str(out), jobs=jobs, trial_fn=trial_fn,
                            participants_fn=synthetic_participants, progress=False, analyze=analyze)


def test_outputs(tmp_path):
    m = run(tmp_path)
    assert m["trials"] == 2 * 2 * 2 and m["trials_run"] == 8 and m["failed"] == []
    for name in ("config.toml", "manifest.json", "participants.json", "metrics.csv", "tables.md",
                 "tables.csv", "hypotheses.json", "report.html"):
        assert (tmp_path / name).is_file(), name
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["rgc_version"] == rgc.__version__ and manifest["seed"] == 0 and "wall_s" in manifest
    assert set(manifest["condition_order"]) == {"p01", "p02"}
    info = json.loads((tmp_path / "trials" / "p01_adaptive_P1V1_t0" / "trial.json").read_text())
    assert info["status"] == "finished" and info["participant"] == "p01" and info["condition"] == "adaptive"
    assert (info["P"], info["V"], info["trial"]) == (1, 1, 0) and info["completed"] is True
    assert info["backend"] == "synthetic"  # what the back-end wrote is kept
    assert info["config_trial"]["participant"] == 0
    metrics = pd.read_csv(tmp_path / "metrics.csv")
    assert list(metrics.columns) == ["participant", "condition", "P", "V", "trial", "metric", "value"]
    assert set(metrics.metric) >= {"position_error", "velocity_error", "smoothness", "completion_time",
                                   "median_force", "speaking_frequency", "instr_encour_ratio"}
    figs = os.listdir(tmp_path / "figures")
    assert "study2_controllers.png" in figs and "timeline_adaptive_P0V0.png" in figs
    html = (tmp_path / "report.html").read_text()
    assert 'src="figures/study2_controllers.png"' in html and "H2" in html and "Table 2" in html


def test_resume_keeps_finished_and_reruns_interrupted(tmp_path):
    run(tmp_path, analyze=False)
    done = tmp_path / "trials" / "p01_baseline_P0V0_t0" / "trial.json"
    cut = tmp_path / "trials" / "p02_adaptive_P1V1_t0"
    mtime = done.stat().st_mtime_ns
    os.remove(cut / "trial.json")  # as if killed before the trial finished
    m = run(tmp_path, analyze=False)
    assert m["trials_reused"] == 7 and m["trials_run"] == 1
    assert done.stat().st_mtime_ns == mtime
    assert json.loads((cut / "trial.json").read_text())["status"] == "finished"


def test_results_do_not_depend_on_jobs(tmp_path):
    run(tmp_path / "one", jobs=1)
    run(tmp_path / "two", jobs=2)
    a = pd.read_csv(tmp_path / "one" / "metrics.csv")
    b = pd.read_csv(tmp_path / "two" / "metrics.csv")
    pd.testing.assert_frame_equal(a, b)
    seeds = lambda d: {n: json.loads((d / "trials" / n / "trial.json").read_text())["seed"]  # noqa: E731
                       for n in os.listdir(d / "trials")}
    assert seeds(tmp_path / "one") == seeds(tmp_path / "two")


def test_failures_are_reported_and_retried(tmp_path):
    m = run(tmp_path, trial_fn=failing_trial, analyze=False)
    assert len(m["failed"]) == 8 and "boom" in m["failed"][0]["error"]
    m = run(tmp_path, analyze=False)
    assert m["trials_run"] == 8 and m["failed"] == []


def test_refuses_a_folder_of_another_study(tmp_path):
    run(tmp_path, analyze=False)
    other = {"study": dict(SMALL["study"], seed=5)}
    with pytest.raises(rgc.ConfigError, match="different configuration"):
        run(tmp_path, raw=other, analyze=False)


def test_a_config_the_simulator_rejects_stops_the_study(tmp_path):
    with pytest.raises(rgc.ConfigError, match="sim.bogus"):
        run(tmp_path, trial_fn=config_rejecting_trial, analyze=False)
    assert os.listdir(tmp_path / "trials") == []


def test_calibration_fits_the_features_the_controller_uses():
    # Before: a `defaults = "prototype"` study was calibrated for the paper's [e; ed] features and
    # so ran the prototype with them. The features now come from the controller as it loads.
    pytest.importorskip("rgc.config")
    assert runner.estimator_features({}) == "error_vector"
    assert runner.estimator_features({"defaults": "prototype"}) == "log_norms"
    assert runner.estimator_features({"defaults": "prototype", "estimator": {"features": "error_vector"}}) == \
        "error_vector"
