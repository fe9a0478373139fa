"""Speed of one Cartesian ES controller step on each arm given, in one run:

    python benchmarks/bench_controller.py [--robot yumi_right panda ...] [--repeats N]

(``--robot`` takes built-in names, URDF / MJCF paths or RobotSpec .json files; default
yumi_right and panda.) Per robot:

* fast path: CartesianESController.torque (Pinocchio Jacobian/placement/gravity + one
  compiled kernel for the ES policy, rotation, damping and J^T products);
* numpy reference: CartesianESController.torque_reference;
* torch autograd: the same law with u = -dV_d/dx from torch autograd and torch algebra
  (Pinocchio for kinematics, as the fast path).
* update with an energy tank (issue 12; one compiled call per step, _goal_step.update_step):
  with a constant goal; with a MOVING goal (update alone, the target far away so the goal
  advances every call: translating, then translating and rotating); and streaming (set_goal
  on a 5 cm circle + update per call, as a 1 kHz teleoperation/trajectory stream). Target
  (issue 12): each <= 1.3x torque and <= 30 us median; torque and these four are timed
  interleaved (one call of each per round) so that their ratios hold on a shared machine.
Then a 10 s closed-loop MuJoCo simulation at 1 kHz (gravity on, controller every physics
step) and its real-time factor. Targets (issue 3): median <= 30 us, p99 <= 100 us, >= 15x
torch, 30x headroom at 1 kHz. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import mujoco
import numpy as np
import pinocchio as pin
import torch

sys.path.insert(0, os.path.dirname(__file__))
from _timing import time_call, us  # noqa: E402

import es_impedance as es  # noqa: E402
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.robots import load_robot  # noqa: E402
from es_impedance.policy.torch_reference import TorchESPolicy  # noqa: E402


def torch_law(ctrl: CartesianESController, tp: TorchESPolicy):
    model, data, fid = ctrl.robot.pin_model, ctrl.robot.pin_model.createData(), ctrl.robot.tool_frame_id
    goal_p = torch.tensor(ctrl.goal_position)
    goal_R = torch.tensor(ctrl.goal_rotation)
    Drot = torch.tensor(ctrl.rot_damping)
    Dq = torch.tensor(ctrl.joint_damping)
    k = ctrl.rot_stiffness

    def tau(q, qd):
        J = torch.from_numpy(pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED).copy())
        oMf = pin.updateFramePlacement(model, data, fid)
        g = torch.from_numpy(pin.computeGeneralizedGravity(model, data, q).copy())
        qdt = torch.from_numpy(qd)
        v6 = J @ qdt
        x = (torch.from_numpy(oMf.translation.copy()) - goal_p).requires_grad_(True)
        u = tp.action(x, v6[:3])
        Re = torch.from_numpy(oMf.rotation.copy()) @ goal_R.T
        a = 0.5 * torch.stack([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
        m = -k * a - Drot @ v6[3:]
        return (g + J[:3].T @ u + J[3:].T @ m - Dq * qdt).detach().numpy()

    return tau


def time_interleaved(fns: dict, repeats: int, warmup: int = 50) -> dict:
    """time_call for several functions at once: each round calls every function once, so
    a load change on a shared machine affects all of them alike (their ratios hold)."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    samples = {name: np.empty(repeats) for name in fns}
    clock = time.perf_counter
    items = list(fns.items())
    for i in range(repeats):
        for name, fn in items:
            t0 = clock()
            fn()
            samples[name][i] = clock() - t0
    return {name: {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "mean": float(x.mean())}
            for name, x in samples.items()}


def closed_loop_rtf(ctrl: CartesianESController, seconds: float = 10.0) -> tuple[float, float]:
    """Wall time and real-time factor of a 1 kHz closed loop (one torque per physics step)."""
    arm = ctrl.robot
    m = arm.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.clip(arm.q_home + 0.1, arm.lower, arm.upper)
    mujoco.mj_forward(m, d)
    steps = int(round(seconds / m.opt.timestep))
    t0 = time.perf_counter()
    for _ in range(steps):
        d.ctrl[:] = ctrl.torque(d.qpos, d.qvel)
        mujoco.mj_step(m, d)
    wall = time.perf_counter() - t0
    return wall, seconds / wall


