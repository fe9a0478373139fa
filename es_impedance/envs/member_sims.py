"""E simulations of one MuJoCo model in lockstep, stepped with the Cartesian law in one
compiled call per policy step: the physics half of a batched closed-loop rollout.

    sims = MemberSims(model, E)
    sims.reset(Q0)                                    # mj_resetData, qpos = Q0[e], mj_forward
    sims.step(tau, Q, Qd, nstep)                      # ctrl = tau[e]; nstep x mj_step (torque held)
    clipped, m_rot0 = sims.step_law(chain, law, U, Q, Qd, fs, lo, hi)
    sims.check_warnings("rollout")                    # SimulationUnstableError if MuJoCo warned

``step_law`` runs ``fs`` physics steps of every simulation with the law re-evaluated at
each one from the simulation's own state (translational force U[e] held, kinematics from
the compiled :class:`~es_impedance.envs.chain.HingeChain`):

    for k in 0..fs-1:  tau_e = law(q_e, qdot_e, U_e);  ctrl_e = tau_e;  mj_step(m, d_e)

In :data:`COMPILED` mode the whole loop is ONE ``nogil`` numba call that calls MuJoCo's C
``mj_step`` on each MjData directly (``MjModel._address`` / ``MjData._address``, the
bindings' own pointers; the symbol from the ``libmujoco`` the bindings load): no Python
per physics step or per member, and rollout threads run truly in parallel. Otherwise
(``libmujoco`` not found, or ``ES_IMPEDANCE_COMPILED_STEPPING=0``) the same loop runs in
Python with ``mujoco.mj_step`` (:meth:`MemberSims.step_law_reference`, also the reference
the tests compare the compiled path with: identical bits). At first use the compiled
``mj_step`` is checked against ``mujoco.mj_step`` on the caller's model (bit-identical
states; :class:`MemberSims` does it at construction), else the reference path is used and
a warning says so.
"""

from __future__ import annotations

import glob
import os
import warnings

import mujoco
import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

from .chain import chain_law
from ..exceptions import NonFiniteOutputError
from .stability import check_warnings

__all__ = ["COMPILED", "MemberSims"]


def _load_libmujoco() -> bool:
    if os.environ.get("ES_IMPEDANCE_COMPILED_STEPPING", "1") == "0":
        return False
    try:
        import llvmlite.binding as llvm

        libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
        if not libs:
            return False
        llvm.load_library_permanently(libs[0])
        return True
    except Exception:  # noqa: BLE001 - any failure means: use the Python reference path
        return False


#: True when the compiled stepping path is available in this process (see the module docstring).
COMPILED = _load_libmujoco()


