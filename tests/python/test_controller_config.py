"""rgc.config.load_controller_params / dump_controller_params: the parameter-file contract."""
from __future__ import annotations

import numpy as np
import pytest
import tomli_w

import rgc
from rgc.config import dump_controller_params, load_controller_params, register_section


def test_defaults_are_the_paper():
    p = load_controller_params({})
    assert p.mode == rgc.ControlMode.Adaptive
    np.testing.assert_array_equal(p.admittance.M, 2.0 * np.eye(3))    # Eq. (51)
    np.testing.assert_array_equal(p.admittance.B, 17.7 * np.eye(3))   # Eq. (54)
    np.testing.assert_array_equal(p.gains.K_p, 18.8 * np.eye(3))      # Eq. (57)
    np.testing.assert_array_equal(p.gains.B_p, 11.4 * np.eye(3))
    np.testing.assert_array_equal(p.gains.K_v, 5.64 * np.eye(3))      # Eq. (59)
    np.testing.assert_array_equal(p.gains.B_v, 4.78 * np.eye(3))
    assert p.rollout.horizon_s == 4.0 and p.rollout.samples == 256 and p.rollout.every_k_ticks == 1
    assert p.baseline.k == 0.02
    assert p.estimator.rate_hz == 100.0


def test_scalar_vector_and_matrix_forms():
    K = [[20.0, 1.0, 0.0], [1.0, 15.0, 0.5], [0.0, 0.5, 18.0]]
    p = load_controller_params({"admittance": {"M": 3.0, "B": [10.0, 11.0, 12.0]}, "gains": {"K_p": K}})
    np.testing.assert_array_equal(p.admittance.M, 3.0 * np.eye(3))
    np.testing.assert_array_equal(p.admittance.B, np.diag([10.0, 11.0, 12.0]))
    np.testing.assert_array_equal(p.gains.K_p, np.array(K))


def test_every_section_is_read():
    p = load_controller_params({
        "mode": "baseline",
        "allocation": {"cost_law": "affine", "c_p_coefficients": [0, 1, 0], "c_v_coefficients": [1, 0, -1]},
        "rollout": {"horizon_s": 2.0, "samples": 64, "every_k_ticks": 5, "dynamics": "verbal_channel",
                    "allocation_factor": False, "projection": "full"},
        "baseline": {"allocation": "fixed", "k": 0.05, "fixed_A_p": 0.3},
        "gains": {"scale": {"baseline": {"physical": 4.0, "verbal": 2.0}}},
        "passes": {"repetitions": 5},
        "estimator": {"rate_hz": 50.0},
        "identification": {"K_p_r2": 0.37, "anything": "ignored"},
    })
    assert p.mode == rgc.ControlMode.Baseline
    assert p.allocation.cost_law == rgc.CostLaw.Affine
    assert p.rollout.samples == 64 and p.rollout.every_k_ticks == 5
    assert p.rollout.dynamics == rgc.RolloutDynamics.VerbalChannel and not p.rollout.allocation_factor
    assert p.rollout.projection == rgc.RolloutProjection.Full
    assert p.baseline.allocation == rgc.BaselineAllocation.Fixed and p.baseline.fixed_A_p == 0.3
    assert p.gains.baseline.physical == 4.0 and p.gains.adaptive.physical == 1.0
    assert p.passes.repetitions == 5
    assert p.estimator.rate_hz == 50.0


def test_prototype_preset():
    p = load_controller_params({"defaults": "prototype"})
    assert p.admittance.M[0, 0] == 4.0
    assert p.gains.adaptive.physical == 3.0 and p.gains.baseline.physical == 4.0
    assert p.rollout.dynamics == rgc.RolloutDynamics.VerbalChannel


def _same(a, b):
    da, db = dump_controller_params(a), dump_controller_params(b)
    assert da == db


