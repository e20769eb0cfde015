"""Vocabulary, phrase library, parse_phrase and classify."""
from __future__ import annotations

import importlib.resources
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import numpy as np
import pytest

import rgc
from rgc.language import (ADVERBS, DIRECTIONS, PhraseError, UserFrame, classify, default_library,
                          direction_vector, load_library, parse_phrase)
from rgc.language.vocabulary import direction_name


def test_vocabulary_sizes_and_names():
    assert len(ADVERBS) == 12 and len(set(ADVERBS)) == 12
    assert len(DIRECTIONS) == 18 and len(set(DIRECTIONS)) == 18
    for d in ("down-right", "forward-left", "backward-up", "down-forward", "left-up", "right-up",
              "backward-down", "forward-up"):
        assert d in DIRECTIONS
    for d in DIRECTIONS:
        parts = d.split("-")
        assert parts == sorted(parts)  # two words in alphabetical order, as in the corpus


def test_direction_vectors_in_user_frame():
    assert np.allclose(direction_vector("forward"), [1, 0, 0])
    assert np.allclose(direction_vector("left"), [0, 1, 0])
    assert np.allclose(direction_vector("up"), [0, 0, 1])
    assert np.allclose(direction_vector("down-right"), [0, -1 / np.sqrt(2), -1 / np.sqrt(2)])
    # no two directions share a vector; opposite names have opposite vectors
    V = np.array([direction_vector(d) for d in DIRECTIONS])
    G = V @ V.T
    assert np.all(G[~np.eye(18, dtype=bool)] < 0.999)
    assert np.allclose(direction_vector("backward-up"), -direction_vector("down-forward"))


def test_user_frame_rotation():
    f = UserFrame.from_yaw(np.pi / 2)  # the person's forward is base +y
    assert np.allclose(f.to_base([1, 0, 0]), [0, 1, 0])
    assert np.allclose(f.to_user(f.to_base([0.3, -0.2, 0.5])), [0.3, -0.2, 0.5])
    with pytest.raises(rgc.ConfigError):
        UserFrame(np.diag([1.0, 1.0, -1.0]))


def test_shipped_library_is_package_data_and_complete():
    res = importlib.resources.files("rgc.language").joinpath("data").joinpath("phrases.toml")
    assert res.is_file()
    with res.open("rb") as fh:
        raw = tomllib.load(fh)
    lib = load_library()
    assert len(lib) == len(raw["phrase"])
    for a in (None, *ADVERBS):
        for d in DIRECTIONS:
            options = lib.phrasings(a, d)
            assert len(options) >= 3, (a, d)  # several therapist-style phrasings per cell
    texts = {u.text for u in lib.encouraging}
    assert {"good job", "keep going", "you got this", "you're going in the right direction"} <= texts
    for u in lib.entries:
        assert u.words == len(u.text.split())


def test_every_library_phrase_parses_back_to_its_cell():
    lib = default_library()
    for u in lib.entries:
        assert parse_phrase(u.text) == (u.adverb, u.direction), u.text
        assert classify(u.text) == u.category


@pytest.mark.parametrize("text, expected", [
    ("down and to the right quickly", ("quickly", "down-right")),
    ("gently back and up", ("softly", "backward-up")),
    ("softly back and up", ("softly", "backward-up")),
    ("slightly upwards", ("slightly", "up")),
    ("to the left", (None, "left")),
    ("push gently to the right", ("softly", "right")),
    ("lift your arm slightly up and to the left", ("slightly", "left-up")),
    ("You should go ahead softly", ("softly", "forward")),
    ("Harshly push to the right and forward!", ("harshly", "forward-right")),
    ("move to the front a little", ("slightly", "forward")),
    ("go backwards right away", ("immediately", "backward")),
    ("lift your arm", (None, "up")),
    ("lift your arm to the left", (None, "left-up")),
    ("erm, zorp the thing downwards, please", (None, "down")),
    ("push harder", ("harshly", None)),
    ("good job", (None, None)),
    ("you're going in the right direction", (None, None)),
    ("perfect, keep it up", (None, None)),
])
def test_parse_phrase(text, expected):
    assert parse_phrase(text) == expected


@pytest.mark.parametrize("text", ["left and right", "go up, no, down", "forward and back",
                                  "up and forward and to the left"])
def test_parse_phrase_refuses_contradictions(text):
    with pytest.raises(PhraseError) as info:
        parse_phrase(text)
    assert text in str(info.value)
    assert isinstance(info.value, rgc.Error) and isinstance(info.value, ValueError)


def test_direction_name_is_order_free():
    assert direction_name(["right", "down"]) == direction_name(["down", "right"]) == "down-right"
    with pytest.raises(PhraseError):
        direction_name(["up", "down"])


@pytest.mark.parametrize("text, category", [
    ("good job", "encouraging"), ("keep going", "encouraging"), ("you got this", "encouraging"),
    ("you're going in the right direction", "encouraging"), ("Great work, almost there!", "encouraging"),
    ("that's right", "encouraging"), ("wow", "encouraging"),
    ("move left", "instructional"), ("push harder", "instructional"), ("stop", "instructional"),
    ("relax your arm", "instructional"), ("good, now push harder", "instructional"),
    ("a bit more to the left please", "instructional"), ("left and right", "instructional"),
    ("slowly", "instructional"),
])
def test_classify(text, category):
    assert classify(text) == category


def test_library_file_errors_name_file_and_entry(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('phrase = [ { text = "push left", category = "instructional", adverb = "none", '
                 'direction = "left", words = 3 } ]\n')
    with pytest.raises(rgc.ConfigError, match=r"bad\.toml: phrase\[0\]: 'words'"):
        load_library(p)
    p.write_text('phrase = [ { text = "push left", category = "instructional", adverb = "none", '
                 'direction = "sideways", words = 2 } ]\n')
    with pytest.raises(rgc.ConfigError, match="sideways"):
        load_library(p)
    p.write_text('phrase = [ { text = "good job", category = "encouraging", words = 2 } ]\n')
    with pytest.raises(rgc.ConfigError, match="no instructional phrase"):
        load_library(p)


def test_replacement_library_is_used(tmp_path):
    lib = default_library()
    lines = ["phrase = ["]
    for a in (None, *ADVERBS):
        for d in DIRECTIONS:
            text = f"please {d.replace('-', ' and ')} {a or ''}".strip()
            lines.append(f'  {{ text = "{text}", category = "instructional", adverb = "{a or "none"}", '
                         f'direction = "{d}", words = {len(text.split())} }},')
    lines += ['  { text = "bravo", category = "encouraging", words = 1 },', "]"]
    p = tmp_path / "mine.toml"
    p.write_text("\n".join(lines))
    mine = load_library(p)
    assert mine.phrasings("softly", "down-right")[0].text == "please down and right softly"
    assert [u.text for u in mine.encouraging] == ["bravo"]
    assert len(mine) != len(lib)
