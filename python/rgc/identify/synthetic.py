"""Synthetic identification data sets generated from KNOWN parameters (the model of App. A).

``generate(out_dir, SyntheticParams(...), seed)`` writes a data set in the format of
``docs/identify.md`` and returns a :class:`SyntheticTruth` with the parameters and the noise-free
signals. What each condition is:

- ``reference``: the guide moves the passive arm through several cycles (neutral -> end of the
  path -> neutral) of the true path gamma, each cycle with its own tempo and a small smooth
  spatial deviation; the measured force is the guide's U_p = M xdd + B xd (Eq. 50) + noise.
- ``physical_only`` / ``verbal_only``: the arm starts off the path and is integrated (500 Hz,
  semi-implicit Euler) through M xdd + B xd = K e + B_d ed + delta (Eqs. 55 and 58) with the
  known (K_p, B_p) or (K_v, B_v), e and ed from the projection onto gamma and the controller's
  pass logic; delta is a small coloured disturbance force. The measured force is the guide's
  force (K_p e + B_p ed) in physical_only and zero (no contact) in verbal_only, plus noise.
- ``combined``: annotated. At each step of ``transition_dt_s`` the state X_t = (P, V) is drawn
  from the known softmax transitions (Eqs. 60-61) given X_{t-1} and |U_p|, |U_v| at t-1. The arm
  is x = gamma(sigma) - e: sigma runs out and back along the path at a state-dependent rate, and
  the error e = n1 w1 + n2 w2 lies in the path's normal plane (so that the projection returns it
  exactly, Eq. 43), with (w1, w2) a stationary third-order Gauss-Markov process whose mean and
  standard deviation are the state's known Gaussian (``obs_mean_mm``, ``obs_std_mm``). The guide
  pushes U_p = g(t) (K_p e + B_p ed) with a slowly varying effort g(t) (so that |U_p| covers a
  range in every state; this is the measured force) and U_v = K_v e + B_v ed (Eq. 10).

All positions get white measurement noise (``position_noise_m``), all forces ``force_noise_n``.
Every draw comes from ``numpy.random.default_rng(seed)``.
"""
from __future__ import annotations

import argparse
import bisect
import csv
import os
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

from .data import write_manifest, write_trial
from .reference import PassRule, SplineReference

#: Tables 3-5 of the paper (rows X_{t-1}, columns X_t; paper labeling = rgc state order).
PAPER_A = np.array([[0.7180186, 0.6531676, 0.9194265, -1.1720577],
                    [0.57513016, 0.7693612, -1.3269429, 0.69730437],
                    [0.84166193, -1.0936067, 0.7530234, 0.6233168],
                    [-2.9374218, 0.3163404, 0.39094663, 0.24521251]])
PAPER_B = np.array([[0.48214963, -0.30785474, 0.42163002, -1.8944792],
                    [0.63350487, 0.3842422, -1.8434653, 0.4650253],
                    [1.0996757, -1.8577393, 0.5245419, 0.35390452],
                    [-2.3862197, 0.7957043, -0.58402497, -0.57316595]])
PAPER_C = np.array([[3.3336012, -1.9594908, -3.6424782, -3.0082774],
                    [-2.864783, 2.3264263, -3.714479, -2.5864382],
                    [-3.484102, -3.6938949, 3.1255682, -1.5355915],
                    [-4.482538, -4.6248226, -2.1531882, 4.6947365]])


