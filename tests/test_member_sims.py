"""The compiled physics stepping of the peg rollouts (es_impedance/envs/member_sims.py): one nogil
call per policy step that runs the law and MuJoCo's C mj_step for every member gives the
same bits as the Python reference loop (HingeChain.torque + mujoco.mj_step per member and
physics step), in contact too; a non-finite law refuses to step; a compiled mj_step that
does not reproduce mujoco.mj_step is detected and the reference path used."""

from __future__ import annotations

import numpy as np
import pytest

from es_impedance.envs import member_sims as sims_module
from es_impedance.envs.peg import PegInHole
from es_impedance.envs.rollout import prepare_population, run_episodes
from es_impedance.envs.member_sims import MemberSims
from es_impedance.exceptions import NonFiniteOutputError
from es_impedance.learn import make_policy

pytestmark = pytest.mark.skipif(not sims_module.COMPILED, reason="libmujoco not loadable: reference path only")


def _states(env, E, seed):
    """E start postures near the start and spring gains (N/m) that pull the peg into the hole."""
    rng = np.random.default_rng(seed)
    Q = env.draw_starts(rng, E) if env.config.initial_joint_noise else np.tile(env.q_start, (E, 1))
    return Q, rng.uniform(40.0, 120.0, (E, 1))


def _run(sims, env, Q0, K, policy_steps, reference: bool):
    """policy_steps of u = -K x - 10 xdot (a spring to the goal at the bottom of the hole)."""
    Q, Qd = Q0.copy(), np.zeros_like(Q0)
    sims.reset(Q0)
    clipped, m_rots, ncon = [], [], 0
    for _ in range(policy_steps):
        kin = env.kinematics(Q, Qd)
        U = -K * kin.x - 10.0 * kin.law.xdot
        args = (Q, Qd, env.config.frame_skip, env.torque_lower, env.torque_upper)
        if reference:
            c, m = sims.step_law_reference(lambda Q, Qd: env.chain.torque(Q, Qd, U, *env.law_args), *args)
        else:
            c, m = sims.step_law(env.chain, env.law_args, U, *args)
        clipped.append(c.copy())
        m_rots.append(m.copy())
        ncon = max(ncon, max(d.ncon for d in sims.datas))
    return Q, Qd, np.array(clipped), np.array(m_rots), ncon


def test_compiled_stepping_equals_the_python_reference_bit_for_bit_in_contact():
    env = PegInHole(initial_joint_noise=0.02)
    Q0, U = _states(env, 5, seed=0)
    fast = MemberSims(env.model, 5)
    ref = MemberSims(env.model, 5)
    assert fast.compiled
    a = _run(fast, env, Q0, U, 40, reference=False)
    b = _run(ref, env, Q0, U, 40, reference=True)
    assert a[4] > 0, "the fixture must reach contact with the hole"
    for x, y in zip(a[:4], b[:4]):
        assert np.array_equal(x, y)
    assert np.array_equal([d.time for d in fast.datas], [d.time for d in ref.datas])


class _HeldTorque(MemberSims):
    """Broken fixture: computes the law once per policy step and holds it for all physics
    steps (what inner_loop="hold" does), not the law at every physics step."""

    def step_law(self, chain, law_args, U, Q, Qd, fs, lo, hi):
        tau, m_rot = chain.torque(Q, Qd, U, *law_args)
        self.step(tau, Q, Qd, fs)
        return np.any((tau < lo) | (tau > hi), axis=1), m_rot.copy()


def test_the_equality_check_rejects_a_held_torque_stepper():
    env = PegInHole()
    Q0, U = _states(env, 2, seed=1)
    a = _run(_HeldTorque(env.model, 2), env, Q0, U, 10, reference=False)
    b = _run(MemberSims(env.model, 2), env, Q0, U, 10, reference=True)
    assert not np.array_equal(a[0], b[0])


def test_peg_rollouts_equal_with_the_reference_stepping(monkeypatch):
    pi = make_policy("peg", 0)
    thetas = pi.get_params() + 0.2 * np.random.default_rng(2).standard_normal((3, pi.num_params))
    env = PegInHole(horizon=30, initial_joint_noise=0.03)
    starts = env.draw_starts(np.random.default_rng(5), 3)
    pop = prepare_population(pi, thetas, 3, "peg")
    fast = run_episodes(env, pop, starts, record=True)
    monkeypatch.setattr(sims_module, "COMPILED", False)
    ref_env = PegInHole(horizon=30, initial_joint_noise=0.03)
    ref = run_episodes(ref_env, pop, starts, record=True)
    assert not ref_env._pools[0].compiled and env._pools[0].compiled
    assert np.array_equal(fast.returns, ref.returns)
    assert np.array_equal(fast.trajectories.obs, ref.trajectories.obs)
    # the single environment's step() runs the same compiled loop
    env1 = PegInHole(horizon=30, initial_joint_noise=0.03)
    obs, _ = env1.reset(options={"qpos": starts[0]})
    total = 0.0
    for _ in range(30):
        obs, r, *_ = env1.step(pop.select(slice(0, 1)).action(obs[None, :3], obs[None, 3:])[0])
        total += r
    assert total == pytest.approx(fast.returns[0], rel=1e-10)


def test_a_non_finite_law_raises_and_steps_nothing():
    env = PegInHole()
    sims = MemberSims(env.model, 2)
    Q0 = np.tile(env.q_start, (2, 1))
    sims.reset(Q0)
    Q, Qd = Q0.copy(), np.zeros_like(Q0)
    U = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    with pytest.raises(NonFiniteOutputError, match="non-finite torque"):
        sims.step_law(env.chain, env.law_args, U, Q, Qd, 5, env.torque_lower, env.torque_upper)
    assert np.array_equal(Q, Q0) and all(d.time == 0.0 for d in sims.datas)


def test_a_compiled_step_that_disagrees_with_mujoco_falls_back_with_a_warning(monkeypatch):
    env = PegInHole()
    once = sims_module._step_one
    monkeypatch.setattr(sims_module, "_step_one", lambda m, d: (once(m, d), once(m, d)))
    with pytest.warns(RuntimeWarning, match="did not reproduce mujoco.mj_step"):
        sims = MemberSims(env.model, 1)
    assert not sims.compiled
