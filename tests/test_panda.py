"""Our Franka Emika Panda model (es_impedance/robots/panda.xml) against the published data.

The DH test builds the frames from Franka's modified-DH table here, independently of the
model file; a table with one sign flipped must fail the same comparison. The agreement
test also runs on a Pinocchio model with a perturbed link (must disagree).
"""

from __future__ import annotations

import dataclasses
from math import cos, pi, sin

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from es_impedance.exceptions import RobotModelError
from es_impedance.robots import check_agreement, load_robot
from es_impedance.robots.agreement import disagreements

# shared/reference/panda.md: (a_{i-1}, d_i, alpha_{i-1}) per joint, then the flange.
DH = [(0.0, 0.333, 0.0), (0.0, 0.0, -pi / 2), (0.0, 0.316, pi / 2), (0.0825, 0.0, pi / 2),
      (-0.0825, 0.384, -pi / 2), (0.0, 0.0, pi / 2), (0.088, 0.0, pi / 2)]
FLANGE = (0.0, 0.107, 0.0)
LIMITS = [(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698),
          (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973)]
SPEED = [2.1750] * 4 + [2.6100] * 3
TORQUE = [87.0] * 4 + [12.0] * 3
ARMATURE = [0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055]
READY = [0.0, -pi / 4, 0.0, -3 * pi / 4, 0.0, pi / 2, pi / 4]
# Gaz et al. 2019, identified feasible parameters: mass (kg), CoM (m, link frame).
GAZ_MASS = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522]
GAZ_COM = [(3.875e-03, 2.081e-03, 0.0), (-3.141e-03, -2.872e-02, 3.495e-03), (2.7518e-02, 3.9252e-02, -6.6502e-02),
           (-5.317e-02, 1.04419e-01, 2.7454e-02), (-1.1953e-02, 4.1065e-02, -3.8437e-02),
           (6.0149e-02, -1.4117e-02, -1.0517e-02), (1.0517e-02, -4.252e-03, 6.1597e-02)]
# Barycentric inertia (kg m^2) about the CoM, link-frame axes: Ixx, Ixy, Ixz, Iyy, Iyz, Izz.
GAZ_INERTIA = [(7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03),
               (7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02),
               (3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02),
               (2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02),
               (3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03),
               (1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03),
               (1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03)]
N_CONFIGS = 200


def rot_x(a):
    return np.array([[1, 0, 0], [0, cos(a), -sin(a)], [0, sin(a), cos(a)]])


def rot_z(a):
    return np.array([[cos(a), -sin(a), 0], [sin(a), cos(a), 0], [0, 0, 1]])


def dh_frames(q, table=DH, flange=FLANGE):
    """World poses (R, p) of frames 1..7 and the flange from the modified-DH table:
    T_i = T_{i-1} Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Rot_z(theta_i) Trans_z(d_i)."""
    R, p = np.eye(3), np.zeros(3)
    out = []
    for (a, d, alpha), theta in zip(list(table) + [flange], list(q) + [0.0]):
        R = R @ rot_x(alpha)
        p = p + R @ np.array([a, 0.0, 0.0])
        R = R @ rot_z(theta)
        p = p + R @ np.array([0.0, 0.0, d])
        out.append((R.copy(), p.copy()))
    return out


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def configs(robot, n, seed):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, robot.nq))