def default_path(duration_s: float = 5.0, rate_hz: float = 100.0):
    """A built-in shoulder-flexion-like path: 0.35 m forward with a lateral bow and a rise, timed
    by a minimum-jerk profile (rest to rest). Returns (s (K,), points (K, 3))."""
    s = np.arange(0.0, duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    u = s / duration_s
    m = 10 * u**3 - 15 * u**4 + 6 * u**5
    pts = np.column_stack([0.35 * m, 0.08 * np.sin(np.pi * m), 0.05 * (1 - np.cos(np.pi * m))])
    return s, pts + np.array([0.4, -0.1, 0.2])


def load_path_csv(path: str):
    """(s, points) from a path CSV with columns p_x, p_y, p_z and optional t (100 Hz without t),
    like shared/data/reference_path.csv."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = [h.strip() for h in rows[0]]
    idx = [header.index(c) for c in ("p_x", "p_y", "p_z")]
    pts = np.array([[float(r[i]) for i in idx] for r in rows[1:] if r], float)
    if "t" in header:
        s = np.array([float(r[header.index("t")]) for r in rows[1:] if r], float)
    else:
        s = np.arange(len(pts)) / 100.0
    return s - s[0], pts


@dataclass
class SyntheticParams:
    """The known parameters and the size and noise of the generated data set."""

    M: float = 2.0
    B: float = 17.7
    K_p: float = 18.8
    B_p: float = 11.4
    K_v: float = 5.64
    B_v: float = 4.78
    a: np.ndarray = field(default_factory=lambda: PAPER_A.copy())
    b: np.ndarray = field(default_factory=lambda: PAPER_B.copy())
    c: np.ndarray = field(default_factory=lambda: PAPER_C.copy())
    transition_dt_s: float = 0.01
    #: per state (rgc order), mean [mm] of the error's two normal-plane coordinates
    obs_mean_mm: np.ndarray = field(default_factory=lambda: np.array([[20.0, 8.0], [12.0, -5.0], [-8.0, 6.0], [3.0, 1.0]]))
    #: per state, standard deviation [mm] of the two coordinates
    obs_std_mm: np.ndarray = field(default_factory=lambda: np.array([[12.0, 9.0], [9.0, 6.0], [7.0, 5.0], [4.0, 3.0]]))
    #: per state, rate of progress along the path (1 = the reference tempo)
    progress_rate: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.75, 0.85, 1.0]))
    error_bandwidth_hz: float = 0.5   #: natural frequency of the error process
    effort_mean: float = 2.0          #: median of the guide's effort g(t) in combined trials
    effort_log_std: float = 0.8       #: std of log g(t)
    path: tuple | None = None         #: (s, points) of gamma; None = default_path()
    rate_hz: float = 100.0            #: recording rate [Hz]
    reference_trials: int = 2
    cycles_per_reference_trial: int = 6
    #: [s] range of the pause at the neutral pose between reference cycles. Default none: A.1
    #: (from_cycles) counts a cycle from neutral to neutral, so a pause adds to the fitted S about
    #: half its mean length and misaligns the cycles (docs/identify.md shows the effect)
    reference_rest_s: tuple = (0.0, 0.0)
    reference_tempo_std: float = 0.08  #: relative std of the duration of each half cycle
    reference_deviation_m: float = 0.001  #: std [m] of each cycle's smooth spatial deviation
    pd_trials: int = 10               #: trials each of physical_only and verbal_only
    pd_round_trips: float = 0.4       #: out-and-back passes per physical/verbal trial
    combined_trials: int = 8
    combined_duration_s: float = 60.0
    position_noise_m: float = 1e-4
    force_noise_n: float = 0.2
    #: std [N] of a coloured disturbance delta added to the physical/verbal dynamics (0 = the exact
    #: model). It is the regression's residual and, being fed back through e, biases OLS.
    disturbance_n: float = 0.0
    start_offset_m: float = 0.06      #: largest initial distance from gamma in physical/verbal trials

    def true_parameters(self) -> dict:
        """The known parameters as a dict (the layout of the controller file, for comparison)."""
        return {"admittance": {"M": self.M, "B": self.B},
                "gains": {"K_p": self.K_p, "B_p": self.B_p, "K_v": self.K_v, "B_v": self.B_v},
                "estimator": {"transition_dt_s": self.transition_dt_s, "a": self.a.tolist(),
                              "b": self.b.tolist(), "c": self.c.tolist()}}


@dataclass
class CombinedTruth:
    """Noise-free signals of one combined trial (on its recording grid)."""

    file: str
    t: np.ndarray
    state: np.ndarray  #: (N,) rgc state index
    e: np.ndarray      #: (N, 3) [m]
    ed: np.ndarray     #: (N, 3) [m/s]
    U_p: np.ndarray    #: (N, 3) [N]
    U_v: np.ndarray    #: (N, 3) [N]


@dataclass
class SyntheticTruth:
    """What the generator knows: parameters, the true gamma and the combined trials' signals."""

    params: SyntheticParams
    reference: SplineReference
    combined: list = field(default_factory=list)
    files: list = field(default_factory=list)  #: (file, condition)


class _NormalFrame:
    """Orthonormal n1(s), n2(s) spanning the normal plane of gamma, tabulated on a grid, with
    ds-derivatives. The tangent is gamma'/|gamma'|, taken 0.1 % of S inside the ends where gamma'
    itself vanishes (its direction has a limit there), so e stays orthogonal to the curve and the
    projection returns sigma even where the path moves slowly."""

    def __init__(self, ref: SplineReference, samples: int = 4001):
        S = ref.duration
        self.h = S / (samples - 1)
        grid = np.linspace(0.0, S, samples)
        _, v = ref.evaluate_many(np.clip(grid, 1e-3 * S, (1 - 1e-3) * S))
        tangent = v / np.linalg.norm(v, axis=1, keepdims=True)
        up = np.array([0.0, 0.0, 1.0]) if np.abs(tangent[:, 2]).max() < 0.9 else np.array([1.0, 0.0, 0.0])
        n1 = up - (tangent @ up)[:, None] * tangent
        n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
        n2 = np.cross(tangent, n1)
        self.n = np.stack([n1, n2], axis=1)           # (samples, 2, 3)
        self.dn = np.gradient(self.n, grid, axis=0)   # d n / d s
        self.S = S

    def at(self, s: float):
        u = min(max(s, 0.0), self.S) / self.h
        i = min(int(u), len(self.n) - 2)
        f = u - i
        return (1 - f) * self.n[i] + f * self.n[i + 1], (1 - f) * self.dn[i] + f * self.dn[i + 1]


def _reference_trial(p: SyntheticParams, ref: SplineReference, rng):
    """Cycles neutral -> end -> neutral with per-cycle tempo and a smooth spatial deviation;
    force = M xdd + B xd (Eq. 50) + noise. Generated at 1 kHz, recorded at p.rate_hz."""
    fine = 1000.0
    S = ref.duration
    segs = [np.zeros((int(1.0 * fine), 3)) + ref.evaluate_many(np.array([0.0]))[0]]
    for _ in range(p.cycles_per_reference_trial):
        T_out = S * (1.0 + p.reference_tempo_std * rng.standard_normal())
        T_back = S * (1.0 + p.reference_tempo_std * rng.standard_normal())
        dev = rng.normal(0.0, p.reference_deviation_m, 3)  # [m] amplitude of this cycle's deviation
        for T, forward in ((T_out, True), (T_back, False)):
            tau = np.arange(0.0, T, 1.0 / fine)
            sig = S * tau / T if forward else S * (1.0 - tau / T)
            pos = ref.evaluate_many(sig)[0] + np.outer(np.sin(np.pi * sig / S) ** 2, dev)
            segs.append(pos)
        rest = int(fine * rng.uniform(*p.reference_rest_s))
        segs.append(np.zeros((rest, 3)) + ref.evaluate_many(np.array([0.0]))[0])
    segs.append(np.zeros((int(0.7 * fine), 3)) + ref.evaluate_many(np.array([0.0]))[0])
    x = np.concatenate(segs)
    t = np.arange(len(x)) / fine
    xd = np.gradient(x, t, axis=0)
    xdd = np.gradient(xd, t, axis=0)
    force = p.M * xdd + p.B * xd
    step = int(round(fine / p.rate_hz))
    t, x, force = t[::step], x[::step], force[::step]
    return (t, x + rng.normal(0.0, p.position_noise_m, x.shape),
            force + rng.normal(0.0, p.force_noise_n, force.shape))


class _FastSpline:
    """gamma, gamma', gamma'' of a SciPy CubicSpline in plain Python floats, and a warm-started
    Newton projection (Eq. 48) -- the generator's 500 Hz loop calls it once per step."""

    def __init__(self, ref: SplineReference):
        sp = ref._spline
        self.knots = [float(v) for v in sp.x]
        self.coef = [[[float(sp.c[j, k, d]) for j in range(4)] for d in range(3)] for k in range(sp.c.shape[1])]
        self.S = ref.duration

    def eval(self, s: float):
        k = min(max(bisect.bisect_right(self.knots, s) - 1, 0), len(self.coef) - 1)
        u = s - self.knots[k]
        p, v, a = [], [], []
        for c3, c2, c1, c0 in self.coef[k]:
            p.append(((c3 * u + c2) * u + c1) * u + c0)
            v.append((3 * c3 * u + 2 * c2) * u + c1)
            a.append(6 * c3 * u + 2 * c2)
        return p, v, a

    def project(self, x, s: float):
        for _ in range(3):  # Newton on f(s) = gamma'(s) . (gamma(s) - x) = 0
            p, v, a = self.eval(s)
            d = (p[0] - x[0], p[1] - x[1], p[2] - x[2])
            f = v[0] * d[0] + v[1] * d[1] + v[2] * d[2]
            df = a[0] * d[0] + a[1] * d[1] + a[2] * d[2] + v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            if df <= 1e-12:
                break
            s = min(max(s - f / df, 0.0), self.S)
        p, v, _ = self.eval(s)
        return s, p, v


def _pd_trial(p: SyntheticParams, ref: SplineReference, K: float, Bd: float, contact: bool, rng):
    """Integrate M xdd + B xd = K e + B_d ed + delta from an offset start (Eqs. 55/58) at 500 Hz
    (semi-implicit Euler), recorded at p.rate_hz."""
    dt = 0.002
    S = ref.duration
    fast = _FastSpline(ref)
    # Duration: the requested passes at the steady progress rate B_d / (B + B_d), from a random
    # point of the path (the excitation is the decay of the offset start and the tracking lag).
    rate = Bd / (p.B + Bd)
    n = int(p.pd_round_trips * 2 * S / rate / dt) + int(2.0 / dt)
    s_start = float(rng.uniform(0.2, 0.8) * S)
    g0, v0 = ref.evaluate_many(np.array([s_start]))
    x0, tangent = g0[0], v0[0] / np.linalg.norm(v0[0])
    d = rng.standard_normal(3)
    d -= (d @ tangent) * tangent  # offset normal to gamma: the projection starts at s_start
    x = [float(v) for v in x0 + p.start_offset_m * rng.uniform(0.5, 1.0) * d / np.linalg.norm(d)]
    xd = [float(v) for v in rng.normal(0.0, 0.03, 3)]  # [m/s]
    delta = [0.0, 0.0, 0.0]
    alpha = float(np.exp(-dt / 0.2))  # disturbance correlation time 0.2 s
    kick = float(np.sqrt(1 - alpha**2) * p.disturbance_n)  # keeps std(delta) = disturbance_n
    noise = rng.standard_normal((n, 3)).tolist()
    rule = PassRule(ref)
    s, _, _ = ref.project(np.array(x))
    step = int(round(1.0 / (p.rate_hz * dt)))
    M, B = p.M, p.B
    ts, xs, fs = [], [], []
    for k in range(n):
        s, xr, vr = fast.project(x, s)
        sign = rule.update(s, np.array(xr))
        u = [K * (xr[i] - x[i]) + Bd * (sign * vr[i] - xd[i]) for i in range(3)]
        if k % step == 0:
            ts.append(k * dt)
            xs.append(list(x))
            fs.append(u if contact else [0.0, 0.0, 0.0])
        nk = noise[k]
        for i in range(3):
            delta[i] = alpha * delta[i] + kick * nk[i]
            xd[i] += dt * (u[i] + delta[i] - B * xd[i]) / M
            x[i] += dt * xd[i]
    t, xs, fs = np.array(ts), np.array(xs), np.array(fs)
    return (t, xs + rng.normal(0.0, p.position_noise_m, xs.shape),
            fs + rng.normal(0.0, p.force_noise_n, fs.shape))


def _gauss_markov(p: SyntheticParams, dt: float):
    """Exact discretization of the error coordinates' process, d^3w/dt^3 = -3 w0 w_tt - 3 w0^2
    w_t - w0^3 (w - mu) + white noise (a triple pole at w0 = 2 pi error_bandwidth_hz): third
    order, so that w_t is smooth and its spectrum falls as 1/f^4 above w0, far below the
    identification's low-pass cutoff. State (w - mu, w_t, w_tt); returns (Phi, chol Q, chol P_inf)
    scaled to a unit stationary std of w."""
    w0 = 2 * np.pi * p.error_bandwidth_hz
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-w0**3, -3 * w0**2, -3 * w0]])
    G = np.array([[0.0], [0.0], [1.0]])
    P_inf = solve_continuous_lyapunov(A, -G @ G.T)
    P_inf /= P_inf[0, 0]  # scale the noise so that var(w) = 1
    Phi = expm(A * dt)
    Q = P_inf - Phi @ P_inf @ Phi.T
    return Phi, np.linalg.cholesky(Q + 1e-12 * np.eye(3)), np.linalg.cholesky(P_inf)


