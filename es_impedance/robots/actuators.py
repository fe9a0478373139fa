"""Actuators and limits of a loaded arm: where its torque and speed limits come from, and
the one direct torque motor per arm joint that the MuJoCo model gets.

Torque limits (N m, per joint): the RobotSpec's ``torque_limit``; else the file's direct
torque motor ``ctrlrange`` (gear 1, no bias), the joint's ``actuatorfrcrange``, or the
``forcerange`` times |gear| of another joint actuator (a position servo, replaced by a
motor); else the URDF ``<limit effort>``. Speed limits (rad/s): the spec's
``velocity_limit``; else the MJCF ``<numeric name="max_joint_velocity">`` (one value per
arm joint); else the URDF ``<limit velocity>``. Missing ones are a RobotModelError naming
the keyword to pass.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..exceptions import InvalidInputError, RobotModelError

__all__ = ["per_joint", "torque_limits", "velocity_limits", "set_motors"]


def per_joint(values, nq: int, what: str, broadcast: bool = True) -> np.ndarray:
    """``values`` as nq floats, one per arm joint (a single value broadcast unless
    ``broadcast`` is False); InvalidInputError naming ``what`` otherwise."""
    arr = np.asarray(values, dtype=np.float64)
    if broadcast and arr.size == 1:
        arr = np.full(nq, float(arr.reshape(-1)[0]))
    if arr.shape != (nq,):
        raise InvalidInputError(f"{what}: expected {nq} values (one per arm joint), got {arr.size}")
    return arr


def _is_torque_motor(raw: mujoco.MjModel, a: int) -> bool:
    return bool(
        raw.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and raw.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and raw.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED and raw.actuator_gainprm[a, 0] == 1.0
        and raw.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
        and raw.actuator_gear[a, 0] == 1.0 and not np.any(raw.actuator_gear[a, 1:])
    )


def _motor_of(raw: mujoco.MjModel, arm) -> dict[str, int]:
    out = {}
    for a in range(raw.nu):
        if _is_torque_motor(raw, a):
            out.setdefault(raw.joint(int(raw.actuator_trnid[a, 0])).name, a)
    return {n: out[n] for n in arm if n in out}


def torque_limits(spec, full, raw, arm, fmt, where) -> np.ndarray:
    """(nq, 2) torque range (N m): the spec; else the file's torque motor ctrlrange, the
    joint's actuatorfrcrange, or the forcerange (times |gear|) of a joint actuator (e.g. a
    position servo, which the loader replaces by a torque motor); else URDF effort."""
    nq = len(arm)
    if spec.torque_limit is not None:
        lim = per_joint(spec.torque_limit, nq, "torque_limit")
        return np.c_[-lim, lim]
    out = np.full((nq, 2), np.nan)
    motors = _motor_of(raw, arm)
    for i, name in enumerate(arm):
        jid = raw.joint(name).id
        forced = [a for a in range(raw.nu) if raw.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                  and raw.actuator_trnid[a, 0] == jid and raw.actuator_forcelimited[a]]
        if name in motors and raw.actuator_ctrllimited[motors[name]]:
            out[i] = raw.actuator_ctrlrange[motors[name]]
        elif raw.jnt_actfrclimited[jid]:
            out[i] = raw.jnt_actfrcrange[jid]
        elif forced:
            out[i] = raw.actuator_forcerange[forced[0]] * abs(raw.actuator_gear[forced[0], 0])
        elif fmt == "urdf":
            effort = full.effortLimit[full.idx_vs[full.getJointId(name)]]
            if np.isfinite(effort) and effort > 0.0:
                out[i] = (-effort, effort)
    missing = [n for n, row in zip(arm, out) if not np.isfinite(row).all()]
    if missing:
        raise RobotModelError(f"{where}: no torque limits for joint(s) {missing} in the file (no torque motor with a "
                              "ctrlrange, no actuatorfrcrange or actuator forcerange, no <limit effort>): pass "
                              "torque_limit= (N m, per joint)")
    return out


def velocity_limits(spec, full, raw, arm, fmt, where) -> np.ndarray:
    """(nq,) joint speed limits (rad/s): the spec; else the MJCF <numeric
    name="max_joint_velocity">; else the URDF <limit velocity> (RobotModelError if none)."""
    nq = len(arm)
    if spec.velocity_limit is not None:
        return per_joint(spec.velocity_limit, nq, "velocity_limit")
    try:
        data = raw.numeric("max_joint_velocity").data.copy()
    except KeyError:
        data = None
    if data is not None:
        if data.shape != (nq,):
            raise RobotModelError(f"{where}: <numeric name=\"max_joint_velocity\"> holds {data.size} values, expected "
                                  f"{nq} (one per arm joint {list(arm)}); or pass velocity_limit=")
        return data
    if fmt == "urdf":
        vel = np.array([full.velocityLimit[full.idx_vs[full.getJointId(n)]] for n in arm])
        if np.all(np.isfinite(vel) & (vel > 0.0)):
            return vel
    raise RobotModelError(f"{where}: no joint speed limits in the file (MJCF <numeric name=\"max_joint_velocity\">, "
                          "URDF <limit velocity>): pass velocity_limit= (rad/s, per joint)")


def set_motors(mjs, raw: mujoco.MjModel, arm, torque: np.ndarray) -> None:
    """One direct torque motor per arm joint, in chain order, ctrlrange = the torque limits."""
    motors = _motor_of(raw, arm)
    keep = raw.nu == len(arm) and [motors.get(n) for n in arm] == list(range(len(arm)))
    if not keep:
        for act in list(mjs.actuators):
            mjs.delete(act)
    for i, name in enumerate(arm):
        if keep:
            act = mjs.actuators[i]
        else:
            act = mjs.add_actuator(name=f"{name}_motor", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.gear[0] = 1.0
        act.ctrllimited = 1
        act.ctrlrange = torque[i].copy()
