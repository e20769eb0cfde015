"""Wiring helpers for the simulated learner (docs/learner.md, "Wiring it into a trial").

The learner is rgc.SimulatedLearner (C++). What it hears reaches it through :func:`listen`: the
text is read by the language layer's phrase-to-force model with the learner's OWN random generator,
and only that reading (plus onset, duration and text) is handed to the C++ learner.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np

from .. import _core
from .population import learner_params, trial_seeds


class PhraseReader(Protocol):
    """What :func:`listen` needs from the language layer (rgc.language.LanguageToForce)."""

    def profile(self, text: str, dt: float, rng: np.random.Generator | None = None) -> np.ndarray: ...


def make_learner(participant: dict[str, Any], P: float, V: float, path_t, path_x, repetitions: int = 3,
                 trial_key: tuple[int, ...] = (), **capacity: int) -> tuple[_core.SimulatedLearner, np.random.Generator]:
    """The learner of one trial and its reading rng.

    `participant` comes from :func:`rgc.sim.sample_participants`; (P, V) is the regime the trial asks
    it to exhibit; `path_t` (K,) [s] and `path_x` (K, 3) [m] one forward pass of the exercise it was
    shown; `trial_key` names the trial for :func:`rgc.sim.trial_seeds`. `capacity` may set
    ``utterance_capacity`` and ``samples_per_utterance``.
    """
    seed, reading_rng = trial_seeds(participant, *trial_key)
    learner = _core.SimulatedLearner(learner_params(participant), float(P), float(V),
                                     np.asarray(path_t, dtype=float), np.asarray(path_x, dtype=float),
                                     repetitions=int(repetitions), seed=seed, **capacity)
    return learner, reading_rng


def make_reader(participant: dict[str, Any], params=None, frame=None):
    """The participant's own reading of language: a ``rgc.language.LanguageToForce`` for one person.

    The person's strength, tempo and direction bias are drawn once from its ``reading_seed`` (the
    same person in every trial; trial-to-trial variation comes from the ``rng`` given to
    :func:`listen`). The person's reaction delay is set to 0 because the learner applies its own
    ``reaction_delay_s`` (docs/learner.md, L8); counting both would delay it twice. `params` and
    `frame` are passed to LanguageToForce (phrase-force model parameters, user frame).
    """
    from ..language import LanguageToForce, PersonTraits

    base = LanguageToForce(params=params, frame=frame)
    rng = np.random.default_rng(np.random.SeedSequence([int(participant["reading_seed"]), 0xFFFFFFFF]))
    person = dataclasses.replace(PersonTraits.sample(rng, base.params), reaction_delay_s=0.0)
    return LanguageToForce(params=base.params, person=person, frame=frame)


def listen(learner: _core.SimulatedLearner, reader: PhraseReader, rng: np.random.Generator, onset: float,
           duration: float, text: str, dt: float = 0.01) -> _core.HearStatus:
    """The learner hears `text` (spoken at `onset` [s] for `duration` [s]).

    Its reading is ``reader.profile(text, dt, rng=rng)`` (a reader from :func:`make_reader`): an
    N x 3 force profile [N] in ``base``, which it acts on from onset + duration + its reaction delay.
    """
    profile = np.asarray(reader.profile(text, dt, rng=rng), dtype=float)
    if profile.ndim != 2 or profile.shape[1] != 3:
        raise _core.InvalidArgument(f"reader.profile({text!r}) returned shape {profile.shape}, expected (N, 3)")
    return learner.hear(float(onset), float(duration), text, profile, float(dt))
