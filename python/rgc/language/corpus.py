"""The force-phrase corpus: one row per trial (a person told a phrase, and the force they pushed).

File format (CSV, UTF-8, header row, one trial per row; docs/language.md):

    participant,trial,text,adverb,direction,dt,force
    P01,0,push gently to the right,softly,right,0.01,"[[0.01,-0.2,0.0],[...],...]"

* ``participant``: non-empty id; ``trial``: integer; ``text``: the phrase as said;
* ``adverb``: one of the 12 adverbs or ``none``; ``direction``: one of the 18 direction names;
* ``dt``: sample period [s] > 0; ``force``: JSON array of [f_forward, f_left, f_up] samples in the
  user frame [N] (at least 2 samples, all finite).

Malformed rows raise :class:`rgc.ConfigError` naming the file, the row (1 = first data row) and
the field. :func:`generate_corpus` writes the default corpus from the phrase-to-force model.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

import rgc

from .l2f import LanguageToForce, PersonTraits, PhraseForceParams
from .vocabulary import ADVERBS, DIRECTIONS, PhraseError, PhraseLibrary, check_adverb, default_library

COLUMNS = ("participant", "trial", "text", "adverb", "direction", "dt", "force")
"""Column names of a corpus file, in order."""


@dataclass(frozen=True)
class CorpusTrial:
    """One corpus row: ``force`` is (N, 3) [N] in the user frame sampled every ``dt`` [s]."""

    participant: str
    trial: int
    text: str
    adverb: str | None
    direction: str
    dt: float
    force: np.ndarray


def write_corpus(trials: Iterable[CorpusTrial], path: str | Path, decimals: int = 4) -> None:
    """Write trials to a corpus CSV file (force rounded to ``decimals``)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for tr in trials:
            force = np.round(np.asarray(tr.force, dtype=float), decimals).tolist()
            w.writerow([tr.participant, tr.trial, tr.text, tr.adverb or "none", tr.direction,
                        repr(float(tr.dt)), json.dumps(force, separators=(",", ":"))])


def read_corpus(path: str | Path) -> list[CorpusTrial]:
    """Read a corpus CSV file; any malformed row raises rgc.ConfigError naming file, row, field."""
    p = Path(path)
    trials: list[CorpusTrial] = []
    with open(p, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise rgc.ConfigError(f"{p}: empty corpus file (expected header {','.join(COLUMNS)})") from None
        if tuple(h.strip() for h in header) != COLUMNS:
            raise rgc.ConfigError(f"{p}: header must be {','.join(COLUMNS)}, got {','.join(header)}")
        for row_no, row in enumerate(reader, start=1):
            if not row:
                continue
            where = f"{p}: row {row_no}"
            if len(row) != len(COLUMNS):
                raise rgc.ConfigError(f"{where}: expected {len(COLUMNS)} fields, got {len(row)}")
            participant, trial, text, adverb, direction, dt, force = row
            if not participant.strip():
                raise rgc.ConfigError(f"{where}: field 'participant' is empty")
            try:
                trial_i = int(trial)
            except ValueError:
                raise rgc.ConfigError(f"{where}: field 'trial' is not an integer: {trial!r}") from None
            try:
                adverb_v = check_adverb(adverb.strip())
            except PhraseError as exc:
                raise rgc.ConfigError(f"{where}: field 'adverb': {exc}") from None
            if direction.strip() not in DIRECTIONS:
                raise rgc.ConfigError(f"{where}: field 'direction': unknown direction {direction!r}")
            try:
                dt_v = float(dt)
            except ValueError:
                dt_v = float("nan")
            if not (np.isfinite(dt_v) and dt_v > 0):
                raise rgc.ConfigError(f"{where}: field 'dt' must be a number > 0 [s], got {dt!r}")
            try:
                f = np.asarray(json.loads(force), dtype=float)
            except (json.JSONDecodeError, ValueError, TypeError) as exc:
                raise rgc.ConfigError(f"{where}: field 'force' is not a JSON array of numbers: {exc}") from None
            if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 2:
                raise rgc.ConfigError(f"{where}: field 'force' must be N x 3 with N >= 2, got shape {f.shape}")
            if not np.all(np.isfinite(f)):
                raise rgc.ConfigError(f"{where}: field 'force' has a non-finite value")
            trials.append(CorpusTrial(participant.strip(), trial_i, text, adverb_v, direction.strip(), dt_v, f))
    if not trials:
        raise rgc.ConfigError(f"{p}: the corpus has no rows")
    return trials


DEFAULT_CORPUS_SEED = 20240517
"""Seed of the shipped default corpus."""


def generate_corpus(participants: int = 10, seed: int = DEFAULT_CORPUS_SEED, dt: float = 0.01,
                    params: PhraseForceParams | None = None,
                    library: PhraseLibrary | None = None, first_participant: int = 1) -> list[CorpusTrial]:
    """A synthetic force-phrase corpus from the phrase-to-force model (:mod:`rgc.language.l2f`).

    ``participants`` people, each drawn from the model's population, each told every
    (adverb, direction) of the vocabulary once (13 x 18 = 234 trials) in a random order, with a
    phrasing drawn from the library; the recorded force is that person's push plus trial noise.
    Deterministic for a seed. Participant ids are ``P01``, ``P02``, ... from ``first_participant``."""
    params = params or PhraseForceParams()
    library = library or default_library()
    rng = np.random.default_rng(seed)
    cells = [(a, d) for a in (None, *ADVERBS) for d in DIRECTIONS]
    out: list[CorpusTrial] = []
    for k in range(participants):
        pid = f"P{first_participant + k:02d}"
        person = PersonTraits.sample(rng, params)
        l2f = LanguageToForce(params, person=person)
        for trial, idx in enumerate(rng.permutation(len(cells))):
            adverb, direction = cells[idx]
            options = library.phrasings(adverb, direction)
            text = options[int(rng.integers(len(options)))].text
            force = l2f.profile_for(adverb, direction, dt, rng)
            out.append(CorpusTrial(pid, trial, text, adverb, direction, dt, force))
    return out


def split_by_participant(trials: Sequence[CorpusTrial], test_participants: Iterable[str]
                         ) -> tuple[list[CorpusTrial], list[CorpusTrial]]:
    """(train, test): the trials of ``test_participants`` held out."""
    held = set(test_participants)
    return [t for t in trials if t.participant not in held], [t for t in trials if t.participant in held]
