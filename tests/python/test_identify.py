"""rgc.identify: recovery of known parameters from synthetic recordings, bad input, CLI.

The data sets come from rgc.identify.synthetic: the very model of App. A with known parameters
and measurement noise. Oracles: the known parameters, the generator's noise-free signals and the
known transition probabilities (compared as probabilities, since softmax logits are identified
only up to a constant per row).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import rgc
from rgc.identify import DataError, IdentificationOptions, identify, load_dataset, params_dict
from rgc.identify import synthetic as sy
from rgc.identify.data import Trial, write_manifest
from rgc.identify.fits import fit_transitions, transition_probabilities
from rgc.identify.reference import SplineReference, has_from_cycles
from rgc.identify.signals import FilterOptions, kinematics

REPO = Path(__file__).resolve().parents[2]

# Known transition parameters with a strong input dependence (rgc state order, rows X_{t-1}), so
# that a fit ignoring |U_p|, |U_v| fails the 0.05 tolerance (checked below).
_rng = np.random.default_rng(7)
TRUE_A = _rng.normal(0.0, 1.0, (4, 4))
TRUE_B = _rng.normal(0.0, 3.0, (4, 4))
TRUE_C = 4.0 * np.eye(4)


def _params(**kw) -> sy.SyntheticParams:
    base = dict(a=TRUE_A, b=TRUE_B, c=TRUE_C, combined_trials=6, combined_duration_s=40.0, pd_trials=4,
                reference_trials=1)
    base.update(kw)
    return sy.SyntheticParams(**base)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("synthetic")
    truth = sy.generate(str(out), _params(), seed=5)
    return out, truth


@pytest.fixture(scope="module")
def identified(generated):
    """Identification with the true path given (A.1 is tested on its own below)."""
    out, truth = generated
    return identify(str(out), IdentificationOptions(reference=truth.reference))


def _rel(a, b):
    return abs(a - b) / abs(b)


def test_damping_B_recovered_within_5_percent(identified):
    assert _rel(identified.B, 17.7) < 0.05
    assert identified.damping.r2 > 0.9  # noise is small; R^2 is reported, and it is meaningful


@pytest.mark.parametrize("name,true", [("K_p", 18.8), ("B_p", 11.4), ("K_v", 5.64), ("B_v", 4.78)])
def test_pd_gains_recovered_within_5_percent(identified, name, true):
    assert _rel(getattr(identified, name), true) < 0.05


def _populated_grid(tr, row, bins=8, min_count=30):
    """Cell centres of a |U_p| x |U_v| grid (1st-99th percentiles of the row's inputs) that hold at
    least min_count samples of the row: where the data can identify the probabilities."""
    u = tr.inputs[tr.prev == row]
    ue = np.linspace(*np.percentile(u[:, 0], [1, 99]), bins + 1)
    ve = np.linspace(*np.percentile(u[:, 1], [1, 99]), bins + 1)
    H, _, _ = np.histogram2d(u[:, 0], u[:, 1], [ue, ve])
    U, V = np.meshgrid(0.5 * (ue[1:] + ue[:-1]), 0.5 * (ve[1:] + ve[:-1]), indexing="ij")
    ok = H >= min_count
    return U[ok], V[ok]


def test_transition_probabilities_recovered_within_0_05(identified):
    tr = identified.transitions
    assert tr.counts.sum() > 20000
    worst_range = 0.0
    for i in range(4):
        up, uv = _populated_grid(tr, i)
        assert len(up) >= 10, f"row {i}: too few populated grid cells"
        P_fit = tr.probabilities(up, uv)[:, i, :]
        P_true = transition_probabilities(TRUE_A, TRUE_B, TRUE_C, up, uv)[:, i, :]
        np.testing.assert_array_less(np.abs(P_fit - P_true), 0.05)
        np.testing.assert_allclose(P_fit.sum(axis=1), 1.0, atol=1e-12)
        worst_range = max(worst_range, float((P_true.max(axis=0) - P_true.min(axis=0)).max()))
    # The inputs matter: over the populated grid some true probability varies by more than 0.1,
    # so a model without |U_p|, |U_v| would be off by more than 0.05 somewhere.
    assert worst_range > 0.1


def test_transition_fit_without_inputs_would_fail(identified):
    """Teeth of the tolerance: the same data fitted with the inputs zeroed misses by > 0.05."""
    tr = identified.transitions
    null = fit_transitions(tr.prev, tr.nxt, np.zeros(len(tr.prev)), np.zeros(len(tr.prev)))
    worst = 0.0
    for i in range(4):
        up, uv = _populated_grid(tr, i)
        P_null = null.probabilities(np.zeros_like(up), np.zeros_like(uv))[:, i, :]
        P_true = transition_probabilities(TRUE_A, TRUE_B, TRUE_C, up, uv)[:, i, :]
        worst = max(worst, float(np.abs(P_null - P_true).max()))
    assert worst > 0.05


def test_transition_ml_matches_numpy_likelihood(identified):
    """The reported log-likelihood is the cross-entropy of Eq. (62) evaluated directly."""
    tr = identified.transitions
    P = transition_probabilities(tr.a, tr.b, tr.c, tr.inputs[:, 0], tr.inputs[:, 1])
    ll = np.log(P[np.arange(len(tr.prev)), tr.prev, tr.nxt])
    for i in range(4):
        assert np.isclose(ll[tr.prev == i].sum(), tr.log_likelihood[i], rtol=1e-9)
    assert np.all(tr.log_likelihood >= tr.null_log_likelihood - 1e-6)  # ML nests the constant model


def test_observation_model_matches_the_generators_errors(generated, identified):
    """Eq. (64) on the identified e, ed against mean/covariance of the generator's noise-free
    [e; ed] under the true labels (on all samples; the fit drops 0.5 s at the trial ends)."""
    _, truth = generated
    z = np.vstack([np.hstack([c.e, c.ed]) for c in truth.combined])
    state = np.concatenate([c.state for c in truth.combined])
    ob = identified.observations
    for i in range(4):
        zi = z[state == i]
        # means: 1 mm and 1 mm/s; covariances: 5 % (Frobenius)
        np.testing.assert_allclose(ob.mean[i], zi.mean(axis=0), atol=1e-3)
        C = np.cov(zi, rowvar=False)
        assert np.linalg.norm(ob.covariance[i] - C) / np.linalg.norm(C) < 0.05
        np.testing.assert_array_equal(ob.covariance[i], ob.covariance[i].T)


def test_log_norm_features(generated):
    out, truth = generated
    res = identify(str(out), IdentificationOptions(reference=truth.reference, features="log_norms"))
    ob = res.observations
    assert ob.mean.shape == (4, 3) and ob.covariance.shape == (4, 3, 3)
    z = np.vstack([np.log(np.column_stack([np.linalg.norm(c.e, axis=1), np.linalg.norm(c.ed, axis=1)]))
                   for c in truth.combined])
    state = np.concatenate([c.state for c in truth.combined])
    for i in range(4):
        np.testing.assert_allclose(ob.mean[i, :2], z[state == i].mean(axis=0), atol=0.05)
    d = params_dict(res)
    assert d["estimator"]["features"] == "log_norms" and len(d["estimator"]["mean"][0]) == 3


# ----------------------------------------------------------------------------- A.1

needs_from_cycles = pytest.mark.skipif(not has_from_cycles(), reason="rgc.ReferenceTrajectory.from_cycles not in this build")


def _max_distance(curve_a, curve_b, n=400):
    """Largest distance from samples of curve_a to curve_b (projection on b's spline)."""
    s = np.linspace(0.0, curve_a.duration, n)
    pts = np.asarray(curve_a.evaluate_many(s)[0])
    from rgc.identify.reference import project_series

    _, proj, _ = project_series(curve_b, pts)
    return float(np.linalg.norm(pts - proj, axis=1).max())


@needs_from_cycles
def test_reference_from_cycles_recovers_the_shared_path(tmp_path, reference_csv):
    """A.1 through rgc.ReferenceTrajectory.from_cycles on noisy demonstrations of the real
    recorded path: within 3 mm of it everywhere, and its duration within 5 %."""
    # No pause between the cycles: A.1 counts a cycle from neutral to neutral, so pauses would add
    # to S (half the mean pause); the tempo of each cycle varies by 8 % (std).
    p = _params(path=sy.load_path_csv(str(reference_csv)), reference_trials=2, pd_trials=0, combined_trials=0,
                reference_rest_s=(0.0, 0.0))
    truth = sy.generate(str(tmp_path), p, seed=11)
    from rgc.identify.reference import fit_reference

    ds = load_dataset(str(tmp_path))
    kins = [(tr.path, kinematics(tr, FilterOptions())) for tr in ds.of("reference")]
    gamma = fit_reference([(n, k.t, k.x) for n, k in kins])
    assert _rel(gamma.duration, truth.reference.duration) < 0.05
    assert _max_distance(truth.reference, gamma) < 0.003
    assert _max_distance(gamma, truth.reference) < 0.003


@needs_from_cycles
def test_full_pipeline_with_A1(generated):
    out, truth = generated
    res = identify(str(out))
    # These demonstrations pause 0.3-0.8 s at the neutral pose between cycles; A.1 averages the
    # cycles in normalized time, so pauses of different length misalign the phases a little.
    s = np.linspace(0.0, truth.reference.duration, 400)
    pts = np.asarray(truth.reference.evaluate_many(s)[0])
    from rgc.identify.reference import project_series

    d = np.linalg.norm(pts - project_series(res.reference, pts)[1], axis=1)
    print("A.1 distance to the true path: max %.2f mm, rms %.2f mm" % (1e3 * d.max(), 1e3 * np.sqrt((d**2).mean())))
    assert d.max() < 0.01 and np.sqrt((d**2).mean()) < 0.005
    for name, true in (("B", 17.7), ("K_p", 18.8), ("B_p", 11.4), ("K_v", 5.64), ("B_v", 4.78)):
        print(name, getattr(res, name))
        assert _rel(getattr(res, name), true) < 0.05, name
    assert res.reference_rms_m < 0.005


# ----------------------------------------------------------------------------- signals

def test_filter_and_differentiation_match_closed_form():
    """A smooth motion with noise: filtered derivatives against the analytic ones."""
    rate = 100.0
    t = np.arange(0, 20, 1 / rate)
    w = 2 * np.pi * 0.4
    x = np.column_stack([0.1 * np.sin(w * t), 0.05 * np.cos(w * t), 0.02 * t])
    rng = np.random.default_rng(0)
    tr = Trial("sine.csv", "reference", t, x + rng.normal(0, 1e-4, x.shape), np.zeros_like(x))
    k = kinematics(tr, FilterOptions()).trimmed(0.5)
    tt = k.t
    xd = np.column_stack([0.1 * w * np.cos(w * tt), -0.05 * w * np.sin(w * tt), 0.02 + 0 * tt])
    xdd = np.column_stack([-0.1 * w * w * np.sin(w * tt), -0.05 * w * w * np.cos(w * tt), 0 * tt])
    assert np.abs(k.xd - xd).max() < 0.003   # [m/s], of a 0.025 m/s signal
    assert np.abs(k.xdd - xdd).max() < 0.1  # [m/s^2], of a 0.63 m/s^2 signal
    assert np.sqrt(((k.xdd - xdd) ** 2).mean()) < 0.03
    # Without the filter the noise would dominate the acceleration:
    raw = np.gradient(np.gradient(tr.x, t, axis=0), t, axis=0)
    assert np.abs(raw - np.column_stack([-0.1 * w * w * np.sin(w * t), -0.05 * w * w * np.cos(w * t), 0 * t])).max() > 0.2


def test_nonuniform_sampling_is_resampled():
    t = np.cumsum(np.r_[0.0, np.where(np.arange(999) % 7 == 0, 0.015, 0.01)])
    x = np.column_stack([np.sin(t), np.cos(t), t])
    k = kinematics(Trial("j.csv", "reference", t, x, np.zeros_like(x)), FilterOptions())
    assert np.allclose(np.diff(k.t), np.diff(k.t)[0])
    m = (k.t > 1) & (k.t < k.t[-1] - 1)
    assert np.abs(k.xd[m, 0] - np.cos(k.t[m])).max() < 1e-3


def test_filter_options_are_checked():
    t = np.arange(0, 5, 0.01)
    x = np.zeros((len(t), 3))
    with pytest.raises(DataError, match="Nyquist"):
        kinematics(Trial("a.csv", "reference", t, x, x), FilterOptions(cutoff_hz=60.0))
    with pytest.raises(DataError, match="too short"):
        kinematics(Trial("b.csv", "reference", t[:10], x[:10], x[:10]), FilterOptions())


# ----------------------------------------------------------------------------- malformed input

def _good_rows(n=50, annotated=False):
    t = np.arange(n) * 0.01
    x = np.column_stack([t, t, t])
    rows = [["t", "x", "y", "z", "fx", "fy", "fz"] + (["P", "V"] if annotated else [])]
    for k in range(n):
        rows.append([f"{t[k]:.2f}", *(f"{v:.3f}" for v in x[k]), "0", "0", "0"] + (["1", "0"] if annotated else []))
    return rows


def _write(path: Path, rows):
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")


def _dataset(tmp_path: Path, rows, condition="reference", name="trial.csv"):
    _write(tmp_path / name, rows)
    write_manifest(str(tmp_path), [(name, condition)])
    return tmp_path


def _mutate(rows, row, col, value):
    rows = [list(r) for r in rows]
    rows[row][rows[0].index(col)] = value
    return rows


@pytest.mark.parametrize("case,mutate,condition,pattern", [
    ("missing column", lambda r: [x[:3] + x[4:] for x in r], "reference", r"trial\.csv.*missing column\(s\) z"),
    ("non-monotonic time", lambda r: _mutate(r, 12, "t", "0.05"), "reference", r"trial\.csv: row 12 \(line 13\).*does not increase"),
    ("repeated time", lambda r: _mutate(r, 7, "t", r[6][0]), "reference", r"trial\.csv: row 7 \(line 8\).*does not increase"),
    ("NaN", lambda r: _mutate(r, 20, "fy", "nan"), "reference", r"trial\.csv: row 20 \(line 21\): column fy.*not finite"),
    ("not a number", lambda r: _mutate(r, 3, "x", "abc"), "reference", r"trial\.csv: row 3 \(line 4\): column x: not a number"),
    ("missing annotation", lambda r: r, "combined", r"trial\.csv.*missing annotation column\(s\) P, V"),
])
def test_malformed_trials_name_file_and_row(tmp_path, case, mutate, condition, pattern):
    root = _dataset(tmp_path, mutate(_good_rows()), condition)
    with pytest.raises(DataError, match=pattern):
        load_dataset(str(root))


def test_bad_annotation_value_names_row(tmp_path):
    rows = _mutate(_good_rows(annotated=True), 9, "V", "2")
    with pytest.raises(DataError, match=r"trial\.csv: row 9 \(line 10\): column V: '2' is not 0 or 1"):
        load_dataset(str(_dataset(tmp_path, rows, "combined")))


def test_unknown_condition_names_manifest_row(tmp_path):
    _write(tmp_path / "a.csv", _good_rows())
    (tmp_path / "manifest.csv").write_text("file,condition\na.csv,reference\na.csv,physical\n")
    with pytest.raises(DataError, match=r"manifest\.csv: row 2 \(line 3\): unknown condition 'physical' for a\.csv"):
        load_dataset(str(tmp_path))


def test_missing_trial_file_names_manifest_row(tmp_path):
    (tmp_path / "manifest.csv").write_text("file,condition\nnothere.csv,verbal_only\n")
    with pytest.raises(DataError, match=r"manifest\.csv: row 1 \(line 2\): trial file nothere\.csv not found"):
        load_dataset(str(tmp_path))


def test_missing_manifest_and_missing_condition(tmp_path):
    with pytest.raises(DataError, match="manifest not found"):
        load_dataset(str(tmp_path))
    _dataset(tmp_path, _good_rows(200), "reference")
    with pytest.raises(DataError, match="no physical_only trials"):
        identify(str(tmp_path))


def test_data_error_is_an_rgc_error():
    assert issubclass(DataError, rgc.Error)


# ----------------------------------------------------------------------------- CLI

@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A small data set for the CLI (all conditions, every state visited) and its true path."""
    out = tmp_path_factory.mktemp("small")
    truth = sy.generate(str(out), _params(combined_trials=2, combined_duration_s=25.0, pd_trials=2,
                                          cycles_per_reference_trial=4), seed=2)
    path_csv = out / "path.csv"
    s = np.linspace(0, truth.reference.duration, 501)
    pts = truth.reference.evaluate_many(s)[0]
    path_csv.write_text("t,p_x,p_y,p_z\n" + "".join(f"{a},{b[0]},{b[1]},{b[2]}\n" for a, b in zip(s, pts)))
    # The path CSV is not a trial: the manifest does not list it.
    return out, path_csv


def _check_toml(path: Path):
    with open(path, "rb") as fh:
        d = tomllib.load(fh)
    assert d["mode"] == "adaptive"
    for key in ("M", "B"):
        assert d["admittance"][key] > 0
    for key in ("K_p", "B_p", "K_v", "B_v"):
        assert d["gains"][key] > 0
    est = d["estimator"]
    assert np.array(est["a"]).shape == (4, 4) and np.array(est["c"]).shape == (4, 4)
    assert np.array(est["mean"]).shape == (4, 6) and np.array(est["covariance"]).shape == (4, 6, 6)
    ident = d["identification"]
    for key in ("B_r2", "K_p_B_p_r2", "K_v_B_v_r2", "reference_r2"):
        assert -1.0 <= ident[key] <= 1.0
    assert len(ident["transition_log_likelihood"]) == 4 and len(ident["observation_log_likelihood"]) == 4
    return d


def _loader():
    config = getattr(rgc, "config", None)
    if config is None:
        try:
            import rgc.config as config  # noqa: F811
        except ImportError:
            return None
    return getattr(config, "load_controller_params", None)


def test_cli_main_end_to_end(small, tmp_path, capsys):
    from rgc.cli import main

    data, path_csv = small
    out = tmp_path / "params.toml"
    figs = tmp_path / "figs"
    argv = ["identify", str(data), "--out", str(out), "--figures", str(figs), "--reference", str(path_csv)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "B (Eq. 53)" in captured.out and "identify: A.4" in captured.err
    d = _check_toml(out)
    assert _rel(d["gains"]["K_p"], 18.8) < 0.1  # a small data set, still close
    names = sorted(os.listdir(figs))
    for n in ("fig20_damping_scatter.png", "fig21_damping_timeseries.png", "fig22_verbal_fit.png",
              "fig23_physical_fit.png", "fig24_transitions.png", "fig25_observation_e.png",
              "fig26_observation_ed.png", "fig27_observation_2d.png", "fig18_reference.png"):
        assert n in names and (figs / n).stat().st_size > 10000
        assert (figs / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    try:  # `rgc-study run --params F` reads it through the study config
        from rgc.study import config as study_config
    except ImportError:
        study_config = None
    if study_config is not None:
        cfg = study_config.load(params=str(out))
        assert cfg["controller"]["gains"]["K_p"] == d["gains"]["K_p"]
    load = _loader()
    if load is None:
        pytest.skip("rgc.config.load_controller_params is not in this build (branch core-ctrl)")
    params = load(str(out))
    assert params is not None


def test_cli_subprocess(small, tmp_path):
    data, path_csv = small
    out = tmp_path / "p.toml"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "python"), *sys.path])
    cmd = [sys.executable, "-m", "rgc.cli", "identify", str(data), "--out", str(out), "--reference", str(path_csv),
           "--features", "log_norms", "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # --quiet
    d = tomllib.loads(out.read_text())
    assert np.array(d["estimator"]["mean"]).shape == (4, 3)
    assert d["estimator"]["features"] == "log_norms"
    # A user mistake: one line on stderr, exit 2.
    bad = subprocess.run([sys.executable, "-m", "rgc.cli", "identify", str(tmp_path / "nope"), "--out", str(out)],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("error:") and "nope" in bad.stderr


def test_cli_user_mistakes_exit_2(small, tmp_path, capsys):
    from rgc.cli import main

    data, _ = small
    out = tmp_path / "p.toml"
    assert main(["identify", str(data), "--out", str(out), "--features", "bogus"]) == 2
    assert main(["identify", str(data), "--out", str(tmp_path / "no" / "p.toml")]) == 2
    assert main(["identify", str(data), "--out", str(out), "--cutoff", "80"]) == 2
    bad = tmp_path / "bad"
    bad.mkdir()
    _dataset(bad, _mutate(_good_rows(), 4, "t", "0"), "reference")
    assert main(["identify", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "does not exist" in err and "Nyquist" in err
    assert "trial.csv: row 4 (line 5)" in err
    assert "Traceback" not in err
