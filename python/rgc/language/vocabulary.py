"""The force-language vocabulary and the phrase library (paper Sec. 4.9: the finite library L).

Vocabulary (that of the public force-language corpus, see docs/language.md):

* 12 adverbs, or none (``None`` in Python, ``"none"`` in files);
* 18 directions: the six axes and the twelve two-axis combinations, named as in the corpus: one
  word, or two words joined by ``-`` in alphabetical order (``down-right``, ``forward-left``).

Directions are in the *user frame* (DESIGN.md): a rotation of the robot's ``base`` frame set in
config, by default forward = +x, left = +y, up = +z. :class:`UserFrame` converts.

The phrase library is a TOML file (``rgc/language/data/phrases.toml`` by default, replaceable):
an array ``phrase`` of tables with ``text``, ``category`` (``instructional`` | ``encouraging``),
``words`` (checked against the text) and, for instructional phrases, ``adverb`` and ``direction``.
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

import rgc

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 (the tomli dependency)
    import tomli as tomllib


class PhraseError(rgc.Error, ValueError):
    """A phrase that cannot be read as one vocabulary (adverb, direction), e.g. opposite directions
    ("left and right") or three axes at once; the message names the phrase."""


ADVERBS: tuple[str, ...] = (
    "slightly", "lightly", "softly", "smoothly", "gradually", "slowly",
    "quickly", "sharply", "immediately", "harshly", "greatly", "significantly",
)
"""The 12 adverbs of the force-language corpus (``None`` = no adverb is the 13th class)."""

AXES: dict[str, tuple[float, float, float]] = {
    "forward": (1.0, 0.0, 0.0), "backward": (-1.0, 0.0, 0.0),
    "left": (0.0, 1.0, 0.0), "right": (0.0, -1.0, 0.0),
    "up": (0.0, 0.0, 1.0), "down": (0.0, 0.0, -1.0),
}
"""The six axis words and their unit vectors in the user frame (forward = +x, left = +y, up = +z)."""

OPPOSITE: dict[str, str] = {"forward": "backward", "backward": "forward", "left": "right",
                            "right": "left", "up": "down", "down": "up"}
"""Axis word -> the opposite axis word."""


def direction_name(axes: Iterable[str]) -> str:
    """Corpus name of a set of one or two axis words: sorted alphabetically, joined by ``-``.

    Raises :class:`PhraseError` for opposite axes, three or more axes, or none."""
    unique = sorted(set(axes))
    for a in unique:
        if a not in AXES:
            raise PhraseError(f"unknown axis word {a!r} (expected one of {', '.join(AXES)})")
    if not unique or len(unique) > 2:
        raise PhraseError(f"a direction has one or two axes, got {unique}")
    if len(unique) == 2 and OPPOSITE[unique[0]] == unique[1]:
        raise PhraseError(f"opposite directions {unique[0]!r} and {unique[1]!r}")
    return "-".join(unique)


def _all_directions() -> tuple[str, ...]:
    names = list(AXES)
    axes = list(AXES)
    for i, a in enumerate(axes):
        for b in axes[i + 1:]:
            if OPPOSITE[a] != b:
                names.append(direction_name((a, b)))
    return tuple(names)


DIRECTIONS: tuple[str, ...] = _all_directions()
"""The 18 direction names: six axes then the 12 two-axis combinations (``backward-down``, ...)."""


def direction_vector(direction: str) -> np.ndarray:
    """Unit 3-vector of a direction name in the user frame (two-axis names: the normalized sum)."""
    if direction not in DIRECTIONS:
        raise PhraseError(f"unknown direction {direction!r} (expected one of {', '.join(DIRECTIONS)})")
    v = np.sum([AXES[a] for a in direction.split("-")], axis=0)
    return v / np.linalg.norm(v)


DIRECTION_VECTORS: np.ndarray = np.array([direction_vector(d) for d in DIRECTIONS])
"""(18, 3) unit vectors of :data:`DIRECTIONS` in the user frame, same order."""


def check_adverb(adverb: str | None, where: str = "") -> str | None:
    """Validate an adverb name ("none"/""/None -> None); raise :class:`PhraseError` naming it."""
    if adverb is None or adverb in ("", "none"):
        return None
    if adverb not in ADVERBS:
        raise PhraseError(f"{where}unknown adverb {adverb!r} (expected none or one of {', '.join(ADVERBS)})")
    return adverb


@dataclass(frozen=True)
class UserFrame:
    """The user frame as a rotation of ``base``: ``R_base_user`` (3x3, columns = the user's
    forward, left, up axes expressed in ``base``). Default identity (forward = +x of base)."""

    R_base_user: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        R = np.eye(3) if self.R_base_user is None else np.asarray(self.R_base_user, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise rgc.ConfigError(f"R_base_user: expected a finite 3x3 matrix, got shape {R.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise rgc.ConfigError("R_base_user: not a rotation matrix (orthonormal, det = +1)")
        object.__setattr__(self, "R_base_user", R)

    @staticmethod
    def from_yaw(yaw_rad: float) -> "UserFrame":
        """User frame turned by ``yaw_rad`` [rad] about base z (a person not facing base +x)."""
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        return UserFrame(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))

    def to_user(self, v_base: np.ndarray) -> np.ndarray:
        """Vectors (..., 3) in base -> user frame."""
        return np.asarray(v_base, dtype=float) @ self.R_base_user

    def to_base(self, v_user: np.ndarray) -> np.ndarray:
        """Vectors (..., 3) in user frame -> base."""
        return np.asarray(v_user, dtype=float) @ self.R_base_user.T


@dataclass(frozen=True)
class Utterance:
    """One thing to say: ``text``, its ``adverb`` (None = no adverb or not instructional),
    ``direction`` (None for encouraging phrases), ``category`` ("instructional" | "encouraging")
    and ``words`` (word count of ``text``)."""

    text: str
    adverb: str | None
    direction: str | None
    category: str
    words: int


CATEGORIES = ("instructional", "encouraging")


def word_count(text: str) -> int:
    """Number of words of an utterance (whitespace-separated tokens)."""
    return len(text.split())


class PhraseLibrary:
    """The finite library L of utterances, indexed by (adverb, direction).

    ``phrasings(adverb, direction)`` lists the instructional utterances of one vocabulary cell (in
    file order); ``encouraging`` lists the encouraging ones; ``lookup(text)`` finds an entry."""

    def __init__(self, entries: Sequence[Utterance], source: str = "<memory>") -> None:
        self.source = source
        self.entries: tuple[Utterance, ...] = tuple(entries)
        self._by_cell: dict[tuple[str | None, str], list[Utterance]] = {}
        self._by_text: dict[str, Utterance] = {}
        enc = []
        for u in self.entries:
            self._by_text.setdefault(_norm(u.text), u)
            if u.category == "encouraging":
                enc.append(u)
            else:
                self._by_cell.setdefault((u.adverb, u.direction), []).append(u)
        self.encouraging: tuple[Utterance, ...] = tuple(enc)
        if not enc:
            raise rgc.ConfigError(f"{source}: the phrase library has no encouraging phrase")
        missing = [(a, d) for a in (None, *ADVERBS) for d in DIRECTIONS if (a, d) not in self._by_cell]
        if missing:
            a, d = missing[0]
            raise rgc.ConfigError(f"{source}: no instructional phrase for adverb {a or 'none'!r}, "
                                  f"direction {d!r} ({len(missing)} vocabulary cells missing)")

    def phrasings(self, adverb: str | None, direction: str) -> tuple[Utterance, ...]:
        """Instructional utterances for (adverb, direction), in file order (at least one)."""
        try:
            return tuple(self._by_cell[(adverb, direction)])
        except KeyError:
            raise PhraseError(f"no phrase for adverb {adverb!r}, direction {direction!r}") from None

    def lookup(self, text: str) -> Utterance | None:
        """The library entry whose text equals ``text`` (case and punctuation ignored), or None."""
        return self._by_text.get(_norm(text))

    def mean_words(self, category: str | None = None) -> float:
        """Mean word count over the entries (of one category if given)."""
        w = [u.words for u in self.entries if category is None or u.category == category]
        return float(np.mean(w))

    def __len__(self) -> int:
        return len(self.entries)


def _norm(text: str) -> str:
    return " ".join("".join(c if c.isalnum() or c in "' " else " " for c in text.lower()).split())


def default_library_path() -> Path:
    """Path of the shipped library, ``rgc/language/data/phrases.toml`` (via importlib.resources)."""
    return Path(str(importlib.resources.files("rgc.language").joinpath("data").joinpath("phrases.toml")))


def load_library(path: str | Path | None = None) -> PhraseLibrary:
    """Read a phrase-library TOML file (default: the shipped one). Bad entries raise
    :class:`rgc.ConfigError` naming the file, the entry index and the field."""
    p = default_library_path() if path is None else Path(path)
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise rgc.ConfigError(f"{p}: not valid TOML: {exc}") from None
    unknown = set(data) - {"version", "phrase"}
    if unknown:
        raise rgc.ConfigError(f"{p}: unknown top-level key {sorted(unknown)[0]!r}")
    phrases = data.get("phrase")
    if not isinstance(phrases, list) or not phrases:
        raise rgc.ConfigError(f"{p}: expected a non-empty array 'phrase'")
    entries = []
    for i, e in enumerate(phrases):
        where = f"{p}: phrase[{i}]: "
        if not isinstance(e, dict):
            raise rgc.ConfigError(f"{where}expected a table")
        extra = set(e) - {"text", "category", "adverb", "direction", "words"}
        if extra:
            raise rgc.ConfigError(f"{where}unknown key {sorted(extra)[0]!r}")
        text = e.get("text")
        if not isinstance(text, str) or not text.strip():
            raise rgc.ConfigError(f"{where}'text' must be a non-empty string")
        category = e.get("category")
        if category not in CATEGORIES:
            raise rgc.ConfigError(f"{where}'category' must be instructional or encouraging, got {category!r}")
        words = e.get("words")
        if words != word_count(text):
            raise rgc.ConfigError(f"{where}'words' = {words!r} but {text!r} has {word_count(text)} words")
        try:
            if category == "instructional":
                if "direction" not in e:
                    raise PhraseError("instructional phrase without 'direction'")
                adverb = check_adverb(e.get("adverb", "none"))
                direction = e["direction"]
                direction_vector(direction)
            else:
                if "direction" in e or e.get("adverb", "none") != "none":
                    raise PhraseError("an encouraging phrase has no adverb or direction")
                adverb, direction = None, None
        except PhraseError as exc:
            raise rgc.ConfigError(f"{where}{exc}") from None
        entries.append(Utterance(text.strip(), adverb, direction, category, words))
    return PhraseLibrary(entries, source=str(p))


_DEFAULT_LIBRARY: PhraseLibrary | None = None


def default_library() -> PhraseLibrary:
    """The shipped library, loaded once per process."""
    global _DEFAULT_LIBRARY
    if _DEFAULT_LIBRARY is None:
        _DEFAULT_LIBRARY = load_library()
    return _DEFAULT_LIBRARY
