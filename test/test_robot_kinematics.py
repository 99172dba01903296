"""puma_uncertainty.robot.kinematics against pybullet (the URDF), finite differences and itself.

test_robot_urdf.py ties the URDF to the published DH table independently; here the module's FK,
Jacobian, IK, damped least squares and gravity load are checked against that URDF in pybullet.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from puma_uncertainty.robot import kinematics as K
from puma_uncertainty.robot import puma560 as P

from pybullet_puma import REPO_URDF, link_pose, puma_client, set_q  # noqa: E402
LINK6, TOOL0 = 5, 8  # pybullet link indices


def configs(n: int = 24, seed: int = 7) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    named = [q.copy() for q in P.NAMED_CONFIGURATIONS.values()]
    return named + list(rng.uniform(P.Q_LOWER, P.Q_UPPER, size=(n, 6)))


@pytest.fixture(scope="module")
def sim():
    with puma_client() as (cid, body):
        pb.setGravity(0, 0, -9.81, physicsClientId=cid)
        yield cid, body


def rot_angle(r1: np.ndarray, r2: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(r1.T @ r2).as_rotvec()))


# --- forward kinematics ---------------------------------------------------------------------------

def test_fk_matches_pybullet(sim):
    for q in configs():
        set_q(sim, q)
        for index, pose in ((LINK6, K.wrist_pose(q)), (TOOL0, K.tool_pose(q))):
            got = link_pose(sim, index)
            assert np.linalg.norm(pose[:3, 3] - got[:3, 3]) < 1e-6, (index, q)
            assert rot_angle(pose[:3, :3], got[:3, :3]) < 1e-6, (index, q)


# Sanity values of the reference (../shared/reference/puma560.md): the wrist centre (DH frame 6
# origin) in the base frame [m].
WRIST_CENTRE_QZ = (0.4521, -0.15005, 1.1036)
WRIST_CENTRE_QR = (0.0203, -0.15005, 1.5354)


def test_fk_sanity_values():
    np.testing.assert_allclose(K.wrist_pose(P.NAMED_CONFIGURATIONS["qz"])[:3, 3], WRIST_CENTRE_QZ, atol=5e-5)
    np.testing.assert_allclose(K.wrist_pose(P.NAMED_CONFIGURATIONS["qr"])[:3, 3], WRIST_CENTRE_QR, atol=5e-5)
    # tool0 is TOOL_OFFSET beyond the wrist centre along z6 (straight up at qr)
    np.testing.assert_allclose(K.tool_pose(P.NAMED_CONFIGURATIONS["qr"])[:3, 3],
                               np.add(WRIST_CENTRE_QR, [0, 0, P.TOOL_OFFSET]), atol=5e-5)


def test_batches_equal_single_calls():
    qs = np.array(configs(6))
    batch = (K.dh_frames(qs), K.tool_pose(qs), K.jacobian(qs), K.gravity_torque(qs))
    for k, q in enumerate(qs):
        single = (K.dh_frames(q), K.tool_pose(q), K.jacobian(q), K.gravity_torque(q))
        for b, s in zip(batch, single):
            np.testing.assert_allclose(b[k], s, atol=1e-12)
    assert K.tool_pose(qs.reshape(2, 5, 6)).shape == (2, 5, 4, 4)


# --- Jacobian -------------------------------------------------------------------------------------

def numeric_jacobian(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    jac = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        tp, tm = K.tool_pose(q + dq), K.tool_pose(q - dq)
        jac[:3, i] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        jac[3:, i] = Rotation.from_matrix(tp[:3, :3] @ tm[:3, :3].T).as_rotvec() / (2 * h)
    return jac


def test_jacobian_matches_finite_differences():
    for q in configs(12):
        np.testing.assert_allclose(K.jacobian(q), numeric_jacobian(q), atol=1e-7, err_msg=str(q))


def test_jacobian_matches_pybullet(sim):
    cid, body = sim
    for q in configs(12):
        set_q(sim, q)
        zero = [0.0] * 6
        lin, ang = pb.calculateJacobian(body, TOOL0, [0.0, 0.0, 0.0], [float(v) for v in q], zero, zero,
                                        physicsClientId=cid)
        np.testing.assert_allclose(K.jacobian(q), np.vstack([lin, ang]), atol=1e-9, err_msg=str(q))


def test_wrist_jacobian_is_tool_offset_zero(sim):
    cid, body = sim
    q = configs(3)[-1]
    set_q(sim, q)
    zero = [0.0] * 6
    lin, _ = pb.calculateJacobian(body, LINK6, [0.0, 0.0, 0.0], [float(v) for v in q], zero, zero,
                                  physicsClientId=cid)
    np.testing.assert_allclose(K.jacobian(q, tool_offset=0.0)[:3], lin, atol=1e-9)


# --- damped least squares and IK ------------------------------------------------------------------

def stretched_singular() -> np.ndarray:
    """Elbow fully stretched (wrist centre on the shoulder-elbow line) and wrist singular (q5 = 0)."""
    return np.array([0.0, 0.0, -math.atan2(P.DH[3].d, P.DH[2].a), 0.0, 0.0, 0.0])


@pytest.mark.parametrize("q", [P.NAMED_CONFIGURATIONS["qz"], P.NAMED_CONFIGURATIONS["qs"],
                               stretched_singular()], ids=["qz", "qs", "stretched"])
def test_dls_bounded_at_singularities(q):
    jac = K.jacobian(q)
    assert K.manipulability(jac) < 1e-12  # a true singularity
    lam = K.damping(K.manipulability(jac))
    assert lam == pytest.approx(K.LAMBDA_MAX_DEFAULT)
    rng = np.random.default_rng(3)
    u, s, vt = np.linalg.svd(jac)
    for e in [u[:, -1] * 0.01, rng.normal(size=6) * 0.01]:  # along the lost direction, and any
        dq = K.dls_step(jac, e)
        assert np.all(np.isfinite(dq))
        assert np.linalg.norm(dq) <= np.linalg.norm(e) / (2 * lam) + 1e-12
        # it still makes progress: the residual does not grow
        assert np.linalg.norm(e - jac @ dq) <= np.linalg.norm(e) + 1e-15
    # a plain pseudo-inverse with a tiny cut-off blows up where DLS does not
    e = u[:, -1] * 0.01
    assert np.linalg.norm(np.linalg.pinv(jac, rcond=1e-20) @ e) > 100 * np.linalg.norm(K.dls_step(jac, e))


def test_dls_is_least_squares_away_from_singularities():
    q = P.NAMED_CONFIGURATIONS["qn"]
    jac = K.jacobian(q)
    assert K.damping(K.manipulability(jac)) == 0.0
    e = np.array([0.01, -0.02, 0.005, 0.01, 0.0, -0.01])
    np.testing.assert_allclose(K.dls_step(jac, e), np.linalg.solve(jac, e), atol=1e-12)
    # damping grows monotonically as the manipulability falls
    lams = [K.damping(w) for w in np.linspace(K.W0_DEFAULT, 0.0, 6)]
    assert lams[0] == 0.0 and all(b > a for a, b in zip(lams, lams[1:]))


def test_dls_converges_through_a_wrist_singularity():
    """Resolved-rate-style iterations from q5 = 0 (det J = 0) reach a nearby pose smoothly."""
    q = P.NAMED_CONFIGURATIONS["qz"].copy()
    target = K.tool_pose(q + np.array([0.05, -0.05, 0.05, 0.2, 0.1, -0.2]))
    for _ in range(200):
        pose = K.tool_pose(q)
        e = np.concatenate([target[:3, 3] - pose[:3, 3], K.orientation_error(target[:3, :3], pose[:3, :3])])
        dq = K.dls_step(K.jacobian(q), e)
        assert np.linalg.norm(dq) < 0.5
        q = q + dq
    assert np.linalg.norm(e) < 1e-8


def test_ik_position_reaches_targets_within_limits():
    rng = np.random.default_rng(11)
    for q_true in rng.uniform(P.Q_LOWER, P.Q_UPPER, size=(12, 6)):
        target = K.tool_pose(q_true)[:3, 3]
        res = K.inverse_kinematics(target)
        assert res.success, (q_true, res)
        assert np.linalg.norm(K.tool_pose(res.q)[:3, 3] - target) < 1e-6
        assert np.all(res.q >= P.Q_LOWER) and np.all(res.q <= P.Q_UPPER)


def test_ik_pose_reaches_targets_within_limits():
    rng = np.random.default_rng(12)
    for q_true in rng.uniform(P.Q_LOWER, P.Q_UPPER, size=(8, 6)):
        target = K.tool_pose(q_true)
        res = K.inverse_kinematics(target[:3, 3], target[:3, :3], q0=P.NAMED_CONFIGURATIONS["qz"])
        assert res.success, (q_true, res)
        reached = K.tool_pose(res.q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-6
        assert rot_angle(reached[:3, :3], target[:3, :3]) < 1e-6
        assert np.all(res.q >= P.Q_LOWER) and np.all(res.q <= P.Q_UPPER)


def test_ik_unreachable_target_reports_failure():
    res = K.inverse_kinematics([3.0, 0.0, 0.5], restarts=1, max_iterations=100)
    assert not res.success and res.position_error > 1.0
    assert np.all(res.q >= P.Q_LOWER) and np.all(res.q <= P.Q_UPPER)


# --- gravity load ---------------------------------------------------------------------------------

def test_gravity_torque_matches_pybullet_inverse_dynamics(sim):
    cid, body = sim
    for q in configs(10):
        tau = pb.calculateInverseDynamics(body, [float(v) for v in q], [0.0] * 6, [0.0] * 6,
                                          physicsClientId=cid)
        np.testing.assert_allclose(K.gravity_torque(q), tau, atol=1e-3, err_msg=str(q))


def test_gravity_torque_payload_and_virtual_work():
    q = configs(2)[-1]
    # the payload's share is its weight through the tool-point Jacobians
    extra = sum(-K.jacobian(q, dz)[:3].T @ (m * P.GRAVITY) for _, m, dz in P.PAYLOAD)
    np.testing.assert_allclose(K.gravity_torque(q) - K.gravity_torque(q, payload=False), extra, atol=1e-12)
    # holding torque = gradient of the potential energy (finite differences)
    def potential(qq: np.ndarray) -> float:
        coms, masses = K._point_masses(qq)
        return float(-np.sum(masses * (coms @ P.GRAVITY)))
    h = 1e-6
    grad = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(6)]
    np.testing.assert_allclose(K.gravity_torque(q), grad, atol=1e-6)
    assert np.all(np.abs(K.gravity_torque(np.array(configs()))) < P.EFFORT_LIMIT)


# --- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("fn", [K.dh_frames, K.wrist_pose, K.tool_pose, K.jacobian, K.gravity_torque])
@pytest.mark.parametrize("bad", [[0.0] * 5, [0.0] * 7, [0.0, 0.0, np.nan, 0.0, 0.0, 0.0],
                                 [np.inf] * 6, 1.0, "abc"])
def test_bad_q_raises(fn, bad):
    with pytest.raises(ValueError, match="q"):
        fn(bad)


def test_bad_arguments_raise():
    jac = K.jacobian(P.NAMED_CONFIGURATIONS["qn"])
    with pytest.raises(ValueError, match="error"):
        K.dls_step(jac, np.zeros(5))
    with pytest.raises(ValueError, match="error"):
        K.dls_step(jac, [np.nan] * 6)
    with pytest.raises(ValueError, match="jac"):
        K.dls_step(np.full((6, 6), np.nan), np.zeros(6))
    with pytest.raises(ValueError, match="w0"):
        K.damping(0.1, w0=0.0)
    with pytest.raises(ValueError, match="position"):
        K.inverse_kinematics([0.5, 0.0])
    with pytest.raises(ValueError, match="position"):
        K.inverse_kinematics([0.5, np.nan, 0.5])
    with pytest.raises(ValueError, match="rotation"):
        K.inverse_kinematics([0.5, 0.0, 0.5], rotation=np.ones((3, 3)))
    with pytest.raises(ValueError, match="q0"):
        K.inverse_kinematics([0.5, 0.0, 0.5], q0=[0.0] * 4)
    with pytest.raises(ValueError, match="tool_offset"):
        K.jacobian(P.NAMED_CONFIGURATIONS["qn"], tool_offset=np.nan)
    with pytest.raises(ValueError, match="theta"):
        K.dh_transform(0.1, 0.2, 0.3, np.nan)
