"""Speed of CEM evaluation on the block task (and the peg), in one run:

    python benchmarks/bench_cem.py [--repeats N] [--full-block] [--full-peg] [--json OUT]

1. One CEM iteration of the paper's block config (15 samples x 200 steps):
   our batched closed loop (Block2DInsertion.rollout_population: 15 MjData in lockstep,
   ONE population_action call per step) vs a serial loop that, like the authors' garage
   setup, builds a torch policy per sample and calls TorchESPolicy.action (autograd) once
   per env step of a gymnasium env. Target (issue 4): >= 30x.
2. Closed-loop throughput (env steps/s, policy included) vs open-loop mujoco.rollout of
   the same model, batch and horizon with random forces, both single-threaded.
   Target: >= 0.5.
3. (--full-block / --full-peg) wall time of a full 100-iteration training run
   (es_impedance.learn.train, the same code as ``es-impedance train``).
Figures are printed, never asserted. Threads: torch and numba are limited to 1 thread.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mujoco import rollout  # noqa: E402

from es_impedance.envs.block2d import Block2DInsertion  # noqa: E402
from es_impedance.learn import CEM, CEMConfig, make_policy, train  # noqa: E402
from es_impedance.torch_reference import TorchESPolicy  # noqa: E402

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
    d.qpos[:] = env.config.start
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


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--serial-repeats", type=int, default=1)
    ap.add_argument("--full-block", action="store_true", help="also time a 100-iteration block run")
    ap.add_argument("--full-peg", action="store_true", help="also time a 100-iteration peg run")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)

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

    for task, flag in (("block2d", args.full_block), ("peg", args.full_peg)):
        if not flag:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = train(tmp, task, seed=0, iterations=100)
            wall = time.perf_counter() - t0
        fig[f"full_{task}_run_s"] = wall
        fig[f"full_{task}_final_success"] = res.final_evaluation["success"]
        print(f"full 100-iteration {task} run (seed 0): {wall:.1f} s wall, final mean policy success "
              f"{res.final_evaluation['success']}, return {res.final_evaluation['return']:.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(fig, f, indent=2)
    return fig


if __name__ == "__main__":
    main()