def _combined_trial(p: SyntheticParams, ref: SplineReference, rng):
    """Annotated trial drawn from the known transitions and per-state error process."""
    dt = p.transition_dt_s
    n = int(round(p.combined_duration_s / dt))
    S = ref.duration
    Phi, Lq, Lp = _gauss_markov(p, dt)
    frame = _NormalFrame(ref)
    mu = p.obs_mean_mm * 1e-3
    sd = p.obs_std_mm * 1e-3
    X = int(rng.integers(4))
    z = Lp @ rng.standard_normal((3, 2))  # (3 [w, w_t, w_tt], 2 coordinates), unit-std stationary
    sigma, r, direction = 0.0, p.progress_rate[X], 1.0
    rule = PassRule(ref)  # the pass logic the identification uses (reference.PassRule)
    lg = rng.normal(0.0, p.effort_log_std)
    g_alpha = np.exp(-dt / 2.0)  # effort correlation time 2 s
    r_alpha = np.exp(-dt / 0.2)  # progress-rate lag 0.2 s
    t = np.arange(n) * dt
    states = np.empty(n, int)
    e = np.empty((n, 3))
    ed = np.empty((n, 3))
    x = np.empty((n, 3))
    G = np.empty(n)
    up_prev = uv_prev = 0.0
    uniforms = rng.random(n)
    normals = rng.standard_normal((n, 3, 2))
    # The error's mean m and scale q follow the state's values through a critically damped
    # second-order lag (time constant 0.25 s, discretized exactly), so that x stays smooth
    # across state switches: its acceleration steps by at most lag_w^2 |mu_i - mu_j|.
    lag_w = 4.0  # [1/s]
    lag_phi = expm(np.array([[0.0, 1.0], [-lag_w**2, -2 * lag_w]]) * dt)
    m, md = mu[X].copy(), np.zeros(2)
    q, qd = sd[X].copy(), np.zeros(2)
    for k in range(n):
        if k > 0:
            # U at t-1 (the previous step's exact signals) drives X_{t-1} -> X_t (Eqs. 60-61).
            eta = p.a[X] * up_prev + p.b[X] * uv_prev + p.c[X]
            cdf = np.cumsum(np.exp(eta - eta.max()))
            X = int(np.searchsorted(cdf, uniforms[k] * cdf[-1], side="right"))
            z = Phi @ z + Lq @ normals[k]
            (m, md), (q, qd) = _lag_step(lag_phi, m, md, mu[X]), _lag_step(lag_phi, q, qd, sd[X])
            r_old = r
            r = r_alpha * r + (1 - r_alpha) * p.progress_rate[X]
            lg = g_alpha * lg + np.sqrt(1 - g_alpha**2) * rng.normal(0.0, p.effort_log_std)
            sigma = sigma + direction * 0.5 * (r_old + r) * dt  # trapezoid: sigma_dot = r is smooth
            if sigma >= S:  # reflect at the ends (gamma' vanishes there, so x stays smooth)
                sigma, direction = 2 * S - sigma, -1.0
            elif sigma <= 0.0:
                sigma, direction = -sigma, 1.0
        states[k] = X
        G[k] = p.effort_mean * np.exp(lg)
        w = m + q * z[0]
        wd = md + qd * z[0] + q * z[1]
        g_sigma, _ = ref.evaluate_fast(sigma)
        e[k], ed[k], x[k] = _errors_at(ref, frame, sigma, direction * r, w, wd, rule.update(sigma, g_sigma))
        up_prev = float(np.linalg.norm(G[k] * (p.K_p * e[k] + p.B_p * ed[k])))
        uv_prev = float(np.linalg.norm(p.K_v * e[k] + p.B_v * ed[k]))
    U_p = G[:, None] * (p.K_p * e + p.B_p * ed)
    U_v = p.K_v * e + p.B_v * ed
    return t, x, U_p, U_v, states, e, ed