@intrinsic
def _mj_step(typingctx, model_address, data_address):
    """mj_step(mjModel*, mjData*) on two addresses (int64), compiled as a C call."""
    from llvmlite import ir

    sig = types.void(types.int64, types.int64)

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fn = builder.module.globals.get("mj_step")
        if fn is None:
            fn = ir.Function(builder.module, ir.FunctionType(ir.VoidType(), [ptr, ptr]), "mj_step")
        builder.call(fn, [builder.inttoptr(args[0], ptr), builder.inttoptr(args[1], ptr)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _doubles(typingctx, address):
    """The address (int64) of a C double array as a pointer numba's carray accepts."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@njit(cache=True, nogil=True)
def step_law_members(model, datas, qpos, qvel, ctrl, Q, Qd, U, fs, lo, hi, clipped, m_rot0,
                     parent, body_pos, body_rot, jnt_dof, jnt_pos, jnt_axis, qpos0, mass, ipos, site_body,
                     site_pos, site_rot, on_path, gvec, gravity, goal_R, Drot, krot, Dq, W_ref,
                     p, R, J, g, v6, tau, m_rot):
    """fs physics steps of E simulations with the law at every step (module docstring).
    model: mjModel address; datas, qpos, qvel, ctrl (E,) int64: each simulation's mjData
    address and its qpos, qvel, ctrl buffers. Q, Qd (E, nq) in/out. clipped (E,) |= any
    torque outside [lo, hi]; m_rot0 (E, 3): the rotational moment at the first step.
    Returns 0, or the law's non-zero code (non-finite torque; nothing was stepped then)."""
    E, nq = Q.shape
    for k in range(fs):
        code = chain_law(Q, Qd, U, parent, body_pos, body_rot, jnt_dof, jnt_pos, jnt_axis, qpos0, mass, ipos,
                         site_body, site_pos, site_rot, on_path, gvec, gravity, goal_R, Drot, krot, Dq, W_ref,
                         p, R, J, g, v6, tau, m_rot)
        if code != 0:
            return code
        if k == 0:
            m_rot0[:, :] = m_rot
        for e in range(E):
            c = carray(_doubles(ctrl[e]), (nq,))
            for j in range(nq):
                t = tau[e, j]
                if t < lo[j] or t > hi[j]:
                    clipped[e] = True
                c[j] = t
            _mj_step(model, datas[e])
            qp = carray(_doubles(qpos[e]), (nq,))
            qv = carray(_doubles(qvel[e]), (nq,))
            for j in range(nq):
                Q[e, j] = qp[j]
                Qd[e, j] = qv[j]
    return 0


class MemberSims:
    """E MjData of ``model`` in lockstep (one per episode; never shared between threads)."""

    def __init__(self, model: mujoco.MjModel, size: int, datas=None, *, _verified: bool | None = None) -> None:
        self.model = model
        self.datas = list(datas) if datas is not None else [mujoco.MjData(model) for _ in range(size)]
        self._ctrl = [d.ctrl for d in self.datas]
        self._qpos = [d.qpos for d in self.datas]
        self._qvel = [d.qvel for d in self.datas]
        self._scratch = None
        if _verified is None:
            _verified = COMPILED and hasattr(model, "_address") and _compiled_step_matches(model)
        self._compiled = _verified
        if self._compiled:
            self._addresses = (
                np.array([d._address for d in self.datas], dtype=np.int64),
                *(np.array([a.ctypes.data for a in arrs], dtype=np.int64) for arrs in (self._qpos, self._qvel, self._ctrl)),
            )

    @property
    def size(self) -> int:
        return len(self.datas)

    def head(self, n: int) -> "MemberSims":
        """The first n simulations (the same MjData; the compiled step is not checked again)."""
        return MemberSims(self.model, n, self.datas[:n], _verified=self._compiled)

    @property
    def compiled(self) -> bool:
        """Whether :meth:`step_law` runs the compiled loop on this model."""
        return self._compiled

    def reset(self, Q: np.ndarray) -> None:
        for d, q in zip(self.datas, Q):
            mujoco.mj_resetData(self.model, d)
            d.qpos[:] = q
            mujoco.mj_forward(self.model, d)

    def step(self, tau: np.ndarray, Q: np.ndarray, Qd: np.ndarray, nstep: int = 1) -> None:
        """ctrl = tau[e], then nstep physics steps each; the new state into Q, Qd."""
        m, step = self.model, mujoco.mj_step
        for e, d in enumerate(self.datas):
            self._ctrl[e][:] = tau[e]
            step(m, d, nstep)
            Q[e] = self._qpos[e]
            Qd[e] = self._qvel[e]

    def step_law(self, chain, law_args, U, Q, Qd, fs: int, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """fs physics steps with the law at each (module docstring). chain: HingeChain of
        the model; law_args: (goal_R, Drot, k_rot, D_q) as ``HingeChain.torque`` takes them.
        Returns (clipped (E,) bool, m_rot (E, 3) at the first step)."""
        if not self.compiled:
            return self.step_law_reference(lambda Q, Qd: chain.torque(Q, Qd, U, *law_args), Q, Qd, fs, lo, hi)
        E, nq = Q.shape
        if self._scratch is None or self._scratch[0].shape[0] != E:
            self._scratch = (np.zeros((E, 3)), np.empty((E, 3)), np.empty((E, 3, 3)), np.empty((E, 6, nq)),
                             np.empty((E, nq)), np.empty((E, 6)), np.empty((E, nq)), np.empty((E, 3)))
        clipped, m_rot0 = np.zeros(E, dtype=np.bool_), np.empty((E, 3))
        Qc, Qdc = np.ascontiguousarray(Q), np.ascontiguousarray(Qd)
        goal_R, Drot, krot, Dq = law_args
        datas, qpos, qvel, ctrl = self._addresses
        code = step_law_members(self.model._address, datas, qpos, qvel, ctrl, Qc, Qdc, np.ascontiguousarray(U), fs,
                                lo, hi, clipped, m_rot0, *chain.model_arrays, goal_R, Drot, float(krot), Dq, *self._scratch)
        if code:
            raise NonFiniteOutputError("torque: the law produced a non-finite torque; refusing to return it")
        if Qc is not Q:
            Q[:] = Qc
        if Qdc is not Qd:
            Qd[:] = Qdc
        return clipped, m_rot0

    def step_law_reference(self, torque, Q, Qd, fs: int, lo, hi, first=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step_law` in Python, for any law: ``torque(Q, Qd) -> (tau (E, nq), m_rot
        (E, 3))`` evaluated at every physics step (``first``: its value at the current state,
        when the caller has it), then E ``mujoco.mj_step`` calls (the reference; with
        ``HingeChain.torque`` the results equal the compiled loop's bit for bit)."""
        clipped = np.zeros(Q.shape[0], dtype=np.bool_)
        m_rot0 = None
        for k in range(fs):
            tau, m_rot = first if (k == 0 and first is not None) else torque(Q, Qd)
            if m_rot0 is None:
                m_rot0 = m_rot.copy()
            clipped |= np.any((tau < lo) | (tau > hi), axis=1)
            self.step(tau, Q, Qd)
        return clipped, m_rot0

    def check_warnings(self, where: str) -> None:
        for e, d in enumerate(self.datas):
            check_warnings(d, f"{where} member {e}" if self.size > 1 else where)


def _compiled_step_matches(model: mujoco.MjModel) -> bool:
    """Whether the compiled mj_step reproduces ``mujoco.mj_step`` on ``model``: 3 steps
    from a moving state, every state bit equal (about a millisecond)."""
    try:
        a, b = mujoco.MjData(model), mujoco.MjData(model)
        for d in (a, b):
            d.qvel[:] = 0.1
            mujoco.mj_forward(model, d)
        for _ in range(3):
            mujoco.mj_step(model, a)
            _step_one(model._address, b._address)
        ok = bool(np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel) and a.time == b.time)
    except Exception:  # noqa: BLE001 - the reference path is always correct
        ok = False
    if not ok:
        warnings.warn("es_impedance: the compiled MuJoCo stepping did not reproduce mujoco.mj_step on this model; "
                      "using the Python reference path (slower, same results)", RuntimeWarning, stacklevel=3)
    return ok


@njit(cache=True)
def _step_one(model, data):
    _mj_step(model, data)