def test_dump_round_trip_through_toml(tmp_path):
    p = load_controller_params({"mode": "verbal_only", "admittance": {"B": [10.0, 11.0, 12.0]},
                                "rollout": {"every_k_ticks": 4}, "baseline": {"k": 0.03}})
    d = dump_controller_params(p)
    path = tmp_path / "controller.toml"
    path.write_text(tomli_w.dumps(d))
    q = load_controller_params(path)
    _same(p, q)
    assert dump_controller_params(load_controller_params(d)) == d
    _same(rgc.ControllerParams.prototype_defaults(), load_controller_params(
        dump_controller_params(rgc.ControllerParams.prototype_defaults())))


@pytest.mark.parametrize("cfg, message", [
    ({"gains": {"K_x": 1.0}}, "unknown key 'gains.K_x'"),
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"rollout": {"horizon": 4.0}}, "unknown key 'rollout.horizon'"),
    ({"gains": {"K_p": [1.0, 2.0]}}, r"gains.K_p: expected a scalar, a 3-vector or a 3x3 matrix \(got shape \(2,\)\)"),
    ({"gains": {"K_p": -1.0}}, "gains.K_p: not positive definite"),
    ({"gains": {"B_v": [[1, 2, 0], [2, 1, 0], [0, 0, 1]]}}, "gains.B_v: not positive definite"),
    ({"gains": {"K_v": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}}, "gains.K_v: not symmetric"),
    ({"admittance": {"M": 0.0}}, "admittance.M: not positive definite"),
    ({"admittance": {"B": [1.0, -2.0, 3.0]}}, "admittance.B: not positive definite"),
    ({"admittance": {"M": "heavy"}}, "admittance.M: expected numbers"),
    ({"rollout": {"samples": 0}}, "rollout.samples"),
    ({"rollout": {"samples": 2.5}}, "rollout.samples: expected an integer"),
    ({"rollout": {"every_k_ticks": -1}}, "rollout.every_k_ticks"),
    ({"rollout": {"horizon_s": -4.0}}, "rollout.horizon_s"),
    ({"rollout": {"enabled": "yes"}}, "rollout.enabled: expected true or false"),
    ({"estimator": {"rate_hz": -100.0}}, "estimator.rate_hz: must be > 0"),
    ({"estimator": {"a": [[1, 2], [3, 4]]}}, "estimator.a: expected a 4x4 matrix"),
    ({"estimator": {"features": "pixels"}}, "estimator.features: expected one of"),
    ({"baseline": {"k": -0.02}}, "baseline.k"),
    ({"baseline": {"allocation": "random"}}, "baseline.allocation: expected one of"),
    ({"mode": "telepathic"}, "mode: expected one of"),
    ({"gains": {"scale": {"baseline": {"physical": 0.0}}}}, "gains.scale.baseline.physical: must be > 0"),
    ({"gains": {"scale": {"turbo": {"physical": 2.0}}}}, "unknown key 'gains.scale.turbo'"),
    ({"allocation": {"cost_law": "affine", "c_v_coefficients": [1, 0, 1]}}, "allocation.c_v_coefficients"),
    ({"passes": {"repetitions": 0}}, "passes.repetitions"),
    ({"defaults": "magic"}, "defaults: expected 'paper' or 'prototype'"),
])
def test_bad_values_name_the_field(cfg, message):
    with pytest.raises(rgc.ConfigError, match=message):
        load_controller_params(cfg)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[gains]\nK_p = [1.0, 2.0]\n")
    with pytest.raises(rgc.ConfigError, match=r"bad\.toml: gains\.K_p"):
        load_controller_params(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[gains\n")
    with pytest.raises(rgc.ConfigError, match="broken.toml: not valid TOML"):
        load_controller_params(broken)
    with pytest.raises(rgc.ConfigError, match="missing.toml: cannot read"):
        load_controller_params(tmp_path / "missing.toml")


def test_registered_sections():
    seen = {}
    register_section("test_extra_section", lambda params, table: seen.update(table))
    load_controller_params({"test_extra_section": {"limit": 3}})
    assert seen == {"limit": 3}
    with pytest.raises(ValueError):
        register_section("gains", None)


def test_cpp_validate_agrees():
    p = rgc.ControllerParams()
    p.rollout.every_k_ticks = 0
    with pytest.raises(rgc.ConfigError, match="rollout.every_k_ticks"):
        p.validate()