def _lag_step(phi, y, yd, target):
    """One exact step of y'' = -w^2 (y - target) - 2 w y' (phi = expm of its matrix times dt)."""
    dy = phi[0, 0] * (y - target) + phi[0, 1] * yd
    return target + dy, phi[1, 0] * (y - target) + phi[1, 1] * yd


def _errors_at(ref, frame, sigma, sigma_dot, w, wd, direction):
    """(e, ed, x) with e = n1 w1 + n2 w2, x = gamma(sigma) - e and ed = direction gamma'(sigma)
    - xd (Eqs. 7-8, 49); n1, n2 span the normal plane at sigma, so e is orthogonal to gamma'."""
    g, g1 = ref.evaluate_fast(sigma)
    N, dN = frame.at(sigma)
    e = w @ N
    e_dot = (w @ dN) * sigma_dot + wd @ N
    xd = g1 * sigma_dot - e_dot
    return e, direction * g1 - xd, g - e


def generate(out_dir: str, params: SyntheticParams | None = None, seed: int = 0, progress=None) -> SyntheticTruth:
    """Write a data set generated from ``params`` into ``out_dir`` (created) and return the truth."""
    p = params or SyntheticParams()
    rng = np.random.default_rng(seed)
    os.makedirs(out_dir, exist_ok=True)
    s, pts = p.path if p.path is not None else default_path()
    ref = SplineReference(s, pts)
    truth = SyntheticTruth(params=p, reference=ref)

    def say(msg):
        if progress is not None:
            progress(msg)

    for i in range(p.reference_trials):
        say(f"reference trial {i + 1}/{p.reference_trials}")
        t, x, f = _reference_trial(p, ref, rng)
        name = f"reference_{i + 1:02d}.csv"
        write_trial(os.path.join(out_dir, name), t, x, f)
        truth.files.append((name, "reference"))
    for cond, K, Bd, contact in (("physical_only", p.K_p, p.B_p, True), ("verbal_only", p.K_v, p.B_v, False)):
        for i in range(p.pd_trials):
            say(f"{cond} trial {i + 1}/{p.pd_trials}")
            t, x, f = _pd_trial(p, ref, K, Bd, contact, rng)
            name = f"{cond}_{i + 1:02d}.csv"
            write_trial(os.path.join(out_dir, name), t, x, f)
            truth.files.append((name, cond))
    for i in range(p.combined_trials):
        say(f"combined trial {i + 1}/{p.combined_trials}")
        t, x, U_p, U_v, states, e, ed = _combined_trial(p, ref, rng)
        name = f"combined_{i + 1:02d}.csv"
        xm = x + rng.normal(0.0, p.position_noise_m, x.shape)
        fm = U_p + rng.normal(0.0, p.force_noise_n, U_p.shape)
        write_trial(os.path.join(out_dir, name), t, xm, fm, P=states // 2, V=states % 2)
        truth.files.append((name, "combined"))
        truth.combined.append(CombinedTruth(name, t, states, e, ed, U_p, U_v))
    write_manifest(out_dir, truth.files)
    _write_truth(os.path.join(out_dir, "truth.toml"), p, seed)
    return truth


def _write_truth(path: str, p: SyntheticParams, seed: int) -> None:
    import tomli_w

    d = p.true_parameters()
    d["generator"] = {"seed": int(seed), "obs_mean_mm": p.obs_mean_mm.tolist(), "obs_std_mm": p.obs_std_mm.tolist(),
                      "progress_rate": p.progress_rate.tolist(), "position_noise_m": p.position_noise_m,
                      "force_noise_n": p.force_noise_n, "disturbance_n": p.disturbance_n}
    with open(path, "w") as fh:
        fh.write("# Parameters the synthetic data set was generated from (not read by rgc-study identify).\n")
        fh.write(tomli_w.dumps(d))


def main(argv=None) -> int:
    """``python -m rgc.identify.synthetic OUT_DIR [--seed N] [--path CSV] ...``"""
    ap = argparse.ArgumentParser(prog="python -m rgc.identify.synthetic",
                                 description="Generate an identification data set from known parameters.")
    ap.add_argument("out_dir")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--path", help="path CSV (p_x, p_y, p_z [, t]) for gamma, e.g. shared/data/reference_path.csv")
    ap.add_argument("--combined-trials", type=int, default=SyntheticParams.combined_trials)
    ap.add_argument("--combined-duration", type=float, default=SyntheticParams.combined_duration_s, help="[s]")
    args = ap.parse_args(argv)
    p = SyntheticParams(combined_trials=args.combined_trials, combined_duration_s=args.combined_duration)
    if args.path:
        p.path = load_path_csv(args.path)
    generate(args.out_dir, p, args.seed, progress=lambda m: print(f"synthetic: {m}", file=sys.stderr))
    print(os.path.join(args.out_dir, "manifest.csv"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
