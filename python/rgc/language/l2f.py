"""Language to force: how a person pushes when told a phrase (the phrase-to-force generative model).

The same model writes the default force-phrase corpus (:func:`rgc.language.corpus.generate_corpus`)
and is how the simulated learner reads what it hears. Every parameter and the reason for its
value is in docs/language.md ("The phrase-to-force model"). In short, in the user frame:

    f(t) = a * s(t - t0) * u + n(t),     t in [0, horizon)

* u: the phrase's direction (two-axis directions mix their axes with weight w ~ 0.5), turned by a
  per-person bias and a per-trial error;
* s: a raised-cosine rise over ``rise_s``, a plateau of ``hold_s``, a raised-cosine fall over
  ``fall_s = fall_per_rise * rise_s + fall_min_s``; the three times scale with the person's tempo;
* a: the adverb's peak force times the person's strength (lognormal factors);
* t0: the person's reaction delay; n(t): white sensor noise [N].
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

import rgc

from .parse import parse_phrase
from .vocabulary import ADVERBS, AXES, UserFrame, check_adverb

# Adverb -> (peak force [N], rise time [s], plateau [s]). None = no adverb. See docs/language.md.
ADVERB_SHAPES: dict[str | None, tuple[float, float, float]] = {
    None: (8.5, 0.35, 1.2),             # a plain push
    "slightly": (3.5, 0.35, 0.5),       # small and brief: a nudge
    "lightly": (3.5, 0.35, 2.0),        # small but held
    "softly": (5.5, 0.9, 1.2),          # low, eased in (also said "gently")
    "smoothly": (8.5, 1.4, 1.6),        # moderate, eased in, even
    "gradually": (8.5, 2.2, 0.4),       # ramps over most of the window
    "slowly": (5.5, 2.2, 1.2),          # low, long slow ramp
    "quickly": (8.5, 0.12, 0.5),        # fast onset, short
    "sharply": (20.0, 0.12, 0.4),       # fast, strong, brief
    "immediately": (8.5, 0.12, 2.0),    # fast onset, held
    "harshly": (20.0, 0.12, 1.5),       # very strong and abrupt, held
    "greatly": (20.0, 0.9, 1.2),        # very strong, eased in
    "significantly": (13.0, 0.9, 2.0),  # strong, held
}
"""Nominal temporal shape of each adverb: (peak [N], rise [s], hold [s])."""


@dataclass(frozen=True)
class PhraseForceParams:
    """Constants of the phrase-to-force model (units in the names; defaults in docs/language.md)."""

    horizon_s: float = 4.0               # [s] length of a profile (the corpus's 4 s recordings)
    reaction_delay_s: float = 0.30       # [s] mean reaction delay t0 of a person
    reaction_delay_person_sd_s: float = 0.05   # [s] between persons
    reaction_delay_trial_sd_s: float = 0.05    # [s] trial to trial
    fall_per_rise: float = 0.6           # fall time = fall_per_rise * rise + fall_min_s
    fall_min_s: float = 0.2              # [s]
    strength_person_sd: float = 0.25     # log-sd of a person's strength factor
    strength_trial_sd: float = 0.15      # log-sd trial to trial
    tempo_person_sd: float = 0.15        # log-sd of a person's time scale
    tempo_trial_sd: float = 0.15         # log-sd trial to trial
    direction_person_sd_deg: float = 5.0  # [deg] per-axis sd of a person's direction bias
    direction_trial_sd_deg: float = 6.0   # [deg] per-axis sd trial to trial
    mix_trial_sd: float = 0.05           # sd of the two-axis mixing weight around 0.5
    noise_sd_N: float = 0.15             # [N] white noise per axis per sample

    @staticmethod
    def from_dict(d: dict) -> "PhraseForceParams":
        """Build from a dict; unknown keys or non-finite/negative values raise rgc.ConfigError."""
        names = {f.name for f in fields(PhraseForceParams)}
        for k, v in d.items():
            if k not in names:
                raise rgc.ConfigError(f"phrase-force model: unknown key {k!r}")
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise rgc.ConfigError(f"phrase-force model: {k} must be a finite number >= 0, got {v!r}")
        p = PhraseForceParams(**{k: float(v) for k, v in d.items()})
        if p.horizon_s <= 0:
            raise rgc.ConfigError("phrase-force model: horizon_s must be > 0")
        return p


@dataclass(frozen=True)
class PersonTraits:
    """One person's way of pushing: strength and tempo factors, reaction delay [s] and a small
    direction bias (a rotation, 3x3, of the intended direction in the user frame)."""

    strength: float = 1.0
    tempo: float = 1.0
    reaction_delay_s: float = 0.30
    R_bias: np.ndarray = field(default_factory=lambda: np.eye(3))

    @staticmethod
    def sample(rng: np.random.Generator, params: PhraseForceParams = PhraseForceParams()) -> "PersonTraits":
        """Draw a person from the population of the model."""
        return PersonTraits(
            strength=float(np.exp(rng.normal(0.0, params.strength_person_sd))),
            tempo=float(np.exp(rng.normal(0.0, params.tempo_person_sd))),
            reaction_delay_s=float(max(0.0, rng.normal(params.reaction_delay_s,
                                                         params.reaction_delay_person_sd_s))),
            R_bias=_small_rotation(rng, np.deg2rad(params.direction_person_sd_deg)),
        )


def _small_rotation(rng: np.random.Generator, sd_rad: float) -> np.ndarray:
    w = rng.normal(0.0, sd_rad, 3)
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def envelope(t: np.ndarray, rise_s: float, hold_s: float, fall_s: float) -> np.ndarray:
    """Unit envelope s(t): raised-cosine rise over rise_s, plateau hold_s, raised-cosine fall."""
    s = np.zeros_like(t)
    r = (t >= 0) & (t < rise_s)
    s[r] = 0.5 - 0.5 * np.cos(np.pi * t[r] / rise_s)
    h = (t >= rise_s) & (t < rise_s + hold_s)
    s[h] = 1.0
    t_f = t - rise_s - hold_s
    f = (t_f >= 0) & (t_f < fall_s)
    s[f] = 0.5 + 0.5 * np.cos(np.pi * t_f[f] / fall_s)
    return s


class LanguageToForce:
    """How a person pushes when told a phrase: ``profile(text, dt, rng=None) -> (N, 3)`` [N].

    ``person`` fixes whose push it is (:meth:`PersonTraits.sample`); without one, each call with an
    ``rng`` draws a fresh person (a random member of the population) and without ``rng`` the
    average person's noiseless push is returned. ``rng`` adds trial-to-trial variation. Profiles
    are in ``base`` (``frame`` maps the user frame's directions; default identity)."""

    def __init__(self, params: PhraseForceParams | dict | None = None,
                 person: PersonTraits | None = None, frame: UserFrame | None = None) -> None:
        if isinstance(params, dict):
            params = PhraseForceParams.from_dict(params)
        self.params = params or PhraseForceParams()
        self.person = person
        self.frame = frame or UserFrame()

    def profile(self, text: str, dt: float, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, 3) force [N] in base over the horizon, N = round(horizon_s / dt), for a phrase.

        A phrase without a direction (encouragement) gives zeros: nothing to push. Opposite
        directions raise :class:`rgc.language.PhraseError` (from :func:`parse_phrase`)."""
        adverb, direction = parse_phrase(text)
        return self.profile_for(adverb, direction, dt, rng)

    def profile_for(self, adverb: str | None, direction: str | None, dt: float,
                    rng: np.random.Generator | None = None) -> np.ndarray:
        """As :meth:`profile`, from an (adverb, direction) of the vocabulary."""
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise rgc.InvalidArgument(f"dt must be a finite number > 0 [s], got {dt!r}")
        p = self.params
        n = max(1, int(round(p.horizon_s / dt)))
        adverb = check_adverb(adverb)
        if direction is None:
            return np.zeros((n, 3))
        t = np.arange(n) * dt
        person = self.person
        if person is None:
            person = PersonTraits.sample(rng, p) if rng is not None else PersonTraits(
                reaction_delay_s=p.reaction_delay_s)
        peak, rise, hold = ADVERB_SHAPES[adverb]
        axes = [np.array(AXES[a]) for a in direction.split("-")]
        strength, tempo, delay, w = person.strength, person.tempo, person.reaction_delay_s, 0.5
        R = person.R_bias
        if rng is not None:
            strength *= np.exp(rng.normal(0.0, p.strength_trial_sd))
            tempo *= np.exp(rng.normal(0.0, p.tempo_trial_sd))
            delay = max(0.0, delay + rng.normal(0.0, p.reaction_delay_trial_sd_s))
            w = float(np.clip(rng.normal(0.5, p.mix_trial_sd), 0.25, 0.75))
            R = _small_rotation(rng, np.deg2rad(p.direction_trial_sd_deg)) @ R
        u = axes[0] if len(axes) == 1 else w * axes[0] + (1.0 - w) * axes[1]
        u = R @ (u / np.linalg.norm(u))
        rise_s = rise * tempo
        s = envelope(t - delay, rise_s, hold * tempo, p.fall_per_rise * rise_s + p.fall_min_s)
        f_user = (peak * strength) * s[:, None] * u[None, :]
        if rng is not None and p.noise_sd_N > 0:
            f_user = f_user + rng.normal(0.0, p.noise_sd_N, f_user.shape)
        return self.frame.to_base(f_user)


__all__ = ["ADVERB_SHAPES", "PhraseForceParams", "PersonTraits", "LanguageToForce", "envelope",
           "ADVERBS"]
