"""The built-in exercise: a synthetic therapist demonstration of a seated shoulder-flexion sweep.

rgc's default study needs a reference path that ships with the package. The authors' recorded
path (``shared/data/reference_path.csv``) is not redistributed with rgc, so the default is made the
way the paper made its own (App. A.1): from a recording of a therapist's demonstration cycles,
through :meth:`rgc.ReferenceTrajectory.from_cycles`. The demonstration is synthetic and
documented here (docs/learner.md, "The exercise"):

- The hand rests on the desk and sweeps an arc about the shoulder, as in the authors' path: an arc
  of radius ``radius_m`` = 0.50 m over ``sweep_deg`` = 45 deg (0.39 m of path, the length of the
  recorded one), in the horizontal plane with a gentle 1 cm rise mid-way.
- Each cycle goes out in ``pass_s`` = 5.0 s (the recorded path lasts 4.95 s) with a minimum-jerk
  time law (Flash & Hogan 1985, the classic model of a practised point-to-point reach), rests
  0.5 s, comes back the same way and rests again.
- Cycle-to-cycle variability like a person's: amplitude +-3 %, duration +-8 % (1 sd), a lateral
  wobble of 2 mm; motion-capture noise 0.5 mm at 200 Hz (the paper's sampling rate).
- The start of the sweep is placed at ``start`` (the robot's start TCP position, in base).

Any recorded path can replace it: ``ReferenceTrajectory.from_csv(path, start=...)``.
"""
from __future__ import annotations

import numpy as np

DEFAULTS = dict(radius_m=0.50, sweep_deg=45.0, rise_m=0.01, pass_s=5.0, rest_s=0.5, cycles=12,
                rate_hz=200.0, amplitude_sd=0.03, duration_sd=0.08, wobble_m=0.002, noise_m=0.0005)


def _min_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def sweep(phase: np.ndarray, radius_m: float, sweep_deg: float, rise_m: float) -> np.ndarray:
    """Points of the sweep at phase in [0, 1] (K x 3) [m], relative to its start.

    The shoulder sits at +radius along y from the start, so the hand moves toward -x and +y, as on
    the recorded path: x = -R sin(a), y = R (1 - cos(a)), z = rise sin(pi phase), a = sweep phase.
    """
    ang = np.radians(sweep_deg) * phase
    return np.stack([-radius_m * np.sin(ang), radius_m * (1.0 - np.cos(ang)), rise_m * np.sin(np.pi * phase)], axis=1)


def demonstration(seed: int = 0, start=(0.0, 0.0, 0.0), **overrides) -> tuple[np.ndarray, np.ndarray]:
    """A seeded synthetic demonstration recording: (t [s], x [m], K x 3) of ``cycles`` cycles."""
    p = dict(DEFAULTS)
    unknown = set(overrides) - set(p)
    if unknown:
        raise ValueError(f"unknown exercise parameter(s): {', '.join(sorted(unknown))}")
    p.update(overrides)
    rng = np.random.default_rng(seed)
    dt = 1.0 / p["rate_hz"]
    segments = []
    for _ in range(int(p["cycles"])):
        amp = 1.0 + p["amplitude_sd"] * rng.standard_normal()
        dur = p["pass_s"] * (1.0 + p["duration_sd"] * rng.standard_normal())
        wobble = p["wobble_m"] * rng.standard_normal()
        n_pass = int(round(dur / dt))
        n_rest = int(round(p["rest_s"] / dt))
        u = np.arange(n_pass) / n_pass
        out = _min_jerk(u)
        phase = np.concatenate([np.zeros(n_rest), out, np.ones(n_rest), out[::-1]])
        pts = sweep(phase * amp, p["radius_m"], p["sweep_deg"], p["rise_m"])
        pts[:, 2] += wobble * np.sin(np.pi * phase)
        segments.append(pts)
    x = np.concatenate(segments + [np.zeros((int(round(p["rest_s"] / dt)), 3))])
    x = x + np.asarray(start, dtype=float) + p["noise_m"] * rng.standard_normal(x.shape)
    t = np.arange(len(x)) * dt
    return t, x