def dh_error(robot, qs, table=DH):
    """Max deviation of MuJoCo's joint axes / anchors and the flange pose from the DH frames."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    worst = 0.0
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = dh_frames(q, table)
        for j in range(7):
            R, p = frames[j]
            worst = max(worst, np.abs(d.xaxis[j] - R[:, 2]).max(), np.abs(d.xanchor[j] - p).max())
        R, p = frames[7]
        p_f, R_f = robot.forward_kinematics(q)
        worst = max(worst, np.abs(p_f - p).max(), np.abs(R_f - R).max())
    return worst


def test_joint_axes_match_the_published_dh_table(panda):
    qs = np.vstack([np.zeros(7), panda.q_home, configs(panda, 100, seed=1)])
    assert dh_error(panda, qs) < 1e-12
    # Broken fixture: the same table with alpha_4 of the wrong sign.
    wrong = list(DH)
    wrong[4] = (-0.0825, 0.384, pi / 2)
    assert dh_error(panda, qs, wrong) > 1e-2


def test_pinocchio_and_mujoco_agree_to_1e12_over_200_configurations(panda):
    qs = configs(panda, N_CONFIGS, seed=2)
    worst: dict[str, float] = {}
    d = mujoco.MjData(panda.mj_model)
    for q in qs:
        for what, _, a, b in disagreements(panda, q, d):
            worst[what] = max(worst.get(what, 0.0), abs(a - b))
    print("\npanda: max |Pinocchio - MuJoCo| over 200 configurations: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert set(worst) == {"tool position", "tool rotation", "tool Jacobian", "gravity", "mass matrix"}
    assert all(v <= 1e-12 for v in worst.values()), worst
    check_agreement(panda, qs, tol=1e-12)
    # Broken fixture: link 5 1 % heavier in Pinocchio only.
    pm = panda.pin_model.copy()
    inertia = pm.inertias[5]
    pm.inertias[5] = pin.Inertia(1.01 * inertia.mass, inertia.lever, inertia.inertia)
    heavy = dataclasses.replace(panda, pin_model=pm, pin_data=pm.createData())
    with pytest.raises(RobotModelError, match=r"disagree on the gravity panda_joint"):
        check_agreement(heavy, qs[:5])


def test_limits_armature_and_inertia_match_the_references(panda):
    np.testing.assert_array_equal(np.c_[panda.lower, panda.upper], LIMITS)
    np.testing.assert_array_equal(panda.velocity_limit, SPEED)
    np.testing.assert_array_equal(panda.torque_upper, TORQUE)
    np.testing.assert_array_equal(panda.torque_lower, -np.array(TORQUE))
    np.testing.assert_array_equal(panda.armature, ARMATURE)
    np.testing.assert_array_equal(panda.damping, 0.0)  # friction left out (documented in panda.xml)
    m = panda.mj_model
    for k in range(7):
        body = m.body(f"panda_link{k + 1}")
        assert body.mass[0] == GAZ_MASS[k]
        np.testing.assert_allclose(body.ipos, GAZ_COM[k], rtol=0, atol=1e-15)
    # Pinocchio carries the same masses and centres of mass.
    for k in range(7):
        assert panda.pin_model.inertias[k + 1].mass == pytest.approx(GAZ_MASS[k], abs=1e-12)
        np.testing.assert_allclose(panda.pin_model.inertias[k + 1].lever, GAZ_COM[k], atol=1e-12)
    for k, (xx, xy, xz, yy, yz, zz) in enumerate(GAZ_INERTIA):
        tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        np.testing.assert_allclose(panda.pin_model.inertias[k + 1].inertia, tensor, rtol=0, atol=1e-12)
        body = m.body(f"panda_link{k + 1}")
        Rq = np.zeros(9)
        mujoco.mju_quat2Mat(Rq, body.iquat)
        Rq = Rq.reshape(3, 3)
        np.testing.assert_allclose(Rq @ np.diag(body.inertia) @ Rq.T, tensor, rtol=0, atol=1e-12)
    assert sum(GAZ_MASS) == pytest.approx(16.06, abs=0.01)  # links 1-7


def test_home_is_the_ready_pose_and_the_hand_tool_offset(panda):
    np.testing.assert_allclose(panda.q_home, READY, rtol=0, atol=1e-15)
    assert panda.within_limits(panda.q_home)
    p, R = panda.forward_kinematics(panda.q_home)
    # The ready pose puts the flange 0.307 m in front of the base, 0.59 m up, pointing down.
    np.testing.assert_allclose(p, [0.30689, 0.0, 0.59028], atol=1e-5)
    assert R[:, 2] @ [0, 0, -1] > 1 - 1e-12
    assert np.linalg.svd(panda.jacobian(panda.q_home), compute_uv=False).min() > 0.2
    hand = load_robot("panda_hand")
    q = configs(panda, 1, seed=4)[0]
    p_f, R_f = panda.forward_kinematics(q)
    p_h, R_h = hand.forward_kinematics(q)
    np.testing.assert_allclose(p_h, p_f + R_f @ [0, 0, 0.1034], atol=1e-12)
    np.testing.assert_allclose(R_h, R_f @ rot_z(-pi / 4), atol=1e-12)
    d = hand.make_mj_data(q)
    np.testing.assert_allclose(d.site_xpos[hand.tool_site_id], p_h, atol=1e-12)


def test_posed_root_panda_is_refused(panda, tmp_path):
    # The layout the identity root avoids: Pinocchio 4.1.0 drops the pose, the loader says so.
    text = panda.mjcf_path.read_text()
    old = '<body name="panda_link0" pos="0 0 0" quat="1 0 0 0">'
    assert old in text
    path = tmp_path / "panda_posed.xml"
    path.write_text(text.replace(old, '<body name="panda_link0" pos="0.1 0 0.2" quat="1 0 0 0">'))
    if pin.__version__ != "4.1.0":
        pytest.skip("the quirk is specific to pinocchio 4.1.0")
    with pytest.raises(RobotModelError, match=r"disagree on the tool position"):
        load_robot("panda", file=str(path))


def test_coriolis_matches_mujoco_bias_and_mdot_minus_2c_is_skew(panda):
    m = panda.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    h = 1e-6
    for q in configs(panda, 20, seed=8):
        v = rng.normal(size=7)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        C = panda.coriolis_matrix(q, v)
        np.testing.assert_allclose(C @ v + panda.gravity(q), d.qfrc_bias, atol=1e-11)
        mdot = (panda.mass_matrix(q + h * v) - panda.mass_matrix(q - h * v)) / (2 * h)
        assert np.abs(mdot - C - C.T).max() < 1e-6
        # Broken fixture: the transposed factorisation gives the same C v only by accident.
        assert np.abs((C.T @ v) - (C @ v)).max() > 1e-6
