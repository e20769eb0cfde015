"""Force to language (paper Sec. 4.9, Eq. (41)): sigma = Psi(u_v), the closest library utterance.

Profiles and phrases are embedded in one shared space (docs/language.md, "The embedding"):

* direction: the unit impulse u = J / |J|, J = sum_k f_k dt (the final value of the prototype's
  cumulative impulse); a phrase's direction part is the corpus mean of u for its direction;
* strength and temporal shape: z = [log |J|, log peak, log(rise + 0.05 s), log(duration + 0.05 s)]
  with peak = max of the force along u, rise = time from 10 % to 90 % of the peak, duration = time
  at or above half the peak; whitened by the pooled within-adverb covariance of the corpus, so the
  distance is Mahalanobis (linear discriminant analysis with equal priors); a phrase's part is the
  whitened corpus mean of z for its adverb.

The squared distance is the sum of the two parts, so the closest (adverb, direction) cell is the
closest direction and the closest adverb, each over its own centroids; the spoken text is one of
the library's phrasings for that cell.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

import rgc

from .corpus import CorpusTrial, generate_corpus, read_corpus, split_by_participant
from .parse import parse_phrase
from .vocabulary import (ADVERBS, DIRECTIONS, PhraseError, PhraseLibrary, UserFrame, Utterance,
                         default_library)

_ADVERB_KEYS: tuple[str | None, ...] = (None, *ADVERBS)
FEATURE_NAMES = ("log_impulse", "log_peak", "log_rise", "log_duration")
"""Names of the strength/shape features z."""
_TIME_EPS_S = 0.05  # [s] keeps log(rise), log(duration) finite for instantaneous shapes


def profile_features(f_user: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(u, z, |J|) of a profile (N, 3) [N] in the user frame: unit impulse direction, the four
    strength/shape features z (:data:`FEATURE_NAMES`) and the impulse norm [N s].

    Raises :class:`PhraseError` when the impulse is zero (nothing to describe)."""
    J = f_user.sum(axis=0) * dt  # [N s]
    jn = float(np.sqrt(J @ J))
    if not np.isfinite(jn) or jn <= 0.0:
        raise PhraseError(f"impulse norm {jn!r} N s: no direction to describe")
    u = J / jn
    fp = f_user @ u  # [N] along the impulse
    peak = float(fp.max())
    i10 = int(np.argmax(fp >= 0.1 * peak))
    i90 = int(np.argmax(fp >= 0.9 * peak))
    rise = max(0, i90 - i10) * dt
    duration = float(np.count_nonzero(fp >= 0.5 * peak)) * dt
    z = np.array([np.log(jn), np.log(peak), np.log(rise + _TIME_EPS_S), np.log(duration + _TIME_EPS_S)])
    return u, z, jn


