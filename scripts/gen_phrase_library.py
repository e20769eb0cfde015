#!/usr/bin/env python3
"""Regenerate python/rgc/language/data/phrases.toml, rgc's default phrase library.

The library file is data (users may replace it); this script is how the shipped one was written:
every (adverb, direction) of the force-language vocabulary gets several therapist-style phrasings
from the templates below, plus a list of encouraging phrases. Run from the repository root:
    python3 scripts/gen_phrase_library.py
"""
from __future__ import annotations

from pathlib import Path

ADVERBS = ["slightly", "lightly", "softly", "smoothly", "gradually", "slowly", "quickly",
           "sharply", "immediately", "harshly", "greatly", "significantly"]
# How an adverb may be said; the first form is the canonical word.
ADVERB_FORMS = {
    "slightly": ["slightly", "a little"], "lightly": ["lightly", "lightly"],
    "softly": ["gently", "softly"], "smoothly": ["smoothly", "smoothly"],
    "gradually": ["gradually", "little by little"], "slowly": ["slowly", "slowly"],
    "quickly": ["quickly", "fast"], "sharply": ["sharply", "sharply"],
    "immediately": ["immediately", "right away"], "harshly": ["harshly", "hard"],
    "greatly": ["greatly", "a lot"], "significantly": ["significantly", "considerably"],
}
AXES = ["forward", "backward", "left", "right", "up", "down"]
AXIS_FORMS = {
    "forward": ["forward", "ahead"], "backward": ["back", "backward"],
    "left": ["to the left", "left"], "right": ["to the right", "right"],
    "up": ["up", "upwards"], "down": ["down", "downwards"],
}
COMBOS = ["forward-left", "forward-right", "forward-up", "down-forward", "backward-left",
          "backward-right", "backward-up", "backward-down", "down-left", "down-right", "left-up",
          "right-up"]
VERTICAL = {"up", "down"}
ENCOURAGING = [
    "good job", "keep going", "you got this", "you're going in the right direction", "well done",
    "great work", "that's it", "nice and steady", "perfect, keep it up", "almost there",
]


def spoken_direction(direction: str, form: int) -> str:
    parts = direction.split("-")
    if len(parts) == 1:
        return AXIS_FORMS[parts[0]][form]
    # Say the vertical part first ("down and to the right"), else the forward/back part first.
    parts.sort(key=lambda p: (p not in VERTICAL, p not in ("forward", "backward")))
    if form == 1:
        parts.reverse()
    return f"{AXIS_FORMS[parts[0]][form]} and {AXIS_FORMS[parts[1]][0]}"


def phrasings(adverb: str | None, direction: str) -> list[str]:
    d0, d1 = spoken_direction(direction, 0), spoken_direction(direction, 1)
    if adverb is None:
        out = [f"push {d0}", f"move your arm {d1}", f"go {d0}"]
    else:
        a0, a1 = ADVERB_FORMS[adverb]
        out = [f"push {a0} {d0}", f"move your arm {d1} {a1}", f"{a0} {d0}"]
    if "up" in direction.split("-"):
        out.append(f"lift your arm {adverb_prefix(adverb)}{d0}")
    return out


def adverb_prefix(adverb: str | None) -> str:
    return "" if adverb is None else ADVERB_FORMS[adverb][0] + " "


def toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def main() -> None:
    lines = [
        "# rgc phrase library: what the robot may say (paper Sec. 4.9, the finite library L).",
        "# Replace this file to change the vocabulary's phrasings; rgc.language.load_library(path)",
        "# reads any file of this shape. Directions are in the user frame (forward = +x, left = +y,",
        "# up = +z of the user frame); adverb \"none\" means no adverb. words = number of words of",
        "# text (checked on load). Written by scripts/gen_phrase_library.py.",
        "",
        "version = 1",
        "",
    ]
    directions = AXES + COMBOS
    lines.append("phrase = [")
    for adverb in [None] + ADVERBS:
        for direction in directions:
            for text in phrasings(adverb, direction):
                lines.append(
                    f"  {{ text = {toml_str(text)}, category = \"instructional\", "
                    f"adverb = {toml_str(adverb or 'none')}, direction = {toml_str(direction)}, "
                    f"words = {len(text.split())} }},")
    for text in ENCOURAGING:
        lines.append(f"  {{ text = {toml_str(text)}, category = \"encouraging\", "
                     f"words = {len(text.split())} }},")
    lines += ["]", ""]
    out = Path(__file__).resolve().parents[1] / "python" / "rgc" / "language" / "data" / "phrases.toml"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
