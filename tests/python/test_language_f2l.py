"""Force to language, language to force, the corpus file and the leave-participants-out evaluation."""
from __future__ import annotations

import json

import numpy as np
import pytest

import rgc
from rgc.language import (ADVERBS, DIRECTIONS, ForceToLanguage, LanguageToForce, PhraseError,
                          PersonTraits, UserFrame, default_library, direction_vector,
                          evaluate_leave_participants_out, generate_corpus, profile_features,
                          read_corpus, write_corpus)
from rgc.language.cli import roundtrip_accuracy
from rgc.language.corpus import COLUMNS, DEFAULT_CORPUS_SEED
from rgc.language.l2f import envelope


@pytest.fixture(scope="module")
def f2l():
    return ForceToLanguage.default()


def test_roundtrip_on_seeded_held_out_set(f2l):
    # Held out: new people (not the corpus's participants, another seed) with trial noise, at
    # three sample periods including the controller rollout's 4 s / 256.
    r = roundtrip_accuracy(f2l, LanguageToForce(), n=1500, seed=12345)
    assert r["direction_accuracy"] >= 0.95
    assert r["adverb_accuracy"] >= 0.70


def test_roundtrip_held_out_participants_of_a_fresh_corpus():
    train = generate_corpus(participants=8, seed=1)
    test = generate_corpus(participants=3, seed=2, first_participant=9)
    model = ForceToLanguage.fit(train)
    hits_d = hits_a = 0
    for tr in test:
        a, d = model.classify_profile(tr.force, tr.dt)
        hits_d += d == tr.direction
        hits_a += a == tr.adverb
    assert hits_d / len(test) >= 0.95
    assert hits_a / len(test) >= 0.70


def test_noiseless_push_is_read_exactly(f2l):
    l2f = LanguageToForce()
    for a in (None, *ADVERBS):
        for d in DIRECTIONS:
            prof = l2f.profile_for(a, d, 0.01)
            assert f2l.classify_profile(prof, 0.01) == (a, d)


def test_l2f_profile_matches_its_closed_form():
    params = {"noise_sd_N": 0.0}
    l2f = LanguageToForce(params, person=PersonTraits(strength=1.0, tempo=1.0, reaction_delay_s=0.3))
    dt = 0.005
    prof = l2f.profile("push gently to the right", dt)  # softly: 5.5 N, rise 0.9 s, hold 1.2 s
    assert prof.shape == (800, 3)
    t = np.arange(800) * dt
    assert np.allclose(prof[:, [0, 2]], 0.0)
    # the plateau is at the adverb's peak, pushing right = -y of the user frame
    plateau = (t > 0.3 + 0.9 + 0.05) & (t < 0.3 + 0.9 + 1.2 - 0.05)
    assert np.allclose(prof[plateau, 1], -5.5)
    # impulse of the raised-cosine envelope: peak * (rise / 2 + hold + fall / 2), fall = 0.6 rise + 0.2
    fall = 0.6 * 0.9 + 0.2
    assert prof[:, 1].sum() * dt == pytest.approx(-5.5 * (0.45 + 1.2 + fall / 2), rel=2e-3)
    assert np.all(prof[t < 0.3] == 0.0)
    assert np.allclose(l2f.profile("good job", dt), 0.0)


