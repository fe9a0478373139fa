"""Speed of CEM evaluation on the block task (and the peg), in one run:

    python benchmarks/bench_cem.py [--task block2d|peg] [--repeats N] [--full-block] [--full-peg] [--json OUT]

1. One CEM iteration of the paper's block config (15 samples x 200 steps):
   our batched closed loop (Block2DInsertion.rollout_population: 15 MjData in lockstep,
   ONE population_action call per step) vs a serial loop that, like the authors' garage
   setup, builds a torch policy per sample and calls TorchESPolicy.action (autograd) once
   per env step of a gymnasium env. Target: >= 30x.
2. Closed-loop throughput (env steps/s, policy included) vs open-loop mujoco.rollout of
   the same model, batch and horizon with random forces, both single-threaded.
   Target: >= 0.5.
3. (--full-block / --full-peg) wall time of a full 100-iteration training run
   (es_impedance.learn.train, the same code as ``es-impedance train``, with --threads).
   The peg runs twice in the same invocation: in the reference physics (RK4 10 ms) and with
   ``physics="fast"`` (``es-impedance train peg --physics fast``: training rollouts in
   ``peg_scene.PHYSICS["fast"]``, the final evaluation in the reference physics), and the
   ratio of the two wall times is printed. For each it also prints the seconds spent inside MuJoCo's ``mj_step`` over all the
   run's episodes (each episode's own MjData timers, :class:`PhysicsTimers`) and the floor
   they set: that time over the number of threads is the least wall any schedule of the
   same physics can take on that many cores.

``--task peg`` (one CEM iteration of the peg: 16 members x 200 policy steps x 5 physics
steps, RK4): closed-loop physics steps/s of the batched rollout with the law's
kinematics from the compiled MuJoCo-model kernel and the physics steps in one compiled
call per policy step (serial; ``es_impedance.envs.member_sims``), the same with the physics
steps in a Python loop (``mujoco.mj_step`` per member), the same with the Pinocchio
reference kinematics (the former path), the threaded rollout (``--threads``),
and open-loop ``mujoco.rollout`` of the peg scene (same batch and steps, random torques
within the limits, one thread). Prints closed/open (target >= 0.5), the threaded/serial
speed-up and the kinematics speed-up. The timings are interleaved (A B C A B C ...) and
the medians compared, so a shared machine slows all paths alike.
Figures are printed, never asserted. Threads: torch and numba are limited to 1 thread.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mujoco import rollout  # noqa: E402

from es_impedance.envs.block2d import Block2DInsertion  # noqa: E402
from es_impedance.envs.peg import PegInHole  # noqa: E402
from es_impedance.learn import CEM, CEMConfig, make_policy, train  # noqa: E402
from es_impedance.policy.torch_reference import TorchESPolicy  # noqa: E402

torch.set_num_threads(1)


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def serial_torch(env: Block2DInsertion, policy, thetas) -> np.ndarray:
    returns = np.zeros(len(thetas))
    for p, theta in enumerate(thetas):
        policy.set_params(theta)
        tp = TorchESPolicy.from_policy(policy)
        obs, _ = env.reset()
        for _ in range(env.horizon):
            x = torch.tensor(obs[:2])
            v = torch.tensor(obs[2:])
            u = tp.action(x, v).detach().numpy()
            obs, r, _, _, _ = env.step(u)
            returns[p] += r
    return returns


def open_loop(env: Block2DInsertion, P: int, T: int):
    m = env.model
    d = mujoco.MjData(m)
    d.qpos[:] = env.config.start_set[0]
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    init = np.tile(state, (P, 1))
    ctrl = np.random.default_rng(0).uniform(-5, 5, (P, T, m.nu))
    out_state = np.empty((P, T, state.size))
    out_sens = np.empty((P, T, m.nsensordata))

    def run():
        rollout.rollout(m, d, init, ctrl, state=out_state, sensordata=out_sens)

    return run


class PhysicsTimers:
    """Seconds spent inside MuJoCo's ``mj_step`` over every peg episode run while active,
    read from each episode's own MjData timers (``mjTIMER_STEP``, and the collision
    narrow phase ``mjTIMER_COL_NARROW``, summed over RK4 stages) when the episode
    finishes; mj_resetData zeroes them at each episode's reset. Summed over threads, so
    ``step_s / threads`` is the least wall time any schedule of those physics steps
    can take on that many cores. Measurement only: the episodes are not changed.
    """

    def __init__(self) -> None:
        self.step_s = self.narrow_s = 0.0
        self.steps = 0
        self._original = None

    def __enter__(self) -> "PhysicsTimers":
        self._original = original = PegInHole.episode_batch
        step_i, narrow_i = int(mujoco.mjtTimer.mjTIMER_STEP), int(mujoco.mjtTimer.mjTIMER_COL_NARROW)
        lock = threading.Lock()

        def timed_batch(env, *args, **kwargs):
            batch = original(env, *args, **kwargs)
            finish = batch.finish

            def finish_timed(record):
                with lock:
                    for d in batch.sims.datas:
                        self.step_s += d.timer[step_i].duration
                        self.narrow_s += d.timer[narrow_i].duration
                        self.steps += d.timer[step_i].number
                return finish(record)

            batch.finish = finish_timed
            return batch

        PegInHole.episode_batch = timed_batch
        return self

    def __exit__(self, *exc) -> None:
        PegInHole.episode_batch = self._original


def interleaved(fns: dict, repeats: int) -> dict:
    """Median seconds of each callable, timed in turn (A B C A B C ...)."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def peg_figures(args) -> dict:
    env = PegInHole()
    policy = make_policy("peg", 0)
    cem = CEM(policy.get_params(), CEMConfig(init_std=0.2), seed=0)
    thetas, _, _ = cem.ask(lambda th: env.initial_action_within_limits(policy, th))
    thetas = np.vstack([thetas, cem.mean[None]])
    P, T, fs = thetas.shape[0], env.horizon, env.config.frame_skip
    steps = P * T * fs
    m = env.model
    d = mujoco.MjData(m)
    d.qpos[:] = env.q_start
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    init = np.tile(state, (P, 1))
    ctrl = np.random.default_rng(0).uniform(env.torque_lower, env.torque_upper, (P, T * fs, m.nu))
    out_state = np.empty((P, T * fs, state.size))
    out_sens = np.empty((P, T * fs, m.nsensordata))

    def open_run():
        rollout.rollout(m, d, init, ctrl, state=out_state, sensordata=out_sens)

    from es_impedance.envs import member_sims as sims

    compiled_default = sims.COMPILED
    sims.COMPILED = False
    python_env = PegInHole()  # the same rollout with the physics steps in a Python loop
    sims.COMPILED = compiled_default

    def closed(source, threads, e=env):
        def run():
            e.set_kinematics(source)
            return e.rollout_population(policy, thetas, threads=threads)
        return run

    fns = {"open": open_run, "serial": closed("mujoco", 1), "threaded": closed("mujoco", args.threads),
           "python_loop": closed("mujoco", 1, python_env), "pinocchio": closed("pinocchio", 1)}
    for fn in fns.values():  # warm-up (numba compile, MjData pools)
        fn()
    serial_returns = closed("mujoco", 1)().returns
    same = bool(np.array_equal(serial_returns, closed("mujoco", args.threads)().returns)
                and np.array_equal(serial_returns, closed("mujoco", 1, python_env)().returns))
    t = interleaved(fns, args.repeats)
    fig = {
        "task": "peg", "machine_threads": os.cpu_count(), "population": P, "horizon": T, "frame_skip": fs,
        "physics_steps": steps, "threads": args.threads,
        "open_loop_rollout_steps_per_s": steps / t["open"],
        "closed_loop_serial_steps_per_s": steps / t["serial"],
        "closed_loop_threaded_steps_per_s": steps / t["threaded"],
        "closed_loop_pinocchio_steps_per_s": steps / t["pinocchio"],
        "closed_loop_python_loop_steps_per_s": steps / t["python_loop"],
        "compiled_stepping": bool(compiled_default),
        "compiled_over_python_loop_speedup": t["python_loop"] / t["serial"],
        "closed_over_open_ratio": t["open"] / t["serial"],
        "threaded_over_serial_speedup": t["serial"] / t["threaded"],
        "kinematics_speedup_vs_pinocchio": t["pinocchio"] / t["serial"],
        "threaded_equals_serial": same,
    }
    print(f"one CEM iteration, peg task, {P} members x {T} policy steps x {fs} physics steps (RK4), "
          f"medians of {args.repeats} interleaved runs:")
    print(f"  open-loop mujoco.rollout (1 thread):        {fig['open_loop_rollout_steps_per_s']:10,.0f} physics steps/s")
    print(f"  closed loop, MuJoCo-model kernel, serial:   {fig['closed_loop_serial_steps_per_s']:10,.0f} physics steps/s")
    print(f"  closed loop, physics in a Python loop:      {fig['closed_loop_python_loop_steps_per_s']:10,.0f} physics steps/s")
    print(f"  closed loop, Pinocchio reference, serial:   {fig['closed_loop_pinocchio_steps_per_s']:10,.0f} physics steps/s")
    print(f"  closed loop, {args.threads} threads:                  {fig['closed_loop_threaded_steps_per_s']:10,.0f} physics steps/s")
    print(f"  closed / open = {fig['closed_over_open_ratio']:.2f} (target >= 0.5); threaded / serial = "
          f"{fig['threaded_over_serial_speedup']:.2f}x (identical returns, threaded and Python loop: {same}); kernel / Pinocchio = "
          f"{fig['kinematics_speedup_vs_pinocchio']:.2f}x; compiled stepping / Python loop = "
          f"{fig['compiled_over_python_loop_speedup']:.2f}x")
    return fig


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=["block2d", "peg"], default="block2d")
    ap.add_argument("--threads", type=int, default=2, help="rollout threads (peg section, full runs)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--serial-repeats", type=int, default=1)
    ap.add_argument("--full-block", action="store_true", help="also time a 100-iteration block run")
    ap.add_argument("--full-peg", action="store_true",
                    help="also time a 100-iteration peg run, in the reference and in the fast physics")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)
    fig = peg_figures(args) if args.task == "peg" else block_figures(args)
    if args.full_block:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = train(tmp, "block2d", seed=0, iterations=100, threads=args.threads)
            wall = time.perf_counter() - t0
        fig.update(full_block2d_run_s=wall, full_block2d_final_success=res.final_evaluation["success"])
        print(f"full 100-iteration block2d run (seed 0, paper settings, {args.threads} threads): {wall:.1f} s wall, "
              f"final mean policy success {res.final_evaluation['success']}, return {res.final_evaluation['return']:.1f}")
    if args.full_peg:
        full_peg_runs(args, fig)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(fig, f, indent=2)
    return fig


