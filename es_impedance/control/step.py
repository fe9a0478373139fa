"""The law step over a (ControllerModel, ControllerState): the torque at the state's goal
and stiffness scale, compiled or by its numpy twin, and its terms.

    tau = sat( g + J_p^T u + J_w^T m_rot - D_q qdot  [+ (tau_posture + tau_limits)] )
    u = -k grad V_d(x) - D(xdot - xdot*) (xdot - xdot*),   x = p - p*
    m_rot = -k k_rot a(R R*^T) - D_rot (w - w*)

(k the stiffness scale, [xdot*; w*] the feed-forward; :mod:`es_impedance.control.law`).

* :func:`torque` (pure): tau at (q, qdot), validated; the state is not changed.
* :func:`terms_at` (pure): every term of the law (:class:`~es_impedance.control.terms.ControlTerms`),
  by the numpy twin.
* :func:`law_step`: the compiled step (:func:`es_impedance.control.law_kernel.cartesian_step`)
  for q, qdot already float64 arrays (nq,); :func:`law_step_reference` its numpy twin
  (the policy's numpy action, :func:`~es_impedance.control.law.law_torque_reference`),
  also the path of policies the kernel does not serve. Both write the energy bookkeeping
  of the state into ``aux``: [V_d(x) (J), P_diss (W), P_ff (W), |R - R*|^2 / 4].
* :func:`assemble_torque`: the one torque assembly (law + optional joint terms, then the
  torque limits) of every path.

The moving goal (``update``) is :mod:`es_impedance.control.goal_motion`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import law_kernel
from .goal_step_kernel import M_KS
from .law import law_torque_reference, rotation_potential, tool_kinematics
from .model import LWA, ControllerModel, Workspace, check_state
from .state import ControllerState
from .terms import ControlTerms, joint_term_torques
from ..exceptions import NonFiniteOutputError

__all__ = ["torque", "terms_at", "law_step", "law_step_reference", "finish_torque", "assemble_torque", "law_terms",
           "kernel_inputs", "numpy_action"]


def kernel_inputs(policy) -> tuple:
    """(theta, ints, floats, offset, psi0) that the compiled kernels read for a built-in
    ESPolicy (its parameter vector, tables and centring; raises NotCenteredError when its
    minimum is not located for the current parameters)."""
    c = policy.require_centred()
    return (*policy.kernel_tables, c.offset, c.value)


def numpy_action(policy, x, v) -> np.ndarray:
    """u = -grad V_d(x) - D(v) v by the policy's numpy code (``action_reference`` where the
    policy has one, else its ``action``)."""
    f = getattr(policy, "action_reference", None) or policy.action
    return np.asarray(f(x, v), dtype=np.float64)


def assemble_torque(model: ControllerModel, q, J, law, parts: dict | None = None) -> np.ndarray:
    """The joint torque from the law's torque ``law`` (nq,) at q (J the tool Jacobian, for a
    projected posture term): law + (tau_posture + tau_limits) with the optional terms
    configured, then clipped to the torque limits. ``parts`` (a dict) receives
    "posture", "limits" (zeros when not configured) and "unsaturated"."""
    raw = law
    if model.posture is not None or model.joint_limits is not None:
        posture, limits = joint_term_torques(model.posture, model.joint_limits, model.robot, q, J)
        raw = law + (posture + limits)
    elif parts is not None:
        posture, limits = np.zeros(model.nq), np.zeros(model.nq)
    tau = raw if model.torque_limits is None else np.clip(raw, *model.torque_limits)
    if parts is not None:
        parts.update(posture=posture, limits=limits, unsaturated=raw)
    return tau


def finish_torque(model: ControllerModel, code: int, q, J, tau) -> np.ndarray:
    """A compiled law's torque: refused when the kernel reported a non-finite result
    (``code`` != 0), else :func:`assemble_torque`."""
    if code:
        raise NonFiniteOutputError(
            "torque: the controller produced a non-finite torque (overflow in the policy "
            "or the state); refusing to return it"
        )
    return assemble_torque(model, q, J, tau)


def law_step(model: ControllerModel, state: ControllerState, ws: Workspace, q, qdot, v_ref=None,
             aux=None) -> np.ndarray:
    """tau (nq,) at q, qdot (float64 arrays (nq,), not validated here: a non-finite state
    still raises, in the kernel) with the state's goal and stiffness scale and the
    feed-forward v_ref = [xdot*; w*] (6,) (None: none); the bookkeeping goes into ``aux``
    (4,) (None: the workspace's). Compiled for built-in policies, else
    :func:`law_step_reference`."""
    v = ws.no_ff if v_ref is None else v_ref
    a = ws.aux if aux is None else aux
    if not model.uses_kernel:
        return law_step_reference(model, state, ws, q, qdot, v, a)
    pm, data, fid = ws.pin_model, ws.data, model.tool_frame_id
    J = pin.computeFrameJacobian(pm, data, q, fid, LWA).reshape(6, model.nq)  # a view; (6,) for one joint
    oMf = pin.updateFramePlacement(pm, data, fid)
    g = pin.computeGeneralizedGravity(pm, data, q) if model.gravity_compensation else ws.zeros
    tau = np.empty(model.nq)
    theta, ints, floats, off, psi0 = kernel_inputs(model.policy)
    code = model.policy.compiled(law_kernel.cartesian_step)(
        theta, ints, floats, off, psi0, J, oMf.translation, oMf.rotation, qdot, g, state.goal_position,
        state.goal_rotation, model.rot_damping, model.rot_stiffness, model.joint_damping, float(state.motion[M_KS]),
        v, tau, a,
    )
    return finish_torque(model, code, q, J, tau)


def law_step_reference(model: ControllerModel, state: ControllerState, ws: Workspace, q, qdot, v_ref,
                       aux) -> np.ndarray:
    """numpy twin of :func:`law_step` (v_ref (6,) and aux (4,) given): the policy's numpy
    action, potential gradient and damping, :func:`~es_impedance.control.law.law_torque_reference`
    and :func:`assemble_torque`."""
    kin = tool_kinematics(ws.pin_model, ws.data, model.tool_frame_id, q, qdot, model.gravity_compensation)
    pol = model.policy
    x = kin.p - state.goal_position
    ev, ew = kin.xdot - v_ref[:3], kin.w - v_ref[3:]
    Dv = np.asarray(pol.damping(ev), dtype=np.float64) @ ev  # for the bookkeeping
    u = numpy_action(pol, x, ev)
    ks = float(state.motion[M_KS])
    if ks != 1.0:
        u = u - (ks - 1.0) * np.asarray(pol.potential_grad(x), dtype=np.float64)
    law, _ = law_torque_reference(kin, qdot, u, state.goal_rotation, ks * model.rot_stiffness, model.rot_damping,
                                  model.joint_damping, w_ref=v_ref[3:])
    tau = assemble_torque(model, q, kin.J, law)
    Dw = model.rot_damping @ ew
    aux[:] = (float(pol.potential(x)),
              float(ev @ Dv + ew @ Dw + np.sum(model.joint_damping * qdot * qdot)),
              -float(v_ref[:3] @ Dv + v_ref[3:] @ Dw), float(rotation_potential(kin.R, state.goal_rotation)))
    return tau


def law_terms(model: ControllerModel, state: ControllerState, ws: Workspace, q, qdot) -> ControlTerms:
    """Every term of the law at q, qdot (float64 (nq,)), by the numpy twin (no
    feed-forward): the record :class:`~es_impedance.control.terms.ControlTerms`."""
    kin = tool_kinematics(ws.pin_model, ws.data, model.tool_frame_id, q, qdot, model.gravity_compensation)
    pol = model.policy
    x = kin.p - state.goal_position
    u = numpy_action(pol, x, kin.xdot)
    ks = float(state.motion[M_KS])
    if ks != 1.0:
        u = u - (ks - 1.0) * np.asarray(pol.potential_grad(x), dtype=np.float64)
    law, m_rot = law_torque_reference(kin, qdot, u, state.goal_rotation, ks * model.rot_stiffness,
                                      model.rot_damping, model.joint_damping)
    J = kin.J
    parts: dict = {}
    tau = assemble_torque(model, q, J, law, parts)
    raw = parts["unsaturated"]
    sat = np.zeros(model.nq, dtype=bool) if model.torque_limits is None else (tau != raw)
    return ControlTerms(tau, raw, np.array(kin.g), J[:3].T @ u, J[3:].T @ m_rot, -model.joint_damping * qdot,
                        parts["posture"], parts["limits"], x, kin.xdot, kin.w, u, m_rot, sat)


# ---------------------------------------------------------------------- pure functions
def torque(model: ControllerModel, state: ControllerState, q, qdot, workspace: Workspace | None = None) -> np.ndarray:
    """Joint torque tau (nq,) in N m at joint positions q (rad) and velocities qdot (rad/s)
    with the state's goal and stiffness scale (validated; the state is not changed).
    ``workspace``: where to compute (default: this thread's, :meth:`ControllerModel.workspace`)."""
    q, qdot = check_state(model, q, qdot)
    ws = model.workspace() if workspace is None else workspace
    return law_step(model, state, ws, q, qdot, None, ws.aux)


def terms_at(model: ControllerModel, state: ControllerState, q, qdot, workspace: Workspace | None = None) -> ControlTerms:
    """Every term of the law at (q, qdot) (validated), for analysis and verification."""
    q, qdot = check_state(model, q, qdot)
    return law_terms(model, state, model.workspace() if workspace is None else workspace, q, qdot)
