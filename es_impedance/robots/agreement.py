"""Does Pinocchio see the same arm as MuJoCo? The load-time cross-check.

Both parsers read one model file; :func:`check_agreement` compares, at q_home and a few
seeded configurations within the joint limits, in this order:

    tool position p (m), tool rotation R, tool Jacobian [J_p; J_w] (LOCAL_WORLD_ALIGNED vs
    mj_jacSite), gravity g(q) (N m, vs qfrc_bias at zero velocity), mass matrix M(q)
    (kg m^2, vs mj_fullM)

and raises :class:`~es_impedance.exceptions.RobotModelError` naming the first entry that
differs by more than ``tol * (1 + |MuJoCo value|)``: the quantity, the index (joint names
for g and M), both values and the configuration.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from ..exceptions import RobotModelError

AGREEMENT_TOL = 1e-9


def crba_adds_armature(robot) -> bool:
    """Whether this Pinocchio's crba already adds ``model.armature`` to diag(M)."""
    pm = robot.pin_model
    data = pm.createData()
    q = 0.5 * (robot.lower + robot.upper)
    with_arm = pin.crba(pm, data, q).copy()
    saved = pm.armature.copy()
    pm.armature = np.zeros(pm.nv)
    without = pin.crba(pm, data, q).copy()
    pm.armature = saved
    return bool(np.allclose(np.diag(with_arm - without), saved, atol=1e-12))


def agreement_configs(robot, n_random: int = 3, seed: int = 0) -> np.ndarray:
    """q_home and ``n_random`` seeded uniform configurations within the limits, (1 + n, nq)."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(n_random, robot.nq))
    return np.vstack([np.asarray(robot.q_home, dtype=np.float64)[None], qs])


def disagreements(robot, q, data: mujoco.MjData | None = None) -> list[tuple[str, str, float, float]]:
    """Every (quantity, index, Pinocchio value, MuJoCo value) at one configuration, in the
    order of the module docstring (the caller decides what counts as a disagreement)."""
    m = robot.mj_model
    d = mujoco.MjData(m) if data is None else data
    nq, sid = robot.nq, robot.tool_site_id
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    jacp, jacr = np.zeros((3, nq)), np.zeros((3, nq))
    mujoco.mj_jacSite(m, d, jacp, jacr, sid)
    full = np.zeros((nq, nq))
    mujoco.mj_fullM(m, d, full)
    p, R = robot.forward_kinematics(q)
    names = robot.joint_names
    out = []
    out += [("tool position", "xyz"[i], p[i], d.site_xpos[sid][i]) for i in range(3)]
    Rm = d.site_xmat[sid].reshape(3, 3)
    out += [("tool rotation", f"R[{i}, {k}]", R[i, k], Rm[i, k]) for i in range(3) for k in range(3)]
    J, Jm = robot.jacobian(q), np.vstack([jacp, jacr])
    out += [("tool Jacobian", f"J[{i}, {names[k]}]", J[i, k], Jm[i, k]) for i in range(6) for k in range(nq)]
    g = robot.gravity(q)
    out += [("gravity", names[k], g[k], d.qfrc_bias[k]) for k in range(nq)]
    M = robot.mass_matrix(q)
    out += [("mass matrix", f"M[{names[i]}, {names[k]}]", M[i, k], full[i, k]) for i in range(nq) for k in range(nq)]
    return out


def check_agreement(robot, qs=None, tol: float = AGREEMENT_TOL) -> None:
    """Raise RobotModelError at the first quantity where Pinocchio and MuJoCo differ by
    more than tol * (1 + |MuJoCo value|) over ``qs`` (default :func:`agreement_configs`)."""
    qs = agreement_configs(robot) if qs is None else np.atleast_2d(np.asarray(qs, dtype=np.float64))
    d = mujoco.MjData(robot.mj_model)
    for c, q in enumerate(qs):
        for what, index, a, b in disagreements(robot, q, d):
            if not abs(a - b) <= tol * (1.0 + abs(b)):
                raise RobotModelError(
                    f"{robot.mjcf_path} (robot {robot.name!r}): Pinocchio and MuJoCo disagree on the {what} "
                    f"{index} at configuration {c} q = {np.round(q, 6).tolist()}: Pinocchio {a:.9g}, MuJoCo {b:.9g} "
                    f"(difference {abs(a - b):.3g}). A parser quirk? Pinocchio 4.1.0 drops the pose of a "
                    "first jointless body under <worldbody> (wrap the robot in an identity-pose root "
                    "body); inertia computed from geoms by one parser only; a joint axis or frame "
                    "convention one parser reads differently"
                )
