"""Low-pass filtering, numerical differentiation and resampling of recorded signals.

Velocities and accelerations are obtained by central differences (``numpy.gradient``, second
order) of the position after a zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``).
Differentiation multiplies measurement noise by ``omega`` per derivative, so without the filter
the acceleration of a motion-capture signal is dominated by noise. The defaults are a 4th-order
filter at 6 Hz: the exercise's cycles last seconds (fundamental about 0.2 Hz) and corrective
motions stay below about 2 Hz, so 6 Hz passes them unattenuated (gain > 0.99 below 3 Hz) while
cutting the noise that the second derivative would amplify most. Zero phase (forward-backward)
keeps x, xd and xdd aligned in time with the force, which Eqs. (52), (56) and (58) compare
sample by sample. The same filter is applied to the force, so that both sides of the regressions
see the same (linear) filter and the fitted coefficients are unaffected by it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal as sps


@dataclass(frozen=True)
class FilterOptions:
    """Zero-phase Butterworth low-pass applied before differentiation."""

    cutoff_hz: float = 6.0  #: [Hz] -3 dB frequency of the single pass (zero-phase: -6 dB overall)
    order: int = 4          #: order of the single pass (the forward-backward filter doubles it)
    #: [s] dropped at both ends of every trial before the regressions: the forward-backward
    #: filter's start-up transients (and a trial that starts in motion) distort the derivatives
    #: there; the 4th-order 6 Hz filter's impulse response has decayed well within 0.5 s.
    edge_trim_s: float = 0.5

    def validate(self, rate_hz: float, where: str) -> None:
        from .data import DataError

        if not self.cutoff_hz > 0:
            raise DataError(f"{where}: filter cutoff must be > 0 Hz, got {self.cutoff_hz}")
        if not 1 <= self.order <= 12:
            raise DataError(f"{where}: filter order must be in [1, 12], got {self.order}")
        if not self.edge_trim_s >= 0:
            raise DataError(f"{where}: edge trim must be >= 0 s, got {self.edge_trim_s}")
        if self.cutoff_hz >= 0.5 * rate_hz:
            raise DataError(f"{where}: filter cutoff {self.cutoff_hz} Hz is not below the Nyquist "
                            f"frequency {0.5 * rate_hz:.3g} Hz of a {rate_hz:.4g} Hz recording")


def uniform_grid(t: np.ndarray, tolerance: float = 0.01) -> tuple[np.ndarray, bool]:
    """A uniform time grid over ``t`` at its median step; ``(grid, resampled)``. When every step
    is within ``tolerance`` (relative) of the median, ``t`` itself is returned."""
    dt = np.diff(t)
    h = float(np.median(dt))
    if np.all(np.abs(dt - h) <= tolerance * h):
        return t, False
    n = int(np.floor((t[-1] - t[0]) / h + 1e-9)) + 1
    return t[0] + h * np.arange(n), True


def interp_columns(t_new: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``y`` (N, k) from ``t`` to ``t_new``."""
    y = np.asarray(y, float)
    if y.ndim == 1:
        return np.interp(t_new, t, y)
    return np.column_stack([np.interp(t_new, t, y[:, j]) for j in range(y.shape[1])])


def hold_labels(t_new: np.ndarray, t: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Zero-order hold: the label of the last sample at or before each ``t_new``."""
    idx = np.searchsorted(t, t_new, side="right") - 1
    return np.asarray(labels)[np.clip(idx, 0, len(t) - 1)]


def lowpass(y: np.ndarray, rate_hz: float, options: FilterOptions, where: str = "signal") -> np.ndarray:
    """Zero-phase Butterworth low-pass of each column of ``y`` sampled uniformly at ``rate_hz``.
    \\raises DataError when the options do not fit the rate or the signal is too short."""
    from .data import DataError

    options.validate(rate_hz, where)
    sos = sps.butter(options.order, options.cutoff_hz, btype="low", fs=rate_hz, output="sos")
    y = np.asarray(y, float)
    padlen = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    if y.shape[0] <= padlen:
        raise DataError(f"{where}: {y.shape[0]} samples is too short for the order-{options.order} "
                        f"filter (needs more than {padlen})")
    return sps.sosfiltfilt(sos, y, axis=0)


@dataclass
class Kinematics:
    """Filtered position and its derivatives on a uniform grid; all (N, 3) in base, SI."""

    t: np.ndarray        #: [s] uniform grid
    x: np.ndarray        #: [m] filtered position
    xd: np.ndarray       #: [m/s]
    xdd: np.ndarray      #: [m/s^2]
    force: np.ndarray    #: [N] filtered force
    P: np.ndarray | None = None  #: labels on the grid (zero-order hold), or None
    V: np.ndarray | None = None

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(self.t[1] - self.t[0])

    def trimmed(self, edge_s: float, where: str = "trial") -> "Kinematics":
        """The samples more than ``edge_s`` [s] from both ends. \raises DataError if none left."""
        from .data import DataError

        keep = (self.t >= self.t[0] + edge_s) & (self.t <= self.t[-1] - edge_s)
        if keep.sum() < 2:
            raise DataError(f"{where}: {self.t[-1] - self.t[0]:.3g} s long, nothing is left after "
                            f"dropping {edge_s} s at each end (filter edge trim)")
        pick = lambda a: None if a is None else a[keep]  # noqa: E731
        return Kinematics(t=self.t[keep], x=self.x[keep], xd=self.xd[keep], xdd=self.xdd[keep],
                          force=self.force[keep], P=pick(self.P), V=pick(self.V))


def kinematics(trial, options: FilterOptions) -> Kinematics:
    """Resample a trial to a uniform grid (only when its sampling is not uniform), low-pass its
    position and force, and differentiate the position twice (central differences)."""
    t, resampled = uniform_grid(trial.t)
    x = interp_columns(t, trial.t, trial.x) if resampled else trial.x
    f = interp_columns(t, trial.t, trial.force) if resampled else trial.force
    rate = 1.0 / float(np.mean(np.diff(t)))
    xf = lowpass(x, rate, options, where=trial.path)
    ff = lowpass(f, rate, options, where=trial.path)
    xd = np.gradient(xf, t, axis=0, edge_order=2)
    xdd = np.gradient(xd, t, axis=0, edge_order=2)
    P = V = None
    if trial.annotated:
        P = hold_labels(t, trial.t, trial.P) if resampled else trial.P
        V = hold_labels(t, trial.t, trial.V) if resampled else trial.V
    return Kinematics(t=t, x=xf, xd=xd, xdd=xdd, force=ff, P=P, V=V)
