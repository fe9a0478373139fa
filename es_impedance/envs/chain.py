"""Compiled, batched kinematics of a tree of hinge joints, read from an MjModel.

For E joint states Q (E, nq), velocities Qd (E, nq) and one site of the model:

    p (E, 3)       site position (m, world)
    R (E, 3, 3)    site orientation (world <- site)
    J (E, 6, nq)   [J_p; J_w] at the site origin in world axes (mj_jacSite; Pinocchio's
                   LOCAL_WORLD_ALIGNED frame Jacobian)
    g (E, nq)      gravity torque g(q) = dV/dq, V = -sum_b m_b gvec . c_b (MuJoCo's
                   qfrc_bias at zero velocity; Pinocchio's computeGeneralizedGravity)
    v6 (E, 6)      J Qd (m/s, rad/s)

Forward pass over the bodies (MuJoCo orders parents first), as MuJoCo's mj_kinematics:
R_b = R_parent R(body_quat), x_b = x_parent + R_parent body_pos; a hinge of the body
rotates it about its anchor a = x_b + R_b jnt_pos by angle q - qpos0 about axis
z = R_b jnt_axis. Column j of J for a joint on the site's path: [z_j x (p - a_j); z_j].
Gravity from the subtree sums (backward pass) M_j = sum m_b, S_j = sum m_b c_b over the
bodies below joint j: g_j = -gvec . (z_j x (S_j - M_j a_j)).

One compiled call serves a whole batch (``nogil``: rollout threads run in parallel);
:meth:`HingeChain.torque` fuses it with the Cartesian law (``_law_kernels.law_rows``, the law's
one implementation) for the physics substeps of a rollout, one call per substep;
:class:`HingeChain` checks itself against MuJoCo at construction (1e-9) and refuses a
model it cannot represent (other joint types, several joints on a body), so callers can
fall back to Pinocchio.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np
from numba import njit

from ..control.law_kernel import law_rows
from ..exceptions import ESImpedanceError, NonFiniteOutputError

__all__ = ["HingeChain"]


@njit(cache=True, nogil=True)
def chain_kinematics(Q, Qd, parent, body_pos, body_rot, jnt_dof, jnt_pos, jnt_axis, qpos0, mass, ipos,
                     site_body, site_pos, site_rot, on_path, gvec, gravity, p_out, R_out, J_out, g_out, v6_out):
    E, nq = Q.shape
    nb = parent.shape[0]
    xpos = np.zeros((nb, 3))
    xmat = np.zeros((nb, 3, 3))
    anchor = np.zeros((nb, 3))
    axis = np.zeros((nb, 3))
    Msub = np.zeros(nb)
    Ssub = np.zeros((nb, 3))
    rot = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for e in range(E):
        for i in range(3):
            for k in range(3):
                xmat[0, i, k] = 1.0 if i == k else 0.0
            xpos[0, i] = 0.0
        for b in range(1, nb):
            pa = parent[b]
            for i in range(3):
                s = xpos[pa, i]
                for k in range(3):
                    s += xmat[pa, i, k] * body_pos[b, k]
                xpos[b, i] = s
                for k in range(3):
                    t = 0.0
                    for m in range(3):
                        t += xmat[pa, i, m] * body_rot[b, m, k]
                    xmat[b, i, k] = t
            j = jnt_dof[b]
            if j >= 0:
                for i in range(3):
                    s = xpos[b, i]
                    z = 0.0
                    for k in range(3):
                        s += xmat[b, i, k] * jnt_pos[b, k]
                        z += xmat[b, i, k] * jnt_axis[b, k]
                    anchor[b, i] = s
                    axis[b, i] = z
                # R_b <- R_b R(axis_local, angle); x_b <- a - R_b jnt_pos
                ang = Q[e, j] - qpos0[b]
                c, sn = np.cos(ang), np.sin(ang)
                ux, uy, uz = jnt_axis[b, 0], jnt_axis[b, 1], jnt_axis[b, 2]
                C = 1.0 - c
                rot[0, 0] = c + ux * ux * C
                rot[0, 1] = ux * uy * C - uz * sn
                rot[0, 2] = ux * uz * C + uy * sn
                rot[1, 0] = uy * ux * C + uz * sn
                rot[1, 1] = c + uy * uy * C
                rot[1, 2] = uy * uz * C - ux * sn
                rot[2, 0] = uz * ux * C - uy * sn
                rot[2, 1] = uz * uy * C + ux * sn
                rot[2, 2] = c + uz * uz * C
                for i in range(3):
                    for k in range(3):
                        t = 0.0
                        for m in range(3):
                            t += xmat[b, i, m] * rot[m, k]
                        tmp[i, k] = t
                for i in range(3):
                    s = anchor[b, i]
                    for k in range(3):
                        xmat[b, i, k] = tmp[i, k]
                        s -= tmp[i, k] * jnt_pos[b, k]
                    xpos[b, i] = s
        # site pose
        sb = site_body
        for i in range(3):
            s = xpos[sb, i]
            for k in range(3):
                s += xmat[sb, i, k] * site_pos[k]
                t = 0.0
                for m in range(3):
                    t += xmat[sb, i, m] * site_rot[m, k]
                R_out[e, i, k] = t
            p_out[e, i] = s
        # Jacobian and J qdot
        for i in range(6):
            v6_out[e, i] = 0.0
        for c_ in range(nq):
            for i in range(6):
                J_out[e, i, c_] = 0.0
        for b in range(1, nb):
            j = jnt_dof[b]
            if j >= 0 and on_path[b]:
                dx = p_out[e, 0] - anchor[b, 0]
                dy = p_out[e, 1] - anchor[b, 1]
                dz = p_out[e, 2] - anchor[b, 2]
                zx, zy, zz = axis[b, 0], axis[b, 1], axis[b, 2]
                J_out[e, 0, j] = zy * dz - zz * dy
                J_out[e, 1, j] = zz * dx - zx * dz
                J_out[e, 2, j] = zx * dy - zy * dx
                J_out[e, 3, j] = zx
                J_out[e, 4, j] = zy
                J_out[e, 5, j] = zz
                for i in range(6):
                    v6_out[e, i] += J_out[e, i, j] * Qd[e, j]
        # gravity from subtree sums
        for c_ in range(nq):
            g_out[e, c_] = 0.0
        if gravity:
            for b in range(nb):
                m_ = mass[b]
                Msub[b] = m_
                for i in range(3):
                    s = xpos[b, i]
                    for k in range(3):
                        s += xmat[b, i, k] * ipos[b, k]
                    Ssub[b, i] = m_ * s
            for b in range(nb - 1, 0, -1):
                pa = parent[b]
                Msub[pa] += Msub[b]
                for i in range(3):
                    Ssub[pa, i] += Ssub[b, i]
                j = jnt_dof[b]
                if j >= 0:
                    rx = Ssub[b, 0] - Msub[b] * anchor[b, 0]
                    ry = Ssub[b, 1] - Msub[b] * anchor[b, 1]
                    rz = Ssub[b, 2] - Msub[b] * anchor[b, 2]
                    zx, zy, zz = axis[b, 0], axis[b, 1], axis[b, 2]
                    cx = zy * rz - zz * ry
                    cy = zz * rx - zx * rz
                    cz = zx * ry - zy * rx
                    g_out[e, j] = -(gvec[0] * cx + gvec[1] * cy + gvec[2] * cz)


@njit(cache=True, nogil=True)
def chain_law(Q, Qd, U, parent, body_pos, body_rot, jnt_dof, jnt_pos, jnt_axis, qpos0, mass, ipos, site_body,
              site_pos, site_rot, on_path, gvec, gravity, goal_R, Drot, krot, Dq, W_ref, p, R, J, g, v6, tau, m_rot):
    """chain_kinematics, then the law tau (E, nq), m_rot (E, 3) with forces U (E, 3) and goal
    angular velocities W_ref (E, 3)."""
    chain_kinematics(Q, Qd, parent, body_pos, body_rot, jnt_dof, jnt_pos, jnt_axis, qpos0, mass, ipos, site_body,
                     site_pos, site_rot, on_path, gvec, gravity, p, R, J, g, v6)
    return law_rows(J, R, g, Qd, U, goal_R, Drot, krot, Dq, W_ref, tau, m_rot)


def _quat_mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=np.float64))
    return out.reshape(3, 3)


class HingeChain:
    """Batched kinematics and gravity of ``site`` on an MjModel whose joints are all
    hinges, at most one per body (see the module docstring).

    Args:
        model: the MjModel. site: site name or id. gravity: include g(q) (False: zeros).
    Raises:
        ESImpedanceError: the model has another joint type, a body with several joints,
            or the kernel disagrees with MuJoCo (more than 1e-9) at two test postures.
    """

    def __init__(self, model: mujoco.MjModel, site, gravity: bool = True) -> None:
        sid = int(model.site(site).id)
        if model.nq != model.nv or np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise ESImpedanceError("HingeChain: expected hinge joints only")
        nb = model.nbody
        jnt_dof = np.full(nb, -1, dtype=np.int64)
        for j in range(model.njnt):
            b = int(model.jnt_bodyid[j])
            if jnt_dof[b] >= 0:
                raise ESImpedanceError(f"HingeChain: body {model.body(b).name!r} has several joints")
            jnt_dof[b] = int(model.jnt_dofadr[j])
        self.nq = model.nq
        self._parent = np.asarray(model.body_parentid, dtype=np.int64)
        self._body_pos = np.ascontiguousarray(model.body_pos, dtype=np.float64)
        self._body_rot = np.stack([_quat_mat(q) for q in model.body_quat])
        self._jnt_dof = jnt_dof
        self._jnt_pos = np.zeros((nb, 3))
        self._jnt_axis = np.zeros((nb, 3))
        self._qpos0 = np.zeros(nb)
        for j in range(model.njnt):
            b = int(model.jnt_bodyid[j])
            self._jnt_pos[b] = model.jnt_pos[j]
            self._jnt_axis[b] = model.jnt_axis[j]
            self._qpos0[b] = model.qpos0[model.jnt_qposadr[j]]
        self._mass = np.ascontiguousarray(model.body_mass, dtype=np.float64)
        self._ipos = np.ascontiguousarray(model.body_ipos, dtype=np.float64)
        self._site_body = int(model.site_bodyid[sid])
        self._site_pos = np.ascontiguousarray(model.site_pos[sid], dtype=np.float64)
        self._site_rot = _quat_mat(model.site_quat[sid])
        on_path = np.zeros(nb, dtype=np.bool_)
        b = self._site_body
        while b > 0:
            on_path[b] = True
            b = int(self._parent[b])
        self._on_path = on_path
        self._gvec = np.ascontiguousarray(model.opt.gravity, dtype=np.float64)
        self.gravity = bool(gravity)
        self._scratch: dict = {}  # (thread, E) -> output buffers of torque()
        self._check(model, sid)

    def __call__(self, Q, Qd):
        """(p, R, J, g, v6) for Q, Qd (E, nq) float64 (not validated: the caller's states)."""
        E = Q.shape[0]
        p, R = np.empty((E, 3)), np.empty((E, 3, 3))
        J, g, v6 = np.empty((E, 6, self.nq)), np.empty((E, self.nq)), np.empty((E, 6))
        chain_kinematics(np.ascontiguousarray(Q), np.ascontiguousarray(Qd), *self.model_arrays, p, R, J, g, v6)
        return p, R, J, g, v6

    @property
    def model_arrays(self) -> tuple:
        """The chain's model arrays in the order :func:`chain_kinematics` and :func:`chain_law`
        take them (after the states), ending with the gravity flag."""
        return (self._parent, self._body_pos, self._body_rot, self._jnt_dof, self._jnt_pos, self._jnt_axis,
                self._qpos0, self._mass, self._ipos, self._site_body, self._site_pos, self._site_rot, self._on_path,
                self._gvec, self.gravity)

    def torque(self, Q, Qd, U, goal_R, Drot, krot: float, Dq):
        """(tau (E, nq), m_rot (E, 3)) of the Cartesian law (``es_impedance.control.law.law_torque``)
        at Q, Qd (E, nq) with translational forces U (E, 3), kinematics from this chain, in one
        compiled call. goal_R, Drot (3, 3), Dq (nq,) float64 C-contiguous. The returned
        arrays are this thread's scratch: valid until its next call with the same E."""
        E, nq = Q.shape
        key = (threading.get_ident(), E)
        buf = self._scratch.get(key)
        if buf is None:
            buf = self._scratch[key] = (np.zeros((E, 3)), np.empty((E, 3)), np.empty((E, 3, 3)), np.empty((E, 6, nq)),
                                        np.empty((E, nq)), np.empty((E, 6)), np.empty((E, nq)), np.empty((E, 3)))
        code = chain_law(np.ascontiguousarray(Q), np.ascontiguousarray(Qd), np.ascontiguousarray(U), *self.model_arrays,
                         goal_R, Drot, float(krot), Dq, *buf)  # buf[0]: W_ref = 0 (a fixed goal)
        tau, m_rot = buf[6], buf[7]
        if code:
            raise NonFiniteOutputError("torque: the law produced a non-finite torque; refusing to return it")
        return tau, m_rot

    def _check(self, model, sid: int) -> None:
        data = mujoco.MjData(model)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
        q_mid = 0.5 * (lo + hi) + 0.2 * (hi - lo) * np.cos(np.arange(model.nq))
        for q in (np.zeros(model.nq) + model.qpos0, q_mid):
            data.qpos[:] = q
            data.qvel[:] = 0.0
            mujoco.mj_forward(model, data)
            mujoco.mj_jacSite(model, data, jp, jr, sid)
            p, R, J, g, _ = self(q[None], np.zeros((1, model.nq)))
            g_ref = data.qfrc_bias if self.gravity else np.zeros(model.nv)
            err = max(np.abs(p[0] - data.site_xpos[sid]).max(), np.abs(R[0].ravel() - data.site_xmat[sid]).max(),
                      np.abs(J[0] - np.vstack([jp, jr])).max(), np.abs(g[0] - g_ref).max())
            if not err <= 1e-9:
                raise ESImpedanceError(f"HingeChain: the kernel disagrees with MuJoCo by {err:.3g} at q = {q.tolist()}")
