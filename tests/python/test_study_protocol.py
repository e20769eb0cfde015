"""Protocol: cells, counterbalancing, seeds by identity, the config handed to run_trial."""
import itertools

import pytest

from rgc.study import config, protocol


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_balanced_latin_square(n):
    rows = protocol.balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for col in range(n):  # each item once per position in every block of n rows
        for block in range(len(rows) // n):
            assert sorted(r[col] for r in rows[block * n:(block + 1) * n]) == list(range(n))
    if n > 1:  # first-order carry-over balanced: each ordered pair adjacent equally often
        counts = {}
        for row in rows:
            for a, b in zip(row, row[1:]):
                counts[(a, b)] = counts.get((a, b), 0) + 1
        assert len(counts) == n * (n - 1)
        assert len(set(counts.values())) == 1


def test_cells_of_single_modality_conditions():
    cfg = config.resolve({"study": {"verbal_only_P": 1, "physical_only_V": 0}})
    assert protocol.condition_cells(cfg, "verbal_only") == [(1, 0), (1, 1)]
    assert protocol.condition_cells(cfg, "physical_only") == [(0, 0), (1, 0)]
    assert protocol.condition_cells(cfg, "adaptive") == [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_build_trials_counts_ids_and_order():
    cfg = config.resolve({"study": {"participants": 3, "trials_per_cell": 2}})
    specs = protocol.build_trials(cfg)
    per_participant = (2 + 2 + 4 * 4) * 2
    assert len(specs) == 3 * per_participant
    assert len({s.id for s in specs}) == len(specs)
    for p in range(3):
        mine = [s for s in specs if s.participant_index == p]
        assert [s.session_position for s in mine] == list(range(per_participant))
        blocks = [c for c, _ in itertools.groupby(s.condition for s in mine)]
        assert blocks == protocol.condition_order(cfg, p)
    # counterbalanced: participants start with different conditions
    assert len({protocol.condition_order(cfg, p)[0] for p in range(3)}) == 3


def test_seeds_depend_on_identity_only():
    a = protocol.build_trials(config.resolve({"study": {"participants": 2}}))
    b = protocol.build_trials(config.resolve({"study": {"participants": 2, "order": "as_listed",
                                                        "ablations": []}}))
    seeds_a = {s.id: s.seed for s in a}
    for s in b:  # same trial identity -> same seed, whatever the order and the other conditions
        assert seeds_a[s.id] == s.seed
    assert len(set(seeds_a.values())) == len(seeds_a)
    c = protocol.build_trials(config.resolve({"study": {"participants": 2, "seed": 1}}))
    assert all(seeds_a[s.id] != s.seed for s in c)


def test_run_trial_config_contract():
    cfg = config.resolve({"study": {"participants": 1, "repetitions": 3, "time_limit_s": 12.0,
                                    "fixed_P_hat": 0.25}, "sim": {"rate_hz": 125}})
    specs = {s.condition: s for s in protocol.build_trials(cfg)}
    person = {"tempo": 1.1}
    rc = protocol.run_trial_config(cfg, specs["adaptive"], person)
    assert rc["learner"] == person and rc["sim"] == {"rate_hz": 125}
    assert rc["trial"]["repetitions"] == 3 and rc["trial"]["time_limit_s"] == 12.0
    assert rc["trial"]["participant"] == 0 and "ablation" not in rc
    assert protocol.run_trial_config(cfg, specs["adaptive_oracle"], person)["ablation"] == {"estimator": "oracle"}
    assert protocol.run_trial_config(cfg, specs["adaptive_fixed"], person)["ablation"] == {
        "estimator": "fixed", "P_hat": 0.25, "V_hat": 0.5}