def full_peg_runs(args, fig: dict) -> None:
    """The 100-iteration peg run (seed 0, paper settings) in the reference physics and with
    ``physics="fast"`` (training rollouts in the fast physics, the final evaluation in the
    reference), one after the other in this process: wall times, their ratio, MuJoCo's
    step timers and the final mean's reference-physics figures of both."""
    walls = {}
    for physics in ("reference", "fast"):
        timers = PhysicsTimers()
        with tempfile.TemporaryDirectory() as tmp, timers:
            t0 = time.perf_counter()
            res = train(tmp, "peg", seed=0, iterations=100, threads=args.threads, physics=physics)
            wall = walls[physics] = time.perf_counter() - t0
        key = "full_peg" if physics == "reference" else "full_peg_fast"
        floor = timers.step_s / args.threads
        fig.update({f"{key}_run_s": wall, f"{key}_final_success": res.final_evaluation["success"],
                    f"{key}_final_return": res.final_evaluation["return"], f"{key}_physics_steps": timers.steps,
                    f"{key}_mj_step_s": timers.step_s, f"{key}_narrow_phase_share": timers.narrow_s / timers.step_s,
                    f"{key}_mj_step_us": timers.step_s / timers.steps * 1e6, f"{key}_physics_floor_s": floor})
        print(f"full 100-iteration peg run, {physics} physics (seed 0, paper settings, {args.threads} threads): "
              f"{wall:.1f} s wall; final mean (evaluated in the reference physics) success "
              f"{res.final_evaluation['success']}, return {res.final_evaluation['return']:.1f}")
        print(f"  inside mj_step: {timers.step_s:.1f} s summed over the threads ({timers.steps:,} steps, "
              f"{fig[f'{key}_mj_step_us']:.1f} us each, {100 * fig[f'{key}_narrow_phase_share']:.0f} % of it "
              f"the collision narrow phase): no schedule on {args.threads} cores goes below {floor:.1f} s; "
              f"the rest of the run: {wall - floor:.1f} s")
    fig["full_peg_fast_speedup"] = walls["reference"] / walls["fast"]
    print(f"fast / reference physics: {walls['fast']:.1f} s vs {walls['reference']:.1f} s wall = "
          f"{fig['full_peg_fast_speedup']:.2f}x (target: the fast run <= 30 s; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end)")


