"""The whole identification of App. A: data set -> parameters + goodness of fit."""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import fits
from .data import DataError, Dataset, load_dataset
from .reference import fit_reference, project_series, tracking_errors, trim_rest
from .signals import FilterOptions, Kinematics, hold_labels, interp_columns, kinematics

FEATURES = ("error_vector", "log_norms")


@dataclass
class IdentificationOptions:
    """Choices of the identification (defaults as in the paper, with reasons in docs/identify.md)."""

    mass_kg: float = 2.0                 #: M [kg], measured beforehand (Eq. 51)
    filter: FilterOptions = field(default_factory=FilterOptions)
    features: str = "error_vector"       #: "error_vector" (Eq. 15) | "log_norms" (prototype)
    transition_dt_s: float = 0.01        #: [s] step the transitions are fitted at (the filter's 100 Hz)
    samples_per_cycle: int = 1000        #: N of A.1
    end_tolerance_s: float = 0.1         #: [s] pass turn tolerance in s* (controller's PassTracker)
    end_tolerance_m: float = 0.005       #: [m] pass turn tolerance in distance to the end (PassRule)
    ridge: float = 1e-7                  #: ridge of the transition regressions (gauge fixing only)
    reference: object | None = None      #: a given gamma (skips A.1), e.g. ReferenceTrajectory.from_csv
    progress: Callable[[str], None] | None = None  #: receives progress messages

    def validate(self) -> None:
        if not self.mass_kg > 0:
            raise DataError(f"options: mass M must be > 0 kg, got {self.mass_kg}")
        if self.features not in FEATURES:
            raise DataError(f"options: features must be one of {', '.join(FEATURES)}, got {self.features!r}")
        if not self.transition_dt_s > 0:
            raise DataError(f"options: transition step must be > 0 s, got {self.transition_dt_s}")


@dataclass
class TrialErrors:
    """A trial's kinematics with its tracking errors against the identified reference."""

    name: str
    condition: str
    kin: Kinematics
    e: np.ndarray   #: (N, 3) [m]
    ed: np.ndarray  #: (N, 3) [m/s]
    s: np.ndarray   #: (N,) s* [s]


@dataclass
class IdentificationResult:
    """Every estimate with its goodness of fit, and the data behind it (for figures)."""

    options: IdentificationOptions
    source: str
    reference: object
    reference_r2: float
    reference_rms_m: float
    reference_trials: list           #: [(name, Kinematics)]
    damping: fits.LinearFit          #: coefficients [B]
    physical: fits.LinearFit         #: coefficients [K_p, B_p]
    verbal: fits.LinearFit           #: coefficients [K_v, B_v]
    transitions: fits.TransitionFit
    observations: fits.ObservationFit
    trial_errors: list = field(default_factory=list)  #: [TrialErrors]

    @property
    def M(self) -> float:
        return self.options.mass_kg

    @property
    def B(self) -> float:
        return float(self.damping.coefficients[0])

    @property
    def K_p(self) -> float:
        return float(self.physical.coefficients[0])

    @property
    def B_p(self) -> float:
        return float(self.physical.coefficients[1])

    @property
    def K_v(self) -> float:
        return float(self.verbal.coefficients[0])

    @property
    def B_v(self) -> float:
        return float(self.verbal.coefficients[1])


def _say(options: IdentificationOptions, message: str) -> None:
    if options.progress is not None:
        options.progress(message)


def _concat(items):
    return np.concatenate(items, axis=0)


