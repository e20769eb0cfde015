"""rgc.RobotModel against a NumPy DH product, finite differences and its own inverse."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rgc

HALF_PI = np.pi / 2
DH = {
    "ur5": dict(d=[0.089159, 0, 0, 0.10915, 0.09465, 0.0823], a=[0, -0.425, -0.39225, 0, 0, 0]),
    "ur5e": dict(d=[0.1625, 0, 0, 0.1333, 0.0997, 0.0996], a=[0, -0.425, -0.3922, 0, 0, 0]),
}
ALPHA = [HALF_PI, 0, 0, HALF_PI, -HALF_PI, 0]


def dh_product(name: str, q: np.ndarray) -> np.ndarray:
    """Universal Robots' standard DH chain, T = prod Rz(q) Tz(d) Tx(a) Rx(alpha)."""
    T = np.eye(4)
    for qi, d, a, al in zip(q, DH[name]["d"], DH[name]["a"], ALPHA):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
    return T


@pytest.fixture(params=["ur5", "ur5e"])
def model(request):
    return request.param, getattr(rgc.RobotModel, request.param)()


def test_properties(model):
    name, m = model
    assert m.n_joints == 6
    np.testing.assert_allclose(m.joint_limits, np.tile([-2 * np.pi, 2 * np.pi], (6, 1)))
    np.testing.assert_allclose(m.velocity_limits, np.full(6, np.pi))
    assert m.base_link == "base" and m.tip_link == "tool0"


def test_ur5_tool0_at_zero():
    T = rgc.RobotModel.ur5().fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-12)


def test_fk_matches_dh_product(model):
    name, m = model
    rng = np.random.default_rng(1)
    for q in rng.uniform(-2 * np.pi, 2 * np.pi, size=(1000, 6)):
        np.testing.assert_allclose(m.fk(q), dh_product(name, q), atol=1e-9)


def test_jacobian_matches_central_differences(model):
    _, m = model
    rng = np.random.default_rng(2)
    h = 1e-6
    for q in rng.uniform(-np.pi, np.pi, size=(50, 6)):
        J = m.jacobian(q)
        R = m.fk(q)[:3, :3]
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            Tp, Tm = m.fk(q + dq), m.fk(q - dq)
            np.testing.assert_allclose(J[:3, j], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-7)
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ R.T
            np.testing.assert_allclose(J[3:, j], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-7)


def test_ik_velocity_residual_and_limits(model):
    _, m = model
    rng = np.random.default_rng(3)
    checked = 0
    for q in rng.uniform(-np.pi, np.pi, size=(500, 6)):
        J = m.jacobian(q)
        if np.linalg.svd(J, compute_uv=False).min() < 0.08:
            continue
        twist = rng.normal(0, 0.03, 6)
        qd = m.ik_velocity(q, twist)
        if np.abs(qd).max() >= np.pi - 1e-12:
            continue  # scaled to the limits: residual not expected to vanish
        np.testing.assert_allclose(J @ qd, twist, atol=1e-10)
        checked += 1
    assert checked > 100


def test_ik_velocity_bounded_at_singularity():
    m = rgc.RobotModel.ur5()
    twist = np.array([0.1, 0.1, 0.1, 0.2, 0.2, 0.2])
    qd = m.ik_velocity(np.zeros(6), twist)  # wrist singular, arm stretched
    assert np.all(np.isfinite(qd))
    assert np.abs(qd).max() <= np.pi + 1e-12
    assert np.linalg.norm(qd) <= np.linalg.norm(twist) / (2 * rgc.DlsSettings().lambda_max) + 1e-9


def test_ik_position_round_trip(model):
    _, m = model
    rng = np.random.default_rng(4)
    ok = 0
    for q_true in rng.uniform(-np.pi, np.pi, size=(100, 6)):
        T = m.fk(q_true)
        q, converged = m.ik_position(T, q_true + rng.normal(0, 0.3, 6))
        if converged:
            ok += 1
            np.testing.assert_allclose(m.fk(q), T, atol=1e-9)
    assert ok >= 95


@pytest.mark.parametrize(
    "call, fragment",
    [
        (lambda m: m.fk(np.zeros(5)), "must have 6 entries"),
        (lambda m: m.fk([0, 0, np.nan, 0, 0, 0]), "q[2] is not finite"),
        (lambda m: m.jacobian([0, 0, 0, np.inf, 0, 0]), "q[3] is not finite"),
        (lambda m: m.ik_velocity(np.zeros(6), [0, 0, np.nan, 0, 0, 0]), "twist[2] is not finite"),
        (lambda m: m.ik_velocity(np.zeros(6), [0, 0, 0]), "twist must have 6 entries"),
        (lambda m: m.ik_position(np.eye(3), np.zeros(6)), "must be 4x4"),
        (lambda m: m.ik_position(np.eye(4), np.full(6, np.nan)), "q_seed[0] is not finite"),
    ],
)
def test_bad_arguments(call, fragment):
    m = rgc.RobotModel.ur5e()
    with pytest.raises(rgc.InvalidArgument, match=None) as info:
        call(m)
    assert fragment in str(info.value)
    assert isinstance(info.value, rgc.Error) and isinstance(info.value, ValueError)


def test_bad_urdf_files(tmp_path: Path):
    with pytest.raises(rgc.UrdfError, match="missing.urdf"):
        rgc.RobotModel.from_urdf(tmp_path / "missing.urdf")
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='base'>")
    with pytest.raises(rgc.UrdfError, match="broken.urdf"):
        rgc.RobotModel.from_urdf(bad)
    ur5 = rgc.RobotModel.ur5().source
    with pytest.raises(rgc.UrdfError, match="'world'"):
        rgc.RobotModel.from_urdf(ur5, base="world")
    with pytest.raises(rgc.UrdfError, match="'flange'"):
        rgc.RobotModel.from_urdf(ur5, tip="flange")
    assert issubclass(rgc.UrdfError, rgc.Error)


def test_custom_urdf_subchain():
    m = rgc.RobotModel.from_urdf(rgc.RobotModel.ur5().source, base="base", tip="forearm_link")
    assert m.n_joints == 3
    assert m.joint_names == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]


def test_packaged_urdfs_come_from_the_installed_package():
    """The URDFs ship inside rgc (wheel or build tree), not read from the source checkout's urdf/."""
    src_urdf = Path(__file__).resolve().parents[2] / "urdf"
    for name in ("ur5", "ur5e"):
        path = Path(getattr(rgc.RobotModel, name)().source).resolve()
        assert path.parent.name == "urdf" and path.parent.parent.name == "rgc"
        assert path.parent != src_urdf.resolve()
    # From a fresh interpreter started outside the source tree.
    env = dict(os.environ)
    if env.get("PYTHONPATH"):  # a developer build: keep its entries valid from another cwd
        env["PYTHONPATH"] = os.pathsep.join(str(Path(p).resolve()) for p in env["PYTHONPATH"].split(os.pathsep))
    out = subprocess.run(
        [sys.executable, "-c", "import rgc; print(rgc.RobotModel.ur5e().source)"],
        capture_output=True, text=True, cwd="/", check=True, env=env,
    )
    assert out.stdout.strip().endswith("rgc/urdf/ur5e.urdf")


def test_example_runs():
    example = Path(__file__).resolve().parents[2] / "examples" / "ur5e_kinematics.py"
    out = subprocess.run([sys.executable, str(example)], capture_output=True, text=True, check=True)
    assert "round trip error" in out.stdout
