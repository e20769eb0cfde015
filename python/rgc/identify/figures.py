"""Figures of the identification in the spirit of the paper's Figs. 18 and 20-27 (PNG files)."""
from __future__ import annotations

import os

import numpy as np

from .fits import STATE_NAMES, transition_probabilities

AXES = ("x", "y", "z")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _subsample(n: int, limit: int = 20000, seed: int = 0) -> np.ndarray:
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, limit, replace=False))


def _dominant_axis(y: np.ndarray) -> int:
    return int(np.argmax(y.var(axis=0)))


def _fit_timeseries(plt, path, title, t, y, y_hat, measured_label, predicted_label):
    j = _dominant_axis(y)
    fig, ax = plt.subplots(figsize=(9, 3.8))
    ax.plot(t - t[0], y[:, j], lw=1.0, label=measured_label)
    ax.plot(t - t[0], y_hat[:, j], lw=1.0, label=predicted_label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"force, {AXES[j]} axis [N]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(result, out_dir: str, truth=None) -> list[str]:
    """Write the PNGs into ``out_dir`` (created) and return their paths. ``truth`` = optional
    (a, b, c) of known transition parameters, drawn dashed in the transition figure."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    written = []

    def out(name):
        p = os.path.join(out_dir, name)
        written.append(p)
        return p

    M, B = result.M, result.B
    # Fig. 18: demonstrations and the fitted reference.
    S = result.reference.duration
    s = np.linspace(0.0, S, 400)
    gx, _ = result.reference.evaluate_many(s)
    gx = np.asarray(gx)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for (i, j), ax in zip(((0, 1), (0, 2)), axs):
        for _, k in result.reference_trials:
            ax.plot(k.x[:, i], k.x[:, j], color="0.7", lw=0.6)
        ax.plot(gx[:, i], gx[:, j], color="red", lw=2.0, label="reference gamma(s)")
        ax.set_xlabel(f"{AXES[i]} [m]")
        ax.set_ylabel(f"{AXES[j]} [m]")
        ax.set_aspect("equal", adjustable="datalim")
    axs[0].legend(loc="best")
    fig.suptitle(f"Reference trajectory (A.1): S = {S:.2f} s, RMS distance of the demonstrations "
                 f"{1000 * result.reference_rms_m:.2f} mm")
    fig.tight_layout()
    fig.savefig(out("fig18_reference.png"), dpi=110)
    plt.close(fig)

    # Fig. 20: damping scatter.
    d = result.damping
    xd = d.regressors[0].reshape(-1)
    y = d.y.reshape(-1)
    idx = _subsample(len(y))
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.scatter(xd[idx], y[idx], s=2, alpha=0.3, label="samples (all axes)", rasterized=True)
    lim = np.array([xd.min(), xd.max()])
    ax.plot(lim, B * lim, color="red", lw=2, label=f"B = {B:.2f} N s/m (R^2 = {d.r2:.3f})")
    ax.set_xlabel("xd [m/s]")
    ax.set_ylabel("U_p - M xdd [N]")
    ax.set_title("Damping B given M (Eqs. 52-53)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out("fig20_damping_scatter.png"), dpi=110)
    plt.close(fig)

    # Fig. 21: damping fit over time, first reference trial.
    name, k = result.reference_trials[0]
    _fit_timeseries(plt, out("fig21_damping_timeseries.png"),
                    f"Damping fit over time ({os.path.basename(name)}): B = {B:.2f} N s/m",
                    k.t, k.force - M * k.xdd, B * k.xd, "U_p - M xdd (measured)", "B xd (predicted)")

    # Figs. 22-23: PD fits over time, first verbal / physical trial.
    for fname, cond, fit, label in (("fig22_verbal_fit.png", "verbal_only", result.verbal, "v"),
                                    ("fig23_physical_fit.png", "physical_only", result.physical, "p")):
        te = next(t for t in result.trial_errors if t.condition == cond)
        K, Bd = fit.coefficients
        _fit_timeseries(plt, out(fname),
                        f"{cond} ({os.path.basename(te.name)}): K_{label} = {K:.2f} N/m, "
                        f"B_{label} = {Bd:.2f} N s/m\n(R^2 = {fit.r2:.3f} over all {cond} trials)",
                        te.kin.t, M * te.kin.xdd + B * te.kin.xd, K * te.e + Bd * te.ed,
                        "M xdd + B xd (measured)", f"K_{label} e + B_{label} ed (predicted)")

    # Fig. 24: transition probabilities vs |U_p| for |U_v| = 0 and 1.
    tr = result.transitions
    up_max = float(np.percentile(tr.inputs[:, 0], 99)) if len(tr.inputs) else 1.0
    up = np.linspace(0.0, max(up_max, 1e-3), 200)
    fig, axs = plt.subplots(4, 4, figsize=(13, 11), sharex=True)
    for uv, color in ((0.0, "tab:blue"), (1.0, "tab:red")):
        P = tr.probabilities(up, np.full_like(up, uv))
        P0 = transition_probabilities(*truth, up, np.full_like(up, uv)) if truth is not None else None
        for i in range(4):
            for j in range(4):
                ax = axs[i, j]
                ax.plot(up, P[:, i, j], color=color, label=f"|U_v| = {uv:g} N")
                if P0 is not None:
                    ax.plot(up, P0[:, i, j], color=color, ls="--", lw=1, label=f"true, |U_v| = {uv:g} N")
    for i in range(4):
        for j in range(4):
            ax = axs[i, j]
            ax.set_title(f"{STATE_NAMES[i]} -> {STATE_NAMES[j]}  (n = {tr.counts[i, j]})", fontsize=9)
            ax.set_ylim(-0.02, 1.02)
            if i == 3:
                ax.set_xlabel("|U_p| [N]")
            if j == 0:
                ax.set_ylabel("probability")
    axs[0, 0].legend(fontsize=7, loc="center right")
    fig.suptitle(f"Transition probabilities (Eqs. 60-61), step {result.options.transition_dt_s} s")
    fig.tight_layout()
    fig.savefig(out("fig24_transitions.png"), dpi=100)
    plt.close(fig)

    # Figs. 25-27: observation densities.
    ob = result.observations
    dim = ob.z.shape[1]
    half = dim // 2 if ob.features == "error_vector" else 1
    groups = ((range(0, half), "fig25_observation_e.png", "e"),
              (range(half, 2 * half), "fig26_observation_ed.png", "ed"))
    for comps, fname, label in groups:
        fig, axs = plt.subplots(2, 2, figsize=(10, 7))
        for i, ax in enumerate(axs.ravel()):
            zi = ob.z[ob.state == i]
            for n_c, c in enumerate(comps):
                name = (f"{label}_{AXES[c % 3]}" if ob.features == "error_vector" else f"log|{label}|")
                color = f"C{n_c}"
                ax.hist(zi[:, c], bins=60, density=True, alpha=0.35, color=color, label=name)
                mu, sd = ob.mean[i, c], np.sqrt(ob.covariance[i, c, c])
                g = np.linspace(mu - 4 * sd, mu + 4 * sd, 200)
                ax.plot(g, np.exp(-0.5 * ((g - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)), lw=1.5, color=color)
            ax.set_title(f"state (P,V) = {STATE_NAMES[i]}, n = {ob.counts[i]}", fontsize=9)
            ax.legend(fontsize=7)
        unit = "[m]" if label == "e" else "[m/s]"
        fig.suptitle(f"Observation model, marginals of {label} ({ob.features}, "
                     f"{'values ' + unit if ob.features == 'error_vector' else 'log of the norm'}) with the ML Gaussian (Eq. 64)")
        fig.tight_layout()
        fig.savefig(out(fname), dpi=100)
        plt.close(fig)

    i0, i1 = 0, half
    fig, axs = plt.subplots(2, 2, figsize=(10, 8))
    for i, ax in enumerate(axs.ravel()):
        zi = ob.z[ob.state == i]
        idx = _subsample(len(zi), 2000)
        ax.scatter(zi[idx, i0], zi[idx, i1], s=2, alpha=0.3)
        mu = ob.mean[i, [i0, i1]]
        C = ob.covariance[i][np.ix_([i0, i1], [i0, i1])]
        span = 4 * np.sqrt(np.diag(C))
        gx_, gy_ = np.meshgrid(np.linspace(mu[0] - span[0], mu[0] + span[0], 120),
                               np.linspace(mu[1] - span[1], mu[1] + span[1], 120))
        D = np.stack([gx_ - mu[0], gy_ - mu[1]], axis=-1)
        q = np.einsum("...i,ij,...j->...", D, np.linalg.inv(C), D)
        ax.contour(gx_, gy_, np.exp(-0.5 * q) / (2 * np.pi * np.sqrt(np.linalg.det(C))), levels=6, colors="red")
        names = (("e_x", "ed_x") if ob.features == "error_vector" else ("log|e|", "log|ed|"))
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(f"state (P,V) = {STATE_NAMES[i]}", fontsize=9)
    fig.suptitle("Observation model: joint density of two features with the fitted Gaussian (Eq. 63)")
    fig.tight_layout()
    fig.savefig(out("fig27_observation_2d.png"), dpi=80)
    plt.close(fig)
    return written
