"""rgc-study subcommands of the language area: ``speak``, ``language-eval``, ``language-corpus``."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import rgc


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``speak``, ``language-eval`` and ``language-corpus`` to rgc-study."""
    p = subparsers.add_parser("speak", help="render a phrase with espeak-ng and print its duration")
    p.add_argument("text", help="what to say")
    p.add_argument("--out", type=Path, help="WAV file to write (default: a temporary file)")
    p.add_argument("--wpm", type=float, default=None, help="speaking speed [words/min] (175)")
    p.add_argument("--offline", action="store_true", help="estimate the duration, render nothing")
    p.add_argument("--play", action="store_true", help="also play it if an audio device exists")
    p.set_defaults(func=_speak)

    p = subparsers.add_parser("language-eval",
                              help="direction/adverb accuracy of force-to-language, leave-participants-out")
    p.add_argument("--corpus", type=Path, help="force-phrase corpus CSV (default: the shipped synthetic one)")
    p.add_argument("--folds", type=int, default=5, help="participant groups (default 5)")
    p.add_argument("--roundtrip", type=int, default=2000,
                   help="also F2L(L2F(phrase)) on this many noisy new-person samples (0: skip)")
    p.add_argument("--seed", type=int, default=1, help="seed of the round-trip samples")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser("language-corpus", help="write the synthetic force-phrase corpus to a CSV file")
    p.add_argument("out", type=Path, help="CSV file to write")
    p.add_argument("--participants", type=int, default=10)
    p.add_argument("--seed", type=int, default=None, help="default: the shipped corpus's seed")
    p.set_defaults(func=_corpus)


def _speak(args: argparse.Namespace) -> int:
    import tempfile

    from .speech import DEFAULT_WPM, play_wav, speak_to_wav

    wpm = DEFAULT_WPM if args.wpm is None else args.wpm
    out = args.out
    if out is None and not args.offline:
        out = Path(tempfile.mkdtemp(prefix="rgc-speak-")) / "utterance.wav"
    res = speak_to_wav(args.text, out if out is not None else "unused.wav", wpm=wpm,
                       engine="offline" if args.offline else "auto")
    if res.engine == "espeak-ng":
        print(f"{res.seconds:.3f} s  (espeak-ng, measured from {res.path}, {wpm:g} wpm)")
        if args.play:
            print("played" if play_wav(res.path) else "no audio device: not played")
    else:
        why = "--offline" if args.offline else "espeak-ng not found"
        print(f"{res.seconds:.3f} s  (offline estimate, {why}; no WAV written, {wpm:g} wpm)")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from .corpus import generate_corpus, read_corpus
    from .f2l import ForceToLanguage, evaluate_leave_participants_out
    from .l2f import LanguageToForce

    from rgc.cli import UsageError

    if args.roundtrip < 0:
        raise UsageError("--roundtrip must be >= 0")
    trials = read_corpus(args.corpus) if args.corpus else generate_corpus()
    ev = evaluate_leave_participants_out(trials, folds=args.folds)
    out = {"corpus": str(args.corpus) if args.corpus else "synthetic default", **ev.as_dict()}
    if args.roundtrip:
        model = ForceToLanguage.fit(trials)
        out["roundtrip"] = roundtrip_accuracy(model, LanguageToForce(), args.roundtrip, args.seed)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"corpus: {out['corpus']} ({ev.n_trials} trials, {ev.n_participants} participants)")
    print(f"leave-participants-out ({args.folds} folds): direction {ev.direction_accuracy:.3f}  "
          f"adverb {ev.adverb_accuracy:.3f}  both {ev.cell_accuracy:.3f}")
    for f in ev.folds:
        print(f"  test {','.join(f['test_participants'])}: direction {f['direction_accuracy']:.3f}  "
              f"adverb {f['adverb_accuracy']:.3f}  ({f['n_trials']} trials)")
    if args.roundtrip:
        r = out["roundtrip"]
        print(f"round trip F2L(L2F(phrase)), {r['n']} new-person samples (seed {args.seed}): "
              f"direction {r['direction_accuracy']:.3f}  adverb {r['adverb_accuracy']:.3f}")
    return 0


def roundtrip_accuracy(f2l, l2f, n: int, seed: int, dts: tuple[float, ...] = (0.01, 4.0 / 256, 0.002)) -> dict:
    """F2L(L2F(phrase)) on ``n`` library phrases drawn at random, each pushed by a new random
    person with trial noise (seeded), at sample periods cycling through ``dts`` [s]."""
    import numpy as np

    rng = np.random.default_rng(seed)
    phrases = [u for u in f2l.library.entries if u.category == "instructional"]
    hit_d = hit_a = 0
    for i in range(n):
        u = phrases[int(rng.integers(len(phrases)))]
        dt = dts[i % len(dts)]
        adverb, direction = f2l.classify_profile(l2f.profile(u.text, dt, rng), dt)
        hit_d += direction == u.direction
        hit_a += adverb == u.adverb
    return {"n": n, "seed": seed, "direction_accuracy": hit_d / n, "adverb_accuracy": hit_a / n}


def _corpus(args: argparse.Namespace) -> int:
    from .corpus import DEFAULT_CORPUS_SEED, generate_corpus, write_corpus

    from rgc.cli import UsageError

    if args.participants < 1:
        raise UsageError("--participants must be >= 1")
    seed = DEFAULT_CORPUS_SEED if args.seed is None else args.seed
    trials = generate_corpus(participants=args.participants, seed=seed)
    write_corpus(trials, args.out)
    print(f"wrote {len(trials)} trials ({args.participants} participants, seed {seed}) to {args.out}")
    return 0
