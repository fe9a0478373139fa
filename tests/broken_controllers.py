"""Broken (and correct) Cartesian controllers for the controller verifier's tests.

Each broken fixture names the checks of verify.controller that must flag it (FLAGGED_BY).
Correct fixtures (plain, with an unprojected posture term, with a joint-limit term) must
pass every check. ``light_gravity_model`` (a small energy gain, about 0.1 J) is kept out of
BROKEN: it pins the closed-loop ledger's tolerance on its own.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import es_impedance as es
from es_impedance.control.controller import CartesianESController, JointLimitTerm, PostureTerm


def reasonable_policy(seed: int = 0, stiffness: float = 100.0, d_min: float = 5.0) -> es.ESPolicy:
    """A translational policy stiff and damped enough to converge within ~2 s on YuMi."""
    return es.ESPolicy(3, seed=seed, eta_init=stiffness, eta_bounds=(1e-3, 1e4), d_min=d_min)


def stiff_policy(seed: int = 0) -> es.ESPolicy:
    """2 kN/m with little damping: its energy ledger breaks at sample rates near 60 Hz."""
    return es.ESPolicy(3, seed=seed, eta_init=2000.0, eta_bounds=(1e-3, 1e4), d_min=1.0)


# ---------------------------------------------------------------------- correct
def correct_plain(robot, policy=None) -> CartesianESController:
    return CartesianESController(robot, policy or reasonable_policy())


def correct_with_posture(robot, policy=None) -> CartesianESController:
    return CartesianESController(robot, policy or reasonable_policy(), posture=PostureTerm(2.0))


def correct_with_limits(robot, policy=None) -> CartesianESController:
    return CartesianESController(robot, policy or reasonable_policy(), joint_limits=JointLimitTerm(0.3, 20.0))


def correct_with_tank(robot, policy=None) -> CartesianESController:
    """Moving goals and stiffness paid from an energy tank (with velocity feed-forward)."""
    return CartesianESController(robot, policy or reasonable_policy(), tank=es.EnergyTank(2.0, 1.0),
                                 max_goal_speed=0.5, feedforward=True)


CORRECT = {"plain": correct_plain, "posture": correct_with_posture, "joint_limits": correct_with_limits,
           "tank": correct_with_tank}


# ---------------------------------------------------------------------- broken
def missing_gravity(robot, policy=None) -> CartesianESController:
    """No g(q): the arm sags and gravity does work the storage function does not count."""
    return CartesianESController(robot, policy or reasonable_policy(), gravity_compensation=False)


def projected_posture(robot, policy=None, stiffness: float = 20.0) -> CartesianESController:
    """Null-space posture N^T (-K (q - q_ref)): not the gradient of any potential."""
    return CartesianESController(robot, policy or reasonable_policy(), posture=PostureTerm(stiffness, projected=True))


class FlipRotationController(CartesianESController):
    """Quaternion rotation law with the hemisphere flip:

        m_rot = -2 k_rot sign(eta) eps - D_rot w,   V_rot = 4 k_rot (1 - |eta|)

    with (eta, eps) the unit quaternion of R R*^T (sign(eta) eps does not depend on which
    of the two quaternions is taken). Consistent with its potential wherever eta != 0 (so
    pointwise passive almost everywhere), but the torque jumps by ~4 k_rot |J_w^T n| sin(pi/2)
    across theta = pi: chattering under sampling.
    """

    def _flip_moment(self, R: np.ndarray) -> np.ndarray:
        quat = pin.Quaternion(R @ self.goal_rotation.T)
        s = 1.0 if quat.w >= 0 else -1.0
        return -2.0 * self.rot_stiffness * s * np.array([quat.x, quat.y, quat.z])

    def torque(self, q, qdot) -> np.ndarray:
        q, qdot = self._check_state(q, qdot)
        kin = self.kinematics(q, qdot)
        J = kin.J
        u = self.policy.action(kin.p - self.goal_position, kin.xdot)
        m_rot = self._flip_moment(kin.R) - self.rot_damping @ kin.w
        tau = kin.g + J[:3].T @ u + J[3:].T @ m_rot - self.joint_damping * qdot
        if self.posture is not None or self.joint_limits is not None:
            posture, limits = self._extra_terms(q, J)
            tau = tau + posture + limits
        return tau

    torque_reference = torque

    def rotational_potential(self, R) -> float:
        quat = pin.Quaternion(np.asarray(R) @ self.goal_rotation.T)
        return 4.0 * self.rot_stiffness * (1.0 - abs(quat.w))


def flip_rotation(robot, policy=None) -> CartesianESController:
    return FlipRotationController(robot, policy or reasonable_policy())


def zero_joint_damping(robot, policy=None) -> CartesianESController:
    """D_q = 0 set after construction: the self-motion of the 7-DOF arm is not damped."""
    c = CartesianESController(robot, policy or reasonable_policy())
    c.joint_damping = np.zeros(robot.nq)
    return c


class EnergyInjectingController(CartesianESController):
    """Adds +beta qdot (negative joint damping, beta > D_q): injects energy beta |qdot|^2."""

    beta = 1.5

    def torque(self, q, qdot) -> np.ndarray:
        return super().torque(q, qdot) + self.beta * np.asarray(qdot, dtype=np.float64)

    torque_reference = torque


def energy_injecting(robot, policy=None) -> CartesianESController:
    return EnergyInjectingController(robot, policy or reasonable_policy())


def moving_goal_without_tank(robot, policy=None) -> CartesianESController:
    """The goal moves towards its target in update() (speed-limited, the default) but nothing
    pays for the potential it shifts: pumping the goal at the loop's natural frequency feeds
    energy in without bound (outside the guarantee: the tank checks say not applicable)."""
    return CartesianESController(robot, policy or reasonable_policy(), max_goal_speed=0.5)


class RefilledTankController(CartesianESController):
    """A tank topped up to its capacity before every step, from nowhere: it pays for any
    goal motion, so pumping the goal feeds energy in and H (storage + tank) grows."""

    def update(self, q, qdot, dt):
        self.tank.reset(self.tank.capacity)
        return super().update(q, qdot, dt)


def tank_refilled_from_outside(robot, policy=None) -> CartesianESController:
    return RefilledTankController(robot, policy or reasonable_policy(), tank=es.EnergyTank(2.0, 1.0),
                                  max_goal_speed=0.5, feedforward=True)


class LightGravityModelController(CartesianESController):
    """Gravity compensation from a model 25 % too light (as if every link mass were
    underestimated): tau = law - error g(q). The uncompensated error g(q) is the gradient
    of a potential the storage function does not count, so the arm sags and the ledger
    gains that potential's release: a fraction of a joule in a short run, far less than
    the other broken fixtures gain (missing_gravity: several J)."""

    error = 0.25

    def torque(self, q, qdot) -> np.ndarray:
        return super().torque(q, qdot) - self.error * self.robot.gravity(np.asarray(q, dtype=np.float64))

    torque_reference = torque


def light_gravity_model(robot, policy=None) -> CartesianESController:
    return LightGravityModelController(robot, policy or reasonable_policy())


BROKEN = {
    "missing_gravity": missing_gravity,
    "projected_posture": projected_posture,
    "flip_rotation": flip_rotation,
    "zero_joint_damping": zero_joint_damping,
    "tank_refilled_from_outside": tank_refilled_from_outside,
}

#: check names that must fail for each broken fixture
FLAGGED_BY = {
    "missing_gravity": ("gravity_compensation", "pointwise_passivity"),
    "projected_posture": ("optional_terms", "pointwise_passivity"),
    "flip_rotation": ("rotation_continuity",),
    "zero_joint_damping": ("joint_damping",),
    "tank_refilled_from_outside": ("tank_ledger",),
}
