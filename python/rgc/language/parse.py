"""Reading free text: :func:`parse_phrase` (-> adverb, direction) and :func:`classify`
(-> "instructional" | "encouraging").

Rules (docs/language.md has the full tables):

* text is lower-cased, punctuation dropped, idioms that contain direction words but no direction
  ("the right direction", "that's right", "keep it up", ...) are removed, multi-word adverbs
  ("a little", "right away", "little by little", ...) become their adverb;
* each remaining word is looked up in the axis-synonym table (back = backward, front/ahead =
  forward, upwards/higher = up, ...) and the adverb-synonym table (gently = softly, fast =
  quickly, hard = harshly, ...); unknown words are ignored;
* verbs that imply a vertical direction (lift, raise -> up; drop -> down) count only when the
  phrase names no vertical axis itself ("lift your arm to the left" -> left-up);
* the direction is the set of axis words, named as in the corpus (sorted, joined by "-");
  opposite axes ("left ... right") or three axes raise :class:`PhraseError`: never a guess;
* if several adverbs occur, the first one counts ("slowly and gently" -> slowly).
"""
from __future__ import annotations

import re

from .vocabulary import ADVERBS, PhraseError, direction_name, default_library

AXIS_SYNONYMS: dict[str, str] = {
    "forward": "forward", "forwards": "forward", "front": "forward", "ahead": "forward",
    "onward": "forward", "onwards": "forward",
    "backward": "backward", "backwards": "backward", "back": "backward", "behind": "backward",
    "left": "left", "leftward": "left", "leftwards": "left",
    "right": "right", "rightward": "right", "rightwards": "right",
    "up": "up", "upward": "up", "upwards": "up", "higher": "up", "above": "up", "upper": "up",
    "down": "down", "downward": "down", "downwards": "down", "lower": "down", "below": "down",
}
"""Word -> axis word of the user frame."""

VERB_AXES: dict[str, str] = {"lift": "up", "raise": "up", "drop": "down"}
"""Verbs implying a vertical axis; used only when no vertical word is present."""

ADVERB_SYNONYMS: dict[str, str] = {
    **{a: a for a in ADVERBS},
    "slight": "slightly", "barely": "slightly",
    "light": "lightly",
    "gently": "softly", "gentle": "softly", "soft": "softly",
    "smooth": "smoothly", "steadily": "smoothly",
    "gradual": "gradually", "progressively": "gradually",
    "slow": "slowly",
    "quickly": "quickly", "quick": "quickly", "fast": "quickly", "rapidly": "quickly",
    "faster": "quickly", "swiftly": "quickly",
    "sharp": "sharply", "abruptly": "sharply", "suddenly": "sharply",
    "immediately": "immediately", "instantly": "immediately",
    "harsh": "harshly", "hard": "harshly", "harder": "harshly", "forcefully": "harshly",
    "firmly": "harshly", "strongly": "harshly",
    "great": None, "much": "greatly", "greatly": "greatly",
    "significant": "significantly", "considerably": "significantly", "substantially": "significantly",
}
"""Word -> adverb of the vocabulary (None: the word is not an adverb here)."""

MULTIWORD_ADVERBS: tuple[tuple[str, str], ...] = (
    ("little by little", "gradually"), ("bit by bit", "gradually"), ("step by step", "gradually"),
    ("right away", "immediately"), ("right now", "immediately"), ("at once", "immediately"),
    ("a little bit", "slightly"), ("a little", "slightly"), ("a bit", "slightly"),
    ("a touch", "slightly"), ("a lot", "greatly"), ("a great deal", "greatly"),
    ("very much", "greatly"),
)
"""Multi-word adverbial phrases -> adverb (replaced before the word look-up)."""

NON_DIRECTIONAL_IDIOMS: tuple[str, ...] = (
    "the right direction", "right direction", "right track", "the right way", "right way",
    "that's right", "thats right", "that is right", "all right", "alright", "right there",
    "keep it up", "keep that up", "way to go", "good to go", "go ahead and",
    "back on track", "you're back", "looking up",
)
"""Phrases that contain direction words without giving a direction; removed first."""

