"""espeak-ng speech, its measured durations, the offline mode and the CLI subcommands."""
from __future__ import annotations

import json
import struct
import wave

import pytest

import rgc
from rgc.cli import main
from rgc.language import espeak_available, estimate_duration, speak_to_wav, wav_duration
from rgc.language import speech

needs_espeak = pytest.mark.skipif(not espeak_available(), reason="espeak-ng is not installed "
                                  "(apt-get install espeak-ng; scripts/setup.sh lists it)")


def _header_duration(path):
    # independent oracle: parse the RIFF header by hand (data chunk size / byte rate)
    raw = open(path, "rb").read()
    assert raw[:4] == b"RIFF" and raw[8:12] == b"WAVE"
    i, byte_rate, data = 12, None, None
    while i + 8 <= len(raw):
        cid, size = raw[i:i + 4], struct.unpack("<I", raw[i + 4:i + 8])[0]
        if cid == b"fmt ":
            byte_rate = struct.unpack("<I", raw[i + 16:i + 20])[0]
        if cid == b"data":
            data = min(size, len(raw) - i - 8)
            break
        i += 8 + size
    return data / byte_rate


@needs_espeak
def test_duration_grows_with_words_and_falls_with_wpm(tmp_path):
    texts = ["left", "push to the left", "push gently down and to the right, then keep going"]
    durations = {}
    for wpm in (120, 175, 260):
        for k, text in enumerate(texts):
            res = speak_to_wav(text, tmp_path / f"{wpm}_{k}.wav", wpm=wpm)
            assert res.engine == "espeak-ng" and res.measured and res.path
            assert res.seconds == pytest.approx(_header_duration(res.path), abs=1e-3)
            durations[wpm, k] = res.seconds
    for wpm in (120, 175, 260):
        assert durations[wpm, 0] < durations[wpm, 1] < durations[wpm, 2]
    for k in range(3):
        assert durations[120, k] > durations[175, k] > durations[260, k]


@needs_espeak
def test_estimate_tracks_espeak(tmp_path):
    for text in ["good job", "move your arm down and to the right quickly", "slightly upwards"]:
        measured = speak_to_wav(text, tmp_path / "x.wav").seconds
        assert estimate_duration(text) == pytest.approx(measured, rel=0.35)


def test_offline_mode_says_so_and_writes_nothing(tmp_path, monkeypatch):
    out = tmp_path / "never.wav"
    res = speak_to_wav("push to the left", out, wpm=150, engine="offline")
    assert res.engine == "offline-estimate" and not res.measured and res.path is None
    assert not out.exists()
    assert float(res) == pytest.approx(estimate_duration("push to the left", 150))
    # espeak-ng missing: auto falls back to the offline estimate; insisting on it is an error
    monkeypatch.setattr(speech, "_ESPEAK", "espeak-ng-definitely-missing")
    assert speak_to_wav("hello", out).engine == "offline-estimate"
    with pytest.raises(rgc.Error, match="espeak-ng is not installed"):
        speak_to_wav("hello", out, engine="espeak-ng")


def test_estimate_duration_properties():
    assert estimate_duration("") == 0.0
    assert estimate_duration("push to the left", 100) > estimate_duration("push to the left", 200)
    assert estimate_duration("push to the left now") > estimate_duration("push left")
    with pytest.raises(rgc.InvalidArgument):
        estimate_duration("x", 0)


def test_wav_duration_oracle(tmp_path):
    p = tmp_path / "t.wav"
    with wave.open(str(p), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(22050)
        w.writeframes(b"\0\0" * 11025)
    assert wav_duration(p) == pytest.approx(0.5)
    (tmp_path / "bad.wav").write_bytes(b"nope")
    with pytest.raises(rgc.Error, match="bad.wav"):
        wav_duration(tmp_path / "bad.wav")


def test_playback_never_fails_without_device(tmp_path, monkeypatch):
    monkeypatch.setattr(speech, "audio_player", lambda: None)
    assert speech.play_wav(tmp_path / "whatever.wav") is False


def test_cli_speak(tmp_path, capsys):
    out = tmp_path / "s.wav"
    assert main(["speak", "push to the left", "--out", str(out), "--wpm", "150"]) == 0
    line = capsys.readouterr().out
    if espeak_available():
        assert "espeak-ng" in line and out.exists()
        assert float(line.split()[0]) == pytest.approx(wav_duration(out), abs=1e-3)
    assert main(["speak", "push to the left", "--offline"]) == 0
    assert "offline estimate" in capsys.readouterr().out
    assert main(["speak", "x", "--wpm", "1"]) == 2
    assert "wpm" in capsys.readouterr().err


def test_cli_language_eval_and_corpus(tmp_path, capsys):
    p = tmp_path / "c.csv"
    assert main(["language-corpus", str(p), "--participants", "4", "--seed", "3"]) == 0
    capsys.readouterr()
    assert main(["language-eval", "--corpus", str(p), "--folds", "2", "--roundtrip", "200", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["n_trials"] == 4 * 234 and figures["n_participants"] == 4
    assert figures["direction_accuracy"] >= 0.95 and figures["roundtrip"]["n"] == 200
    p.write_text("participant,trial\n")
    assert main(["language-eval", "--corpus", str(p)]) == 2
    assert "c.csv" in capsys.readouterr().err