def test_l2f_person_variation_and_determinism():
    l2f = LanguageToForce()
    a = l2f.profile("push right", 0.01, np.random.default_rng(3))
    b = l2f.profile("push right", 0.01, np.random.default_rng(3))
    c = l2f.profile("push right", 0.01, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.allclose(a, c)
    strong = LanguageToForce(person=PersonTraits(strength=1.5))
    assert strong.profile("push right", 0.01).min() == pytest.approx(1.5 * l2f.profile("push right", 0.01).min())
    with pytest.raises(PhraseError):
        l2f.profile("left and right", 0.01)


def test_envelope_closed_form():
    t = np.linspace(-1, 5, 6001)
    s = envelope(t, 1.0, 2.0, 0.5)
    assert s[t < 0].max() == 0 and s[(t > 1.0) & (t < 3.0)].min() == 1.0 and s[t > 3.5].max() == 0
    assert s.sum() * (t[1] - t[0]) == pytest.approx(0.5 + 2.0 + 0.25, rel=1e-3)


def test_profile_features_oracle():
    dt = 0.01
    f = np.zeros((400, 3))
    f[100:300, 2] = 4.0  # a 2 s box of 4 N up
    u, z, jn = profile_features(f, dt)
    assert np.allclose(u, [0, 0, 1]) and jn == pytest.approx(8.0)
    assert z[1] == pytest.approx(np.log(4.0))
    assert z[2] == pytest.approx(np.log(0.05))           # instantaneous rise
    assert z[3] == pytest.approx(np.log(2.0 + 0.05))     # duration at >= half peak
    with pytest.raises(PhraseError):
        profile_features(np.zeros((10, 3)), dt)


def test_user_frame_is_applied(f2l):
    frame = UserFrame.from_yaw(np.pi / 2)  # user forward = base +y
    rotated = ForceToLanguage.fit(generate_corpus(participants=3, seed=5), frame=frame)
    prof_user = LanguageToForce().profile("push forward", 0.01)
    prof_base = frame.to_base(prof_user)
    assert np.allclose(prof_base[:, 1].sum(), prof_user[:, 0].sum())
    assert rotated.describe(prof_base, 0.01).direction == "forward"
    assert f2l.describe(prof_base, 0.01).direction == "left"  # identity frame reads base +y as left
    assert LanguageToForce(frame=frame).profile("push forward", 0.01)[:, 1].sum() > 0


def test_describe_returns_library_utterance_and_varies(f2l):
    prof = LanguageToForce().profile("down and to the right quickly", 4.0 / 256)
    u0 = f2l.describe(prof, 4.0 / 256)
    u1 = f2l.describe(prof, 4.0 / 256, variant=1)
    assert (u0.adverb, u0.direction, u0.category) == ("quickly", "down-right", "instructional")
    assert u0 in default_library().entries and u1 in default_library().entries and u0 != u1
    assert u0.words == len(u0.text.split())
    J = prof.sum(axis=0) * 4.0 / 256
    ui = f2l.describe_impulse(J)
    assert ui.direction == "down-right" and ui.adverb is None


def test_shared_embedding_puts_phrase_next_to_its_push(f2l):
    dt = 0.01
    prof = LanguageToForce().profile("push sharply up", dt)
    e = f2l.embed_profile(prof, dt)
    lib = default_library()
    cands = {(u.adverb, u.direction): u.text for u in lib.entries if u.category == "instructional"}
    dists = {k: np.sum((f2l.embed_phrase(t) - e) ** 2) for k, t in cands.items()}
    assert min(dists, key=dists.get) == ("sharply", "up")
    # the fitted direction centroid is within 8 degrees of the nominal axis
    assert f2l.embed_phrase("sharply up")[:3] @ direction_vector("up") > np.cos(np.deg2rad(8))


def test_corpus_file_round_trip(tmp_path):
    trials = generate_corpus(participants=2, seed=9)
    p = tmp_path / "corpus.csv"
    write_corpus(trials, p)
    back = read_corpus(p)
    assert len(back) == len(trials) == 2 * 13 * 18
    for a, b in zip(trials, back):
        assert (a.participant, a.trial, a.text, a.adverb, a.direction, a.dt) == \
               (b.participant, b.trial, b.text, b.adverb, b.direction, b.dt)
        assert np.allclose(a.force, b.force, atol=5e-5)
    m1, m2 = ForceToLanguage.fit(trials), ForceToLanguage.from_corpus_file(p)
    assert np.allclose(m1.adverb_means, m2.adverb_means, atol=1e-3)


def _write_rows(path, rows):
    import csv
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        w.writerows(rows)


GOOD_FORCE = json.dumps([[0, 1, 0], [0, 2, 0], [0, 1, 0]])


@pytest.mark.parametrize("row, field", [
    (["P1", "x", "push left", "none", "left", "0.01", GOOD_FORCE], "'trial'"),
    (["P1", "0", "push left", "wildly", "left", "0.01", GOOD_FORCE], "'adverb'"),
    (["P1", "0", "push left", "none", "sideways", "0.01", GOOD_FORCE], "'direction'"),
    (["P1", "0", "push left", "none", "left", "-1", GOOD_FORCE], "'dt'"),
    (["P1", "0", "push left", "none", "left", "0.01", "[[1,2]]"], "'force'"),
    (["P1", "0", "push left", "none", "left", "0.01", "[[1,2,3],[4,5,"], "'force'"),
    (["P1", "0", "push left", "none", "left", "0.01", "[[1,2,3],[NaN,5,6]]"], "'force'"),
    (["", "0", "push left", "none", "left", "0.01", GOOD_FORCE], "'participant'"),
    (["P1", "0", "push left", "none", "left"], "fields"),
])
def test_malformed_corpus_names_file_row_and_field(tmp_path, row, field):
    p = tmp_path / "broken.csv"
    good = ["P1", "0", "push left", "none", "left", "0.01", GOOD_FORCE]
    _write_rows(p, [good, row])
    with pytest.raises(rgc.ConfigError) as info:
        read_corpus(p)
    msg = str(info.value)
    assert "broken.csv" in msg and "row 2" in msg and field in msg


def test_bad_corpus_header_and_empty(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("a,b\n")
    with pytest.raises(rgc.ConfigError, match="header"):
        read_corpus(p)
    p.write_text(",".join(COLUMNS) + "\n")
    with pytest.raises(rgc.ConfigError, match="no rows"):
        read_corpus(p)


def test_leave_participants_out_evaluation():
    trials = generate_corpus(participants=4, seed=DEFAULT_CORPUS_SEED)
    ev = evaluate_leave_participants_out(trials, folds=2)
    assert ev.n_trials == len(trials) and ev.n_participants == 4
    assert [sorted(f["test_participants"]) for f in ev.folds] == [["P01", "P02"], ["P03", "P04"]]
    assert ev.direction_accuracy >= 0.95 and ev.adverb_accuracy >= 0.70
    # the confusion table's diagonal is the adverb accuracy
    diag = sum(row.get(k, 0) for k, row in ev.adverb_confusion.items())
    assert diag / ev.n_trials == pytest.approx(ev.adverb_accuracy)
    with pytest.raises(rgc.ConfigError):
        evaluate_leave_participants_out(trials, folds=5)


def test_uninformative_corpus_gives_chance_level_adverbs():
    # A corpus whose labels are shuffled carries no adverb information: the evaluation must show it.
    trials = generate_corpus(participants=4, seed=3)
    rng = np.random.default_rng(0)
    labels = [t.adverb for t in trials]
    rng.shuffle(labels)
    from dataclasses import replace
    shuffled = [replace(t, adverb=a) for t, a in zip(trials, labels)]
    ev = evaluate_leave_participants_out(shuffled, folds=2)
    assert ev.adverb_accuracy < 0.2 and ev.direction_accuracy >= 0.95


@pytest.mark.parametrize("e0, expected", [
    ([0.0, -0.05, -0.05], "down-right"), ([0.06, 0.0, 0.0], "forward"), ([0.0, 0.04, 0.04], "left-up"),
    ([-0.03, 0.0, 0.03], "backward-up"),
])
def test_controller_rollout_is_described_by_the_error_direction(f2l, e0, expected):
    # Eq. (39) over a 4 s horizon in 256 steps, the error decaying as the learner follows:
    # e(tau) = e0 exp(-tau / tc), U_v = (K_v e + B_v de/dtau) / (1 + A_v), gains of the paper.
    K_v, B_v, A_v, tc = 5.64, 4.78, 0.5, 1.0
    tau = np.arange(256) * 4.0 / 256
    e = np.outer(np.exp(-tau / tc), e0)
    U_v = (K_v * e + B_v * (-e / tc)) / (1 + A_v)
    u = f2l.describe(U_v * 20.0, 4.0 / 256)  # force_scale-like gain into the corpus's force range
    assert u.direction == expected and u.category == "instructional"
    scaled = ForceToLanguage(f2l.direction_centroids, f2l.adverb_means, f2l.adverb_keys,
                             f2l.within_cov, force_scale=20.0)
    assert scaled.describe(U_v, 4.0 / 256) == u


def test_zero_delay_reading_for_a_listener_with_its_own_delay():
    params = {"reaction_delay_s": 0.0, "reaction_delay_person_sd_s": 0.0, "reaction_delay_trial_sd_s": 0.0}
    l2f = LanguageToForce(params)
    prof = l2f.profile("push up quickly", 0.01, np.random.default_rng(0))
    assert abs(prof[2, 2]) > 0.5          # pushing within 20 ms of the start
    assert np.all(np.abs(LanguageToForce().profile("push up quickly", 0.01)[:29]) == 0)  # default: 0.3 s delay
    with pytest.raises(rgc.ConfigError, match="reaction_delay"):
        LanguageToForce({"reaction_delay": 0.0})
