"""Speech: render an utterance with espeak-ng and measure how long it really lasts.

In a trial, "speaking" lasts the measured duration of the WAV espeak-ng writes (header frames /
sample rate). Without espeak-ng (or with ``engine="offline"``) an explicit offline mode estimates
the duration from the words and letters of the text and the rate, writes no WAV, and says so in
the result (``engine == "offline-estimate"``). Live playback uses ``aplay`` or ``paplay`` when an
audio device is present and is skipped, never an error, when none is.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import wave
from dataclasses import dataclass
from pathlib import Path

import rgc

DEFAULT_WPM = 175.0
"""espeak-ng's default speaking speed [words/min]."""

# seconds = 60 / wpm * (c0 + c_words * words + c_letters * letters): least squares over 350
# espeak-ng 1.51 renderings (65 library phrases x wpm 100..280), rms error 0.16 s (docs/language.md).
_EST_C0, _EST_WORDS, _EST_LETTERS = 1.24, 0.033, 0.175
_ESPEAK = "espeak-ng"


@dataclass(frozen=True)
class SpeechResult:
    """Outcome of :func:`speak_to_wav`: ``seconds`` (measured from the WAV, or estimated),
    ``engine`` ("espeak-ng" | "offline-estimate"), ``path`` of the WAV (None offline), ``wpm``."""

    seconds: float
    engine: str
    path: str | None
    wpm: float

    def __float__(self) -> float:
        return self.seconds

    @property
    def measured(self) -> bool:
        """True when ``seconds`` was measured from a rendered WAV (not estimated)."""
        return self.engine == "espeak-ng"


def espeak_available() -> bool:
    """True if the espeak-ng program is on PATH."""
    return shutil.which(_ESPEAK) is not None


def estimate_duration(text: str, wpm: float = DEFAULT_WPM) -> float:
    """Estimated spoken duration [s] of ``text`` at ``wpm`` words/min (espeak-ng-calibrated)."""
    _check_wpm(wpm)
    words = len(text.split())
    if words == 0:
        return 0.0
    letters = sum(ch.isalpha() for ch in text)
    return 60.0 / wpm * (_EST_C0 + _EST_WORDS * words + _EST_LETTERS * letters)


def wav_duration(path: str | Path) -> float:
    """Duration [s] of a WAV file from its header (frames / sample rate)."""
    try:
        with wave.open(str(path), "rb") as w:
            rate = w.getframerate()
            if rate <= 0:
                raise rgc.Error(f"{path}: WAV sample rate {rate}")
            return w.getnframes() / rate
    except (wave.Error, EOFError) as exc:
        raise rgc.Error(f"{path}: not a readable WAV file: {exc}") from None


def _check_wpm(wpm: float) -> None:
    if not (isinstance(wpm, (int, float)) and 40 <= wpm <= 600):
        raise rgc.InvalidArgument(f"wpm must be a number in [40, 600] words/min, got {wpm!r}")


def speak_to_wav(text: str, path: str | Path, wpm: float = DEFAULT_WPM, voice: str | None = None,
                 engine: str = "auto") -> SpeechResult:
    """Render ``text`` to the WAV file ``path`` with espeak-ng at ``wpm`` and return its measured
    duration. ``engine``: "auto" (espeak-ng if installed, else offline), "espeak-ng" (error if
    missing) or "offline" (estimate only; no file is written). ``float(result)`` is the seconds."""
    _check_wpm(wpm)
    if not isinstance(text, str) or not text.strip():
        raise rgc.InvalidArgument("speak_to_wav: empty text")
    if engine not in ("auto", "espeak-ng", "offline"):
        raise rgc.InvalidArgument(f"engine must be auto, espeak-ng or offline, got {engine!r}")
    have = espeak_available()
    if engine == "espeak-ng" and not have:
        raise rgc.Error("espeak-ng is not installed (apt-get install espeak-ng, see scripts/setup.sh)")
    if engine == "offline" or not have:
        return SpeechResult(estimate_duration(text, wpm), "offline-estimate", None, float(wpm))
    cmd = [_ESPEAK, "-s", str(int(round(wpm))), "-w", str(path)]
    if voice:
        cmd += ["-v", voice]
    # "--" keeps a text starting with "-" from being read as an option.
    proc = subprocess.run(cmd + ["--", text], capture_output=True, text=True)
    if proc.returncode != 0:
        raise rgc.Error(f"espeak-ng failed (exit {proc.returncode}) writing {path}: {proc.stderr.strip()}")
    return SpeechResult(wav_duration(path), "espeak-ng", str(path), float(wpm))


def audio_player() -> list[str] | None:
    """The command that plays a WAV on this machine, or None when there is no audio output:
    ``paplay`` if a PulseAudio/PipeWire server answers, else ``aplay`` if ALSA lists a device."""
    if shutil.which("paplay") and shutil.which("pactl"):
        try:
            if subprocess.run(["pactl", "info"], capture_output=True, timeout=2).returncode == 0:
                return ["paplay"]
        except (OSError, subprocess.TimeoutExpired):
            pass
    if shutil.which("aplay") and os.path.isdir("/dev/snd"):
        try:
            out = subprocess.run(["aplay", "-l"], capture_output=True, text=True, timeout=2)
            if out.returncode == 0 and "card" in out.stdout:
                return ["aplay", "-q"]
        except (OSError, subprocess.TimeoutExpired):
            pass
    return None


def play_wav(path: str | Path, wait: bool = True) -> bool:
    """Play a WAV on the audio device if there is one; False (never an error) when there is none.
    ``wait=False`` starts playback in the background and returns at once."""
    player = audio_player()
    if player is None:
        return False
    if wait:
        return subprocess.run(player + [str(path)], capture_output=True).returncode == 0
    subprocess.Popen(player + [str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return True
