"""The fits of App. A.2-A.5 on prepared arrays (no file handling here).

Gains are isotropic (scalar): the three base-frame axes are stacked into one regression, as in
the paper's scalar B, K_p, B_p, K_v, B_v. State index everywhere: ``2 P + V``
(include/rgc/compliance_state.hpp).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp

STATE_NAMES = ("(0,0)", "(0,1)", "(1,0)", "(1,1)")


def state_index(P, V) -> np.ndarray:
    """rgc's state index 2 P + V (compliance_state.hpp)."""
    return 2 * np.asarray(P, int) + np.asarray(V, int)


def r_squared(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot over all entries (SS_tot about the mean)."""
    y = np.ravel(y)
    res = y - np.ravel(y_hat)
    tot = y - y.mean()
    return float(1.0 - (res @ res) / (tot @ tot)) if tot @ tot > 0 else float("nan")


@dataclass
class LinearFit:
    """Least-squares estimate with its R^2 and the data it was fitted on (for figures)."""

    coefficients: np.ndarray  #: fitted coefficients, in the order of the regressors
    r2: float
    y: np.ndarray             #: (N, 3) dependent variable
    y_hat: np.ndarray         #: (N, 3) prediction
    regressors: list          #: list of (N, 3) regressors

    @property
    def n(self) -> int:
        return int(self.y.shape[0])


def fit_isotropic(y: np.ndarray, regressors: list[np.ndarray]) -> LinearFit:
    """OLS without intercept of y (N, 3) on scalar multiples of the (N, 3) regressors, the three
    axes stacked: y ~ sum_k theta_k r_k."""
    A = np.column_stack([r.reshape(-1) for r in regressors])
    theta, *_ = np.linalg.lstsq(A, y.reshape(-1), rcond=None)
    y_hat = (A @ theta).reshape(y.shape)
    return LinearFit(coefficients=theta, r2=r_squared(y, y_hat), y=y, y_hat=y_hat, regressors=regressors)


def fit_damping(U_p: np.ndarray, xd: np.ndarray, xdd: np.ndarray, M: float) -> LinearFit:
    """Eqs. (52)-(53): B = argmin sum |U_p - M xdd - B xd|^2 with M known (Eq. 51)."""
    return fit_isotropic(U_p - M * xdd, [xd])


def fit_pd_gains(xd: np.ndarray, xdd: np.ndarray, e: np.ndarray, ed: np.ndarray, M: float, B: float) -> LinearFit:
    """Eqs. (55)-(56) / (58): K, B_d = argmin sum |M xdd + B xd - (K e + B_d ed)|^2."""
    return fit_isotropic(M * xdd + B * xd, [e, ed])


# ----------------------------------------------------------------------------- transitions (A.4)

@dataclass
class TransitionFit:
    """Eqs. (60)-(62): a, b, c (4x4, rows X_{t-1}, columns X_t, rgc state order)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    log_likelihood: np.ndarray       #: (4,) log-likelihood of each row's transitions (natural log)
    null_log_likelihood: np.ndarray  #: (4,) the same for constant (input-free) probabilities
    counts: np.ndarray               #: (4, 4) observed transition counts
    inputs: np.ndarray               #: (N, 2) [|U_p|, |U_v|] at t-1 [N]
    prev: np.ndarray                 #: (N,) X_{t-1}
    nxt: np.ndarray                  #: (N,) X_t

    def probabilities(self, up, uv) -> np.ndarray:
        """P(X_t = j | X_{t-1} = i, U) as (..., 4, 4) for arrays |U_p| = up, |U_v| = uv [N]."""
        return transition_probabilities(self.a, self.b, self.c, up, uv)


def transition_probabilities(a, b, c, up, uv) -> np.ndarray:
    """Eq. (61): softmax over columns of eta = a |U_p| + b |U_v| + c (Eq. 60); (..., 4, 4)."""
    up = np.asarray(up, float)[..., None, None]
    uv = np.asarray(uv, float)[..., None, None]
    eta = a * up + b * uv + c
    return np.exp(eta - logsumexp(eta, axis=-1, keepdims=True))


def _fit_row(u: np.ndarray, y: np.ndarray, ridge: float):
    """Multinomial logistic regression of classes y (n,) in 0..3 on features [u_p, u_v, 1]:
    minimizes the mean cross-entropy (Eq. 62) + ridge/2 |theta|^2. Returns theta (3, 4)."""
    n = len(y)
    F = np.column_stack([u, np.ones(n)])  # (n, 3)
    Y = np.zeros((n, 4))
    Y[np.arange(n), y] = 1.0

    def loss(flat):
        W = flat.reshape(3, 4)
        eta = F @ W
        lse = logsumexp(eta, axis=1)
        nll = (lse - (eta * Y).sum(axis=1)).mean()
        p = np.exp(eta - lse[:, None])
        grad = F.T @ (p - Y) / n + ridge * W
        return nll + 0.5 * ridge * (flat @ flat), grad.ravel()

    # Start from the empirical class frequencies (the input-free model).
    freq = (Y.sum(axis=0) + 0.5) / (n + 2.0)
    W0 = np.zeros((3, 4))
    W0[2] = np.log(freq) - np.log(freq).mean()
    res = minimize(loss, W0.ravel(), jac=True, method="L-BFGS-B", options={"maxiter": 5000, "gtol": 1e-10, "ftol": 1e-15})
    return res.x.reshape(3, 4)


def fit_transitions(prev: np.ndarray, nxt: np.ndarray, up: np.ndarray, uv: np.ndarray,
                    ridge: float = 1e-7) -> TransitionFit:
    """Eqs. (60)-(62) by maximum likelihood, one softmax regression per prior state X_{t-1}.

    ``prev``/``nxt`` (N,) are X_{t-1}, X_t; ``up``/``uv`` (N,) are |U_p|, |U_v| at t-1 [N]. The
    logits of a row are identified only up to an additive function common to its four columns;
    the small ridge picks the representative with zero mean over the columns (it changes no
    probability beyond the ridge's own shrinkage). A row without data stays at a = b = c = 0
    (uniform) and shows zero counts."""
    prev = np.asarray(prev, int)
    nxt = np.asarray(nxt, int)
    u = np.column_stack([up, uv]).astype(float)
    a = np.zeros((4, 4))
    b = np.zeros((4, 4))
    c = np.zeros((4, 4))
    ll = np.zeros(4)
    ll0 = np.zeros(4)
    counts = np.zeros((4, 4), int)
    for i in range(4):
        rows = prev == i
        y = nxt[rows]
        counts[i] = np.bincount(y, minlength=4)
        if rows.sum() == 0:
            continue
        W = _fit_row(u[rows], y, ridge)
        a[i], b[i], c[i] = W[0], W[1], W[2]
        eta = np.outer(u[rows, 0], a[i]) + np.outer(u[rows, 1], b[i]) + c[i]
        p = np.exp(eta - logsumexp(eta, axis=1, keepdims=True))  # (n, 4), Eq. (61)
        ll[i] = float(np.log(p[np.arange(len(y)), y]).sum())
        freq = counts[i] / counts[i].sum()
        nz = counts[i] > 0
        ll0[i] = float((counts[i][nz] * np.log(freq[nz])).sum())
    return TransitionFit(a=a, b=b, c=c, log_likelihood=ll, null_log_likelihood=ll0, counts=counts,
                         inputs=u, prev=prev, nxt=nxt)


# ----------------------------------------------------------------------------- observations (A.5)

@dataclass
class ObservationFit:
    """Eq. (64): per-state mean and covariance of the features, rgc state order."""

    features: str
    mean: np.ndarray            #: (4, d)
    covariance: np.ndarray      #: (4, d, d)
    log_likelihood: np.ndarray  #: (4,) sum over each state's samples of log N(z; mu, Sigma)
    counts: np.ndarray          #: (4,) samples per state
    z: np.ndarray               #: (N, d) features
    state: np.ndarray           #: (N,) state index


def features_of(kind: str, e: np.ndarray, ed: np.ndarray, F_h: np.ndarray | None = None,
                U_v: np.ndarray | None = None) -> np.ndarray:
    """The estimator's observation z: ``error_vector`` Eq. (15) [e; ed] (N, 6), or the
    prototype's ``log_norms`` log([|e|, |ed|, |F_h - U_v|] + 1e-10) (N, 3)."""
    if kind == "error_vector":
        return np.hstack([e, ed])
    if kind == "log_norms":
        return np.log(np.column_stack([np.linalg.norm(e, axis=1), np.linalg.norm(ed, axis=1),
                                       np.linalg.norm(F_h - U_v, axis=1)]) + 1e-10)
    raise ValueError(f"features: unknown kind {kind!r} (error_vector | log_norms)")


def gaussian_logpdf(z: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Eq. (63) in log form, for rows of z (n, d)."""
    L = np.linalg.cholesky(cov)
    r = np.linalg.solve(L, (z - mean).T)
    return -0.5 * (r * r).sum(axis=0) - np.log(np.diag(L)).sum() - 0.5 * z.shape[1] * np.log(2 * np.pi)


def fit_observations(kind: str, z: np.ndarray, state: np.ndarray) -> ObservationFit:
    """Eq. (64) per state: the sample mean and the (N-1)-normalized covariance.
    \\raises ValueError when a state has fewer than d + 1 samples or a singular covariance."""
    d = z.shape[1]
    mean = np.zeros((4, d))
    cov = np.zeros((4, d, d))
    ll = np.zeros(4)
    counts = np.zeros(4, int)
    for i in range(4):
        zi = z[state == i]
        counts[i] = len(zi)
        if len(zi) < d + 1:
            raise ValueError(f"state {STATE_NAMES[i]} has {len(zi)} annotated samples; the observation "
                             f"model needs at least {d + 1}")
        mean[i] = zi.mean(axis=0)
        C = np.cov(zi, rowvar=False, ddof=1)
        cov[i] = 0.5 * (C + C.T)  # exactly symmetric (the loader checks)
        if np.linalg.eigvalsh(cov[i])[0] <= 1e-14 * max(1.0, np.trace(cov[i])):
            raise ValueError(f"state {STATE_NAMES[i]}: the covariance of its features is singular")
        ll[i] = float(gaussian_logpdf(zi, mean[i], cov[i]).sum())
    return ObservationFit(features=kind, mean=mean, covariance=cov, log_likelihood=ll, counts=counts, z=z, state=state)
