"""The compiled hinge-tree kinematics (es_impedance/envs/chain.py) that serve the peg law:
equal to Pinocchio's frame kinematics and gravity, peg rollouts equal to the Pinocchio
reference path, and a self-check that refuses a wrong kernel table."""

from __future__ import annotations

import numpy as np
import pytest

from es_impedance.envs.chain import HingeChain
from es_impedance.envs.peg import PegInHole
from es_impedance.exceptions import ESImpedanceError, InvalidInputError
from es_impedance.learn import make_policy


@pytest.fixture(scope="module")
def env():
    return PegInHole(horizon=15)


def test_chain_equals_pinocchio_kinematics_and_gravity(env):
    rng = np.random.default_rng(0)
    Q = np.clip(env.q_start + 0.4 * rng.standard_normal((20, env.nq)), env.robot.lower, env.robot.upper)
    Qd = rng.standard_normal((20, env.nq))
    env.set_kinematics("pinocchio")
    ref = env.kinematics(Q, Qd)
    env.set_kinematics("mujoco")
    fast = env.kinematics(Q, Qd)
    pairs = [(ref.x, fast.x), (ref.tip, fast.tip)] + list(zip(ref.law, fast.law))  # p, R, J, g, xdot, w
    for a, b in pairs:
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)


def test_peg_rollout_with_the_kernel_equals_the_pinocchio_reference(env):
    pi = make_policy("peg", 0)
    thetas = pi.get_params() + 0.2 * np.random.default_rng(1).standard_normal((3, pi.num_params))
    env.set_kinematics("pinocchio")
    ref = env.rollout_population(pi, thetas, record=True)
    env.set_kinematics("mujoco")
    fast = env.rollout_population(pi, thetas, record=True)
    np.testing.assert_allclose(fast.returns, ref.returns, rtol=1e-9)
    np.testing.assert_allclose(fast.trajectories.obs, ref.trajectories.obs, rtol=1e-7, atol=1e-10)


def test_chain_self_check_rejects_a_wrong_table(env, monkeypatch):
    # broken fixture: a kernel table with the first joint's axis flipped
    original = HingeChain._check

    def flip_then_check(self, model, sid):
        b = int(np.flatnonzero(self._jnt_dof == 0)[0])
        self._jnt_axis[b] = -self._jnt_axis[b]
        return original(self, model, sid)

    monkeypatch.setattr(HingeChain, "_check", flip_then_check)
    with pytest.raises(ESImpedanceError, match="disagrees with MuJoCo"):
        HingeChain(env.model, env.robot.tool_site_id)


def test_set_kinematics_validates(env):
    with pytest.raises(InvalidInputError, match="source"):
        env.set_kinematics("bullet")


def test_physical_round_hole_fits_the_peg_and_blocks_a_shifted_one():
    import mujoco

    from es_impedance.envs.peg import PHYSICAL_HOLE

    env = PegInHole(horizon=5, **PHYSICAL_HOLE)
    assert sum(env.model.geom(i).name.startswith("hole_wall_") for i in range(env.model.ngeom)) == 24
    d = mujoco.MjData(env.model)

    def contacts_at(offset):
        d.qpos[:] = env.robot.ik(env.goal_position + np.asarray(offset), env.goal_rotation)
        mujoco.mj_forward(env.model, d)
        return d.ncon, float(env.insertion_depth(d.site("peg_tip").xpos))

    ncon, depth = contacts_at([0.0, 0.0, 0.0])
    assert ncon == 0 and depth == pytest.approx(0.04, abs=1e-6)  # 1 mm clearance all round
    ncon, _ = contacts_at([0.0015 / np.sqrt(2), 0.0015 / np.sqrt(2), 0.005])  # 1.5 mm off-centre, diagonally
    assert ncon > 0  # broken fit: the round wall touches where a square hole would not
    with pytest.raises(InvalidInputError, match="hole_shape"):
        PegInHole(hole_shape="hexagon")
