"""rgc.language: what the robot says and when (paper Sec. 2.5, 4.9, Appendix A).

* vocabulary and phrase library: :data:`ADVERBS`, :data:`DIRECTIONS`, :func:`load_library`
  (the shipped ``data/phrases.toml`` or a replacement), :class:`Utterance`, :class:`UserFrame`;
* free text: :func:`parse_phrase` -> (adverb, direction), :func:`classify` -> category;
* force to language: :class:`ForceToLanguage` (``describe(profile, dt) -> Utterance``), fitted
  from a force-phrase corpus (:func:`read_corpus`, :func:`generate_corpus`);
* language to force: :class:`LanguageToForce` (``profile(text, dt, rng) -> (N, 3)``);
* when to speak: :class:`SpeechPolicy`, :class:`SpeechPolicyConfig`;
* speech: :func:`speak_to_wav`, :func:`estimate_duration`, :func:`play_wav`.

docs/language.md describes the models, their parameters and the measured figures.
"""
from __future__ import annotations

from .corpus import CorpusTrial, generate_corpus, read_corpus, write_corpus
from .f2l import ForceToLanguage, LanguageEvaluation, evaluate_leave_participants_out, profile_features
from .l2f import ADVERB_SHAPES, LanguageToForce, PersonTraits, PhraseForceParams
from .parse import classify, parse_phrase
from .policy import SpeechPolicy, SpeechPolicyConfig
from .speech import (SpeechResult, audio_player, espeak_available, estimate_duration, play_wav,
                     speak_to_wav, wav_duration)
from .vocabulary import (ADVERBS, DIRECTIONS, PhraseError, PhraseLibrary, UserFrame, Utterance,
                         default_library, direction_vector, load_library)

__all__ = [
    "ADVERBS", "ADVERB_SHAPES", "DIRECTIONS", "CorpusTrial", "ForceToLanguage", "LanguageEvaluation",
    "LanguageToForce", "PersonTraits", "PhraseError", "PhraseForceParams", "PhraseLibrary",
    "SpeechPolicy", "SpeechPolicyConfig", "SpeechResult", "UserFrame", "Utterance", "audio_player",
    "classify", "default_library", "direction_vector", "espeak_available", "estimate_duration",
    "evaluate_leave_participants_out", "generate_corpus", "load_library", "parse_phrase",
    "play_wav", "profile_features", "read_corpus", "speak_to_wav", "wav_duration", "write_corpus",
]