def transition_samples(trials: list[TrialErrors], K_v: float, B_v: float, M: float, B: float,
                       features: str, dt: float):
    """Resample the annotated combined trials to the transition step ``dt`` and build, per trial,
    the pairs (X_{k-1}, |U_p|_{k-1}, |U_v|_{k-1}) -> X_k and the features z_k.

    U_p is the measured (filtered) force: the guide's physical input, as in A.2. U_v = K_v e +
    B_v ed (Eq. 10) with the identified verbal gains. F_h = M xdd + B xd - U_p (Eq. 2), used by the
    log-norm features. Labels are held (zero-order) from the last sample at or before each step;
    U and z are interpolated linearly. Returns (prev, nxt, up, uv, z, state)."""
    prev, nxt, up, uv, zs, st = [], [], [], [], [], []
    for tr in trials:
        k = tr.kin
        grid = k.t[0] + dt * np.arange(int(np.floor((k.t[-1] - k.t[0]) / dt + 1e-9)) + 1)
        if len(grid) < 2:
            raise DataError(f"{tr.name}: shorter than two transition steps of {dt} s")
        U_p = k.force
        U_v = K_v * tr.e + B_v * tr.ed
        F_h = M * k.xdd + B * k.xd - U_p
        X = fits.state_index(hold_labels(grid, k.t, k.P), hold_labels(grid, k.t, k.V))
        n_up = np.interp(grid, k.t, np.linalg.norm(U_p, axis=1))
        n_uv = np.interp(grid, k.t, np.linalg.norm(U_v, axis=1))
        z = fits.features_of(features, interp_columns(grid, k.t, tr.e), interp_columns(grid, k.t, tr.ed),
                             interp_columns(grid, k.t, F_h), interp_columns(grid, k.t, U_v))
        prev.append(X[:-1])
        nxt.append(X[1:])
        up.append(n_up[:-1])
        uv.append(n_uv[:-1])
        zs.append(z)
        st.append(X)
    return _concat(prev), _concat(nxt), _concat(up), _concat(uv), _concat(zs), _concat(st)


def identify(data: Dataset | str, options: IdentificationOptions | None = None) -> IdentificationResult:
    """Run A.1-A.5 on a data set (a :class:`Dataset` or its folder). \\raises DataError."""
    options = options or IdentificationOptions()
    options.validate()
    dataset = load_dataset(data) if isinstance(data, str) else data
    M = options.mass_kg
    for cond in ("reference", "physical_only", "verbal_only", "combined"):
        if not dataset.of(cond):
            raise DataError(f"{os.path.join(dataset.root, 'manifest.csv')}: no {cond} trials; the "
                            f"identification needs at least one of each condition")

    _say(options, f"filtering and differentiating {len(dataset.trials)} trials "
                  f"(Butterworth order {options.filter.order}, {options.filter.cutoff_hz} Hz, zero phase)")
    full = {id(tr): kinematics(tr, options.filter) for tr in dataset.trials}
    kins = {key: k.trimmed(options.filter.edge_trim_s, tr.path)
            for tr in dataset.trials for key, k in [(id(tr), full[id(tr)])]}

    # A.1: reference trajectory.
    refs = [(tr.path, kins[id(tr)]) for tr in dataset.of("reference")]
    refs_full = [(tr.path, full[id(tr)]) for tr in dataset.of("reference")]
    if options.reference is not None:
        reference = options.reference
        _say(options, f"reference trajectory given (S = {reference.duration:.3f} s); A.1 skipped")
    else:
        _say(options, f"A.1: reference trajectory from {len(refs)} reference trial(s)")
        # The whole filtered recording (not edge-trimmed) without its initial and final rest: A.1
        # segments the cycles from the first sample.
        reference = fit_reference([(name, *trim_rest(k.t, k.x, k.xd)) for name, k in refs_full],
                                  options.samples_per_cycle)
    x_all = _concat([k.x for _, k in refs])
    _, x_proj, _ = project_series(reference, x_all)
    res = x_all - x_proj
    reference_rms = float(np.sqrt((res ** 2).sum(axis=1).mean()))
    reference_r2 = fits.r_squared(x_all, x_proj)

    # A.2: B given M.
    _say(options, "A.2: damping B (Eq. 53)")
    damping = fits.fit_damping(_concat([k.force for _, k in refs]), _concat([k.xd for _, k in refs]),
                               _concat([k.xdd for _, k in refs]), M)
    B = float(damping.coefficients[0])

    # A.3: PD gains from the physical-only and verbal-only trials.
    errors: list[TrialErrors] = []
    for tr in dataset.trials:
        if tr.condition == "reference":
            continue
        k = kins[id(tr)]
        _say(options, f"projecting {tr.name} ({len(k.t)} samples) onto the reference")
        e, ed, s = tracking_errors(reference, k.x, k.xd, options.end_tolerance_s, options.end_tolerance_m)
        errors.append(TrialErrors(tr.path, tr.condition, k, e, ed, s))

    def pd_fit(condition):
        rows = [te for te in errors if te.condition == condition]
        return fits.fit_pd_gains(_concat([te.kin.xd for te in rows]), _concat([te.kin.xdd for te in rows]),
                                 _concat([te.e for te in rows]), _concat([te.ed for te in rows]), M, B)

    _say(options, "A.3: K_p, B_p (Eq. 56) and K_v, B_v (Eq. 58)")
    physical = pd_fit("physical_only")
    verbal = pd_fit("verbal_only")
    K_v, B_v = (float(v) for v in verbal.coefficients)

    # A.4-A.5 on the annotated combined trials.
    combined = [te for te in errors if te.condition == "combined"]
    prev, nxt, up, uv, z, state = transition_samples(combined, K_v, B_v, M, B, options.features,
                                                     options.transition_dt_s)
    _say(options, f"A.4: transition parameters a, b, c from {len(prev)} steps of {options.transition_dt_s} s")
    transitions = fits.fit_transitions(prev, nxt, up, uv, options.ridge)
    _say(options, f"A.5: observation Gaussians ({options.features})")
    try:
        observations = fits.fit_observations(options.features, z, state)
    except ValueError as exc:
        raise DataError(f"{os.path.join(dataset.root, 'manifest.csv')}: combined trials: {exc}") from None

    return IdentificationResult(options=options, source=dataset.root, reference=reference,
                                reference_r2=reference_r2, reference_rms_m=reference_rms,
                                reference_trials=refs, damping=damping, physical=physical, verbal=verbal,
                                transitions=transitions, observations=observations, trial_errors=errors)