def _as_profile(profile: np.ndarray, dt: float) -> np.ndarray:
    f = np.asarray(profile, dtype=float)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 2:
        raise rgc.InvalidArgument(f"profile must be N x 3 with N >= 2, got shape {f.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise rgc.InvalidArgument(f"dt must be > 0 [s], got {dt!r}")
    return f


class ForceToLanguage:
    """Psi: verbal-wrench profile -> closest utterance of the library (Eq. (41)).

    Build with :meth:`fit` (a corpus), :meth:`from_corpus_file` or :meth:`default` (the shipped
    synthetic corpus). ``frame`` maps base to the user frame; ``force_scale`` multiplies profiles
    before embedding (1 = profiles read as human pushing forces, as the corpus was recorded)."""

    def __init__(self, direction_centroids: np.ndarray, adverb_means: np.ndarray,
                 adverb_keys: Sequence[str | None], within_cov: np.ndarray,
                 library: PhraseLibrary | None = None, frame: UserFrame | None = None,
                 force_scale: float = 1.0, direction_keys: Sequence[str] = DIRECTIONS) -> None:
        self.direction_keys = tuple(direction_keys)
        self.direction_centroids = np.asarray(direction_centroids, dtype=float)  # (D, 3) unit
        self.adverb_keys = tuple(adverb_keys)
        self.adverb_means = np.asarray(adverb_means, dtype=float)  # (A, 4)
        self.within_cov = np.asarray(within_cov, dtype=float)      # (4, 4)
        if not (np.isfinite(force_scale) and force_scale > 0):
            raise rgc.ConfigError(f"force_scale must be > 0, got {force_scale!r}")
        self.force_scale = float(force_scale)
        self.library = library or default_library()
        self.frame = frame or UserFrame()
        # Whitening W with W Sigma W^T = I: Mahalanobis distance = Euclidean distance after W.
        L = np.linalg.cholesky(self.within_cov)
        self.whiten = np.linalg.inv(L)
        self.adverb_means_w = self.adverb_means @ self.whiten.T
        self._R = self.frame.R_base_user * self.force_scale  # base -> user and scale, one matmul

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def fit(cls, trials: Sequence[CorpusTrial], library: PhraseLibrary | None = None,
            frame: UserFrame | None = None, force_scale: float = 1.0,
            shrinkage: float = 1e-3) -> "ForceToLanguage":
        """Fit the centroids and the pooled within-adverb covariance from corpus trials (forces in
        the user frame). Every direction needs a trial; adverbs absent from the corpus are never
        chosen. ``shrinkage`` adds that fraction of the mean variance to the diagonal."""
        if not trials:
            raise rgc.ConfigError("cannot fit ForceToLanguage from an empty corpus")
        us, zs, dirs, advs = [], [], [], []
        for tr in trials:
            u, z, _ = profile_features(tr.force, tr.dt)
            us.append(u), zs.append(z), dirs.append(tr.direction), advs.append(tr.adverb)
        U, Z = np.array(us), np.array(zs)
        dirs_a = np.array(dirs)
        cents = []
        for d in DIRECTIONS:
            m = dirs_a == d
            if not m.any():
                raise rgc.ConfigError(f"corpus has no trial for direction {d!r}")
            c = U[m].mean(axis=0)
            cents.append(c / np.linalg.norm(c))
        keys = [a for a in _ADVERB_KEYS if a in set(advs)]
        means = np.array([Z[[x == a for x in advs]].mean(axis=0) for a in keys])
        resid = Z - means[[keys.index(a) for a in advs]]
        dof = max(1, len(Z) - len(keys))
        cov = resid.T @ resid / dof
        cov += shrinkage * np.trace(cov) / 4.0 * np.eye(4)
        return cls(np.array(cents), means, keys, cov, library=library, frame=frame,
                   force_scale=force_scale)

    @classmethod
    def from_corpus_file(cls, path: str | Path, **kwargs) -> "ForceToLanguage":
        """Fit from a corpus CSV file (:mod:`rgc.language.corpus` format)."""
        return cls.fit(read_corpus(path), **kwargs)

    _default_lock = threading.Lock()
    _default_fit: "ForceToLanguage | None" = None

    @classmethod
    def default(cls) -> "ForceToLanguage":
        """Fitted on the shipped synthetic corpus (:func:`generate_corpus` with its default seed:
        10 participants x 234 trials), generated on first use and kept for the process."""
        with cls._default_lock:
            if cls._default_fit is None:
                cls._default_fit = cls.fit(generate_corpus())
            return cls._default_fit

    # -- embedding ---------------------------------------------------------------------------
    def embed_profile(self, profile: np.ndarray, dt: float) -> np.ndarray:
        """7-vector embedding of a profile (N, 3) [N] in base: [u (3), W z (4)]."""
        f = _as_profile(profile, dt) @ self._R
        u, z, _ = profile_features(f, dt)
        return np.concatenate([u, self.whiten @ z])

    def embed_phrase(self, text: str) -> np.ndarray:
        """7-vector embedding of a phrase: its direction centroid and whitened adverb centroid.
        A phrase without a direction, or with an adverb the corpus lacks, raises PhraseError."""
        adverb, direction = parse_phrase(text)
        if direction is None:
            raise PhraseError(f"{text!r} names no direction: it has no place in the force space")
        if adverb not in self.adverb_keys:
            raise PhraseError(f"adverb {adverb!r} of {text!r} is not in the fitted corpus")
        return np.concatenate([self.direction_centroids[self.direction_keys.index(direction)],
                               self.adverb_means_w[self.adverb_keys.index(adverb)]])

    # -- decoding ----------------------------------------------------------------------------
    def classify_profile(self, profile: np.ndarray, dt: float) -> tuple[str | None, str]:
        """(adverb, direction) of the closest cell to a profile (N, 3) [N] in base."""
        e = self.embed_profile(profile, dt)
        return self._nearest(e)

    def _nearest(self, e: np.ndarray) -> tuple[str | None, str]:
        d = self.direction_keys[int(np.argmax(self.direction_centroids @ e[:3]))]
        diff = self.adverb_means_w - e[3:]
        a = self.adverb_keys[int(np.argmin(np.einsum("ij,ij->i", diff, diff)))]
        return a, d

    def describe(self, profile: np.ndarray, dt: float, variant: int = 0) -> Utterance:
        """The closest utterance (Eq. (41)) to a profile (N, 3) [N] in base sampled every dt [s].

        ``variant`` picks among the library's phrasings of the chosen cell (modulo their number),
        so a caller can vary the wording. Raises PhraseError for a zero profile."""
        adverb, direction = self.classify_profile(profile, dt)
        options = self.library.phrasings(adverb, direction)
        return options[variant % len(options)]

    def describe_impulse(self, impulse: np.ndarray, variant: int = 0) -> Utterance:
        """The closest direction-only utterance (no adverb) to an impulse 3-vector [N s] in base:
        an impulse carries no temporal shape, so no adverb is chosen."""
        J = np.asarray(impulse, dtype=float).reshape(3) @ self.frame.R_base_user
        jn = float(np.linalg.norm(J))
        if not np.isfinite(jn) or jn <= 0:
            raise PhraseError(f"impulse norm {jn!r} N s: no direction to describe")
        d = self.direction_keys[int(np.argmax(self.direction_centroids @ (J / jn)))]
        options = self.library.phrasings(None, d)
        return options[variant % len(options)]


@dataclass(frozen=True)
class LanguageEvaluation:
    """Leave-participants-out accuracy: fractions in [0, 1], trial counts and per-fold figures."""

    direction_accuracy: float
    adverb_accuracy: float
    cell_accuracy: float
    n_trials: int
    n_participants: int
    folds: tuple[dict, ...]
    adverb_confusion: dict

    def as_dict(self) -> dict:
        """Plain-dict form (for JSON)."""
        return {"direction_accuracy": self.direction_accuracy, "adverb_accuracy": self.adverb_accuracy,
                "cell_accuracy": self.cell_accuracy, "n_trials": self.n_trials,
                "n_participants": self.n_participants, "folds": list(self.folds),
                "adverb_confusion": self.adverb_confusion}


def evaluate_leave_participants_out(trials: Sequence[CorpusTrial], folds: int = 5) -> LanguageEvaluation:
    """Split the participants (sorted) into ``folds`` groups; fit on the others, test on each
    group; report pooled direction, adverb and (adverb, direction) accuracy."""
    participants = sorted({t.participant for t in trials})
    if folds < 2 or folds > len(participants):
        raise rgc.ConfigError(f"folds must be in [2, {len(participants)}] (participants), got {folds}")
    groups = np.array_split(np.array(participants, dtype=object), folds)
    n_dir = n_adv = n_cell = n = 0
    per_fold = []
    confusion: dict[str, dict[str, int]] = {}
    for g in groups:
        train, test = split_by_participant(trials, list(g))
        model = ForceToLanguage.fit(train)
        fd = fa = fc = 0
        for tr in test:
            a, d = model._nearest(_embed_user(model, tr))
            fd += d == tr.direction
            fa += a == tr.adverb
            fc += (a == tr.adverb) and (d == tr.direction)
            row = confusion.setdefault(tr.adverb or "none", {})
            row[a or "none"] = row.get(a or "none", 0) + 1
        per_fold.append({"test_participants": list(g), "n_trials": len(test),
                         "direction_accuracy": fd / len(test), "adverb_accuracy": fa / len(test)})
        n_dir, n_adv, n_cell, n = n_dir + fd, n_adv + fa, n_cell + fc, n + len(test)
    return LanguageEvaluation(n_dir / n, n_adv / n, n_cell / n, n, len(participants),
                              tuple(per_fold), confusion)


def _embed_user(model: ForceToLanguage, tr: CorpusTrial) -> np.ndarray:
    u, z, _ = profile_features(tr.force, tr.dt)  # corpus forces are already in the user frame
    return np.concatenate([u, model.whiten @ z])