def block_figures(args) -> dict:
    env = Block2DInsertion()
    policy = make_policy("block2d", 0)
    cem = CEM(policy.get_params(), CEMConfig(init_std=0.25), seed=0)
    thetas, _, _ = cem.ask(lambda th: env.initial_action_within_limits(policy, th))
    P, T = thetas.shape[0], env.horizon

    env.rollout_population(policy, thetas)  # warm-up (numba compile, MjData pool)
    t_batch = best_of(lambda: env.rollout_population(policy, thetas), args.repeats)
    t_serial = best_of(lambda: serial_torch(env, make_policy("block2d", 0), thetas), args.serial_repeats)
    r_batch = env.rollout_population(policy, thetas).returns[:2]
    r_torch = serial_torch(env, make_policy("block2d", 0), thetas[:2])
    agree = float(np.max(np.abs(r_batch - r_torch) / np.abs(r_torch)))

    run_open = open_loop(env, P, T)
    run_open()
    t_open = best_of(run_open, args.repeats)
    steps = P * T
    fig = {
        "machine_threads": os.cpu_count(),
        "population": P,
        "horizon": T,
        "batched_iteration_s": t_batch,
        "serial_torch_iteration_s": t_serial,
        "speedup_vs_torch_serial": t_serial / t_batch,
        "returns_rel_diff_batched_vs_torch": agree,
        "closed_loop_steps_per_s": steps / t_batch,
        "open_loop_rollout_steps_per_s": steps / t_open,
        "closed_over_open_ratio": t_open / t_batch,
    }
    print(f"one CEM iteration, block task, {P} samples x {T} steps:")
    print(f"  batched closed loop (1 population_action / step): {t_batch * 1e3:8.1f} ms")
    print(f"  serial torch-autograd policy, 1 call / env step:  {t_serial * 1e3:8.1f} ms")
    print(f"  speedup: {fig['speedup_vs_torch_serial']:.1f}x (target >= 30x); returns agree to {agree:.1e} (rel)")
    print(f"throughput (1 thread): closed loop {fig['closed_loop_steps_per_s']:,.0f} env steps/s, "
          f"open-loop mujoco.rollout {fig['open_loop_rollout_steps_per_s']:,.0f} steps/s")
    print(f"  closed / open = {fig['closed_over_open_ratio']:.2f} (target >= 0.5)")
    return fig


if __name__ == "__main__":
    main()