def _matrix(m) -> list:
    return [[float(v) for v in row] for row in np.asarray(m)]


def params_dict(result: IdentificationResult) -> dict:
    """The controller parameter file (HELPERS "Controller parameter file") as a dict: keyed by the
    paper's symbols, tables in rgc state order (= the paper's labeling), goodness of fit in
    [identification]."""
    tr, ob, o = result.transitions, result.observations, result.options
    pseudo_r2 = 1.0 - tr.log_likelihood.sum() / tr.null_log_likelihood.sum() if tr.null_log_likelihood.sum() < 0 else float("nan")
    return {
        "mode": "adaptive",
        "admittance": {"M": float(result.M), "B": result.B},
        "gains": {"K_p": result.K_p, "B_p": result.B_p, "K_v": result.K_v, "B_v": result.B_v},
        "estimator": {
            "rate_hz": float(1.0 / o.transition_dt_s),
            "transition_dt_s": float(o.transition_dt_s),
            "features": o.features,
            "labeling": "paper",
            "transition_input": "wrench_norms",
            "a": _matrix(tr.a),
            "b": _matrix(tr.b),
            "c": _matrix(tr.c),
            "mean": _matrix(ob.mean),
            "covariance": [_matrix(S) for S in ob.covariance],
        },
        "identification": {
            "source": os.path.abspath(result.source),
            "M_measured": True,
            "filter_cutoff_hz": float(o.filter.cutoff_hz),
            "filter_order": int(o.filter.order),
            "reference_r2": float(result.reference_r2),
            "reference_rms_m": float(result.reference_rms_m),
            "reference_duration_s": float(result.reference.duration),
            "B_r2": float(result.damping.r2),
            "B_samples": result.damping.n,
            "K_p_B_p_r2": float(result.physical.r2),
            "K_p_B_p_samples": result.physical.n,
            "K_v_B_v_r2": float(result.verbal.r2),
            "K_v_B_v_samples": result.verbal.n,
            "transition_log_likelihood": [float(v) for v in tr.log_likelihood],
            "transition_null_log_likelihood": [float(v) for v in tr.null_log_likelihood],
            "transition_pseudo_r2": float(pseudo_r2),
            "transition_counts": [[int(v) for v in row] for row in tr.counts],
            "observation_log_likelihood": [float(v) for v in ob.log_likelihood],
            "observation_samples": [int(v) for v in ob.counts],
        },
    }


def write_params(result: IdentificationResult, path: str) -> dict:
    """Write :func:`params_dict` as TOML to ``path``; returns the dict."""
    import tomli_w

    params = params_dict(result)
    header = ("# rgc controller parameters identified by `rgc-study identify` (docs/identify.md).\n"
              "# Tables a, b, c: rows X_{t-1}, columns X_t; mean/covariance: states (0,0), (0,1), (1,0), (1,1).\n")
    with open(path, "w") as fh:
        fh.write(header)
        fh.write(tomli_w.dumps(params))
    return params


def progress_to_stderr(message: str) -> None:
    """A progress callback that prints to stderr."""
    print(f"identify: {message}", file=sys.stderr, flush=True)