def bench_robot(name: str, repeats: int) -> dict:
    arm = load_robot(name)
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    ctrl = CartesianESController(arm, pi)
    tp = TorchESPolicy(pi)
    law_t = torch_law(ctrl, tp)
    rng = np.random.default_rng(0)
    q = np.clip(arm.q_home + rng.normal(scale=0.05, size=arm.nq), arm.lower, arm.upper)
    qd = rng.normal(scale=0.2, size=arm.nq)
    assert np.allclose(ctrl.torque(q, qd), law_t(q, qd), atol=1e-10)
    assert np.allclose(ctrl.torque(q, qd), ctrl.torque_reference(q, qd), atol=1e-12)

    # torque and the update() variants, timed INTERLEAVED (one call of each per round), so
    # that load changes on a shared machine hit all of them alike and the ratios hold
    tanked = CartesianESController(arm, pi, tank=es.EnergyTank(5.0, 2.5), feedforward=True)
    assert np.array_equal(tanked.update(q, qd, 1e-3), ctrl.torque(q, qd))
    # moving goal, update alone: a target 0.3 m (and 1 rad) away at 0.02 m/s (0.05 rad/s), so
    # the goal advances on every call of the run and never arrives; a tank that never runs dry
    p0, R0 = tanked.goal_position.copy(), tanked.goal_rotation.copy()
    movers = {}
    for kind, rot in (("translating", None), ("rotating", pin.exp3(np.array([0.0, 0.0, 1.0])) @ R0)):
        c = CartesianESController(arm, pi, tank=es.EnergyTank(1e3, 1e3), feedforward=True, max_goal_speed=0.02,
                                  max_goal_angular_speed=0.05)
        c.set_goal(p0 + [0.0, 0.3, 0.0], rot)
        movers[kind] = c
    # streaming: set_goal on a 5 cm circle at 0.2 Hz + update, per call (the points are made
    # beforehand, as a stream delivers them: the timing is set_goal + update only)
    streamer = CartesianESController(arm, pi, tank=es.EnergyTank(5.0, 2.5), feedforward=True)
    warmup = 50
    a = 2 * np.pi * 0.2 * 1e-3 * np.arange(1, repeats + warmup + 1)
    circle = p0 + 0.05 * np.stack([0.0 * a, np.cos(a) - 1.0, np.sin(a)], axis=1)
    k = [0]

    def streaming():
        k[0] += 1
        streamer.set_goal(circle[k[0] - 1])
        return streamer.update(q, qd, 1e-3)

    t = time_interleaved({
        "torque": lambda: ctrl.torque(q, qd),
        "constant": lambda: tanked.update(q, qd, 1e-3),
        "translating": lambda: movers["translating"].update(q, qd, 1e-3),
        "rotating": lambda: movers["rotating"].update(q, qd, 1e-3),
        "streaming": streaming,
    }, repeats=repeats, warmup=warmup)
    for kind, c in movers.items():
        moved = float(np.linalg.norm(c.goal_position - p0))
        assert not c._goal_settled and c.last_update.goal_fraction == 1.0 and abs(
            moved - 0.02 * (repeats + warmup) * 1e-3) < 1e-9, f"{kind}: the goal did not advance on every call"
    assert np.allclose(streamer.goal_position, circle[-1], atol=1e-12)  # the stream was followed
    fast, upd, mov = t["torque"], t["constant"], t["streaming"]
    movers = {kind: t[kind] for kind in movers}
    base = fast["median"]
    ref = time_call(lambda: ctrl.torque_reference(q, qd), repeats=max(repeats // 5, 100))
    tor = time_call(lambda: law_t(q, qd), repeats=max(repeats // 10, 100))
    wall, rtf = closed_loop_rtf(ctrl)
    res = {
        "robot": arm.name,
        "nq": arm.nq,
        "step_fast_median_s": fast["median"],
        "step_fast_p99_s": fast["p99"],
        "step_numpy_ref_median_s": ref["median"],
        "update_tank_constant_goal_median_s": upd["median"],
        "update_tank_constant_goal_p99_s": upd["p99"],
        "update_tank_vs_torque": upd["median"] / base,
        "update_tank_moving_goal_median_s": movers["translating"]["median"],
        "update_tank_moving_goal_p99_s": movers["translating"]["p99"],
        "update_tank_moving_vs_torque": movers["translating"]["median"] / base,
        "update_tank_rotating_goal_median_s": movers["rotating"]["median"],
        "update_tank_rotating_vs_torque": movers["rotating"]["median"] / base,
        "set_goal_update_streaming_median_s": mov["median"],
        "set_goal_update_streaming_p99_s": mov["p99"],
        "set_goal_update_streaming_vs_torque": mov["median"] / base,
        "step_torch_autograd_median_s": tor["median"],
        "speedup_vs_torch": tor["median"] / fast["median"],
        "speedup_vs_numpy": ref["median"] / fast["median"],
        "headroom_1khz": 1e-3 / fast["median"],
        "closed_loop_10s_wall_s": wall,
        "closed_loop_real_time_factor": rtf,
    }
    print(f"Cartesian ES controller step, {arm.name} ({arm.nq} joints), policy dim 3 ICNN (24, 24) damping (12, 12)")
    print(f"  fast path      median {us(fast['median'])}  p99 {us(fast['p99'])}")
    print(f"  numpy ref      median {us(ref['median'])}  ({res['speedup_vs_numpy']:.1f}x the fast path)")
    print(f"  update + tank  median {us(upd['median'])}  p99 {us(upd['p99'])}  (constant goal; "
          f"{res['update_tank_vs_torque']:.2f}x torque, target <= 1.3x and <= 30 us)")
    mt, mr = movers["translating"], movers["rotating"]
    print(f"  update + tank  median {us(mt['median'])}  p99 {us(mt['p99'])}  (moving goal, update alone; "
          f"{res['update_tank_moving_vs_torque']:.2f}x torque)")
    print(f"  update + tank  median {us(mr['median'])}  p99 {us(mr['p99'])}  (goal translating and rotating; "
          f"{res['update_tank_rotating_vs_torque']:.2f}x torque)")
    print(f"  set_goal + update median {us(mov['median'])}  p99 {us(mov['p99'])}  (goal streamed on a 5 cm circle; "
          f"{res['set_goal_update_streaming_vs_torque']:.2f}x torque)")
    print("  (torque and the four update rows timed interleaved, one call of each per round)")
    print(f"  torch autograd median {us(tor['median'])}")
    print(f"  speed-up vs torch autograd {res['speedup_vs_torch']:.1f}x (target >= 15x); "
          f"1 kHz headroom {res['headroom_1khz']:.0f}x (target >= 30x)")
    print(f"  10 s closed loop at 1 kHz in MuJoCo: {wall:.2f} s wall, real-time factor {rtf:.1f}x")
    return res


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", nargs="+", default=["yumi_right", "panda"], help="robots to time")
    ap.add_argument("--repeats", type=int, default=5000)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    results = {name: bench_robot(name, args.repeats) for name in args.robot}
    return results if len(results) > 1 else next(iter(results.values()))


if __name__ == "__main__":
    main()