ENCOURAGING_WORDS = frozenset((
    "good", "great", "nice", "well", "excellent", "perfect", "awesome", "job", "keep", "doing",
    "got", "almost", "there", "done", "wonderful", "fantastic", "yes", "better", "steady",
    "it", "way", "track", "direction", "brilliant", "super", "amazing", "correct",
))
"""Words that count toward "encouraging" in :func:`classify`."""

INSTRUCTION_WORDS = frozenset((
    "push", "pull", "move", "press", "lift", "raise", "lower", "bring", "reach", "turn", "stop",
    "hold", "relax", "straighten", "bend", "extend", "slow", "more", "less", "harder", "faster",
    "slower", "careful", "don't", "dont", "try", "follow", "aim", "go",
))
"""Words that count toward "instructional" in :func:`classify`."""


def _normalize(text: str) -> str:
    t = text.lower().replace("’", "'")
    t = re.sub(r"[^a-z' -]+", " ", t).replace("-", " ")
    return " " + " ".join(t.split()) + " "


def _strip_idioms(t: str) -> str:
    for idiom in NON_DIRECTIONAL_IDIOMS:
        t = t.replace(" " + idiom + " ", " ")
    return t


def parse_phrase(text: str) -> tuple[str | None, str | None]:
    """(adverb | None, direction | None) of a phrase as people say it.

    ``parse_phrase("down and to the right quickly") == ("quickly", "down-right")``;
    ``parse_phrase("gently back and up") == ("softly", "backward-up")``. Raises
    :class:`PhraseError` (naming the phrase) for opposite directions or three axes."""
    if not isinstance(text, str):
        raise PhraseError(f"expected a phrase (str), got {type(text).__name__}")
    t = _strip_idioms(_normalize(text))
    adverb_hits: list[tuple[int, str]] = []
    for phrase, adverb in MULTIWORD_ADVERBS:
        pat = " " + phrase + " "
        while pat in t:
            i = t.index(pat)
            adverb_hits.append((len(t[:i].split()), adverb))
            t = t[:i] + " " + " ".join(["_"] * len(phrase.split())) + " " + t[i + len(pat):]
    axes: list[str] = []
    verb_axes: list[str] = []
    for pos, word in enumerate(t.split()):
        if word in AXIS_SYNONYMS:
            axes.append(AXIS_SYNONYMS[word])
        elif word in VERB_AXES:
            verb_axes.append(VERB_AXES[word])
        elif ADVERB_SYNONYMS.get(word):
            adverb_hits.append((pos, ADVERB_SYNONYMS[word]))
    if verb_axes and not any(a in ("up", "down") for a in axes):
        axes.extend(verb_axes[:1])
    adverb = min(adverb_hits)[1] if adverb_hits else None
    if not axes:
        return adverb, None
    try:
        return adverb, direction_name(axes)
    except PhraseError as exc:
        raise PhraseError(f"cannot read a direction from {text!r}: {exc}") from None


def classify(text: str) -> str:
    """"instructional" or "encouraging" for any utterance (library phrases or free text).

    A library entry keeps its own category. Otherwise: a phrase naming a direction or an
    adverb is instructional (so is one with contradicting directions); else words are counted
    (:data:`INSTRUCTION_WORDS` vs :data:`ENCOURAGING_WORDS`): instructional if it has at least
    one instruction word and no more encouraging than instruction words; everything else
    (praise, "you got this", interjections) is encouraging."""
    entry = default_library().lookup(text)
    if entry is not None:
        return entry.category
    try:
        adverb, direction = parse_phrase(text)
    except PhraseError:
        return "instructional"
    if direction is not None or adverb is not None:
        return "instructional"
    t = _normalize(text)
    enc_idioms = sum(t.count(" " + i + " ") for i in NON_DIRECTIONAL_IDIOMS)
    words = _strip_idioms(t).split()
    n_inst = sum(w in INSTRUCTION_WORDS for w in words)
    n_enc = sum(w in ENCOURAGING_WORDS for w in words) + enc_idioms
    return "instructional" if n_inst > 0 and n_inst >= n_enc else "encouraging"
