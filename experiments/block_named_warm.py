"""Named starts through a warm start (issue 13): an ES policy distilled from a convex law
that inserts from all three named starts, then fine-tuned by CEM on those starts.

    python experiments/block_named_warm.py            # ~5 min on one core

CEM from a random initialisation never inserts from the "right" start (RESULTS.md, 0/5
seeds). This script shows what the ES class can do there and what CEM keeps of it:

1. The law. u = -grad[tau logsumexp(G e / tau)] - d v, six force pieces G (N), tau (J), d
   (N s/m): convex, passive, within the 5 N actuator limit at the three starts (the right
   start's x-force is 4.94 N). It was found by a CEM over this 14-parameter family on the
   three named starts with a shaped score (the task's return, a per-start success bonus, a
   slot-capture term and a penalty for ending on the back wall's face; samples over the
   limit rejected), run as a chain of warm-started searches; with the task's return alone
   the search fell back to the face, where the return is about the same. It inserts 100 /
   75 / 100 mm deep from default / upper_left / right. It is fragile: 1 % relative noise on
   its parameters keeps all three in 33 of 100 draws.
2. Distillation. The task's ES policy (559 parameters) is fitted to the law's action by
   least squares (torch, Adam) on states over the workspace, along the law's paths and in
   the slot region; written to runs/block2d_named_warm_init.safetensors.
3. Fine-tuning. ``train(..., init_from=...)`` (``es-impedance train block2d --start
   default,upper_left,right --init-from FILE``) on the three named starts, CEM init std
   0.01 (larger stds lose the right start again), no std floor, no validation, 100
   iterations, seeds 0-4: runs/block2d_named_warm_s<seed>; evaluated by robust.py.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs"
INIT = RUNS / "block2d_named_warm_init.safetensors"
NAMED = "default,upper_left,right"

#: the law of item 1: force pieces (N), tau (J), damping (N s / m)
LAW_G = np.array([[-1.67587, -1.53135], [0.89359, -2.86268], [2.53437, -1.02617],
                  [4.94142, 2.35482], [-1.91346, 1.26859], [-2.57603, 0.49235]])
LAW_TAU, LAW_DAMPING = 0.0063418, 1.0431095
FINE_TUNE_STD, ITERATIONS = 0.01, 100


def law(e: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u (N, 2) of the smooth-max law at errors e and velocities v (N, 2)."""
    z = e @ LAW_G.T / LAW_TAU
    w = np.exp(z - z.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    return -(w @ LAW_G) - LAW_DAMPING * v


def law_rollout(env, starts: np.ndarray):
    batch = env.episode_batch(np.asarray(starts, dtype=np.float64), 0, True)
    for _ in range(env.horizon):
        x, v = batch.observe()
        batch.step(law(x, v))
    return batch.finish(True)


def distil(env, starts: np.ndarray, seed: int = 0, n: int = 20000, steps: int = 3000):
    """Parameters (559,) of the block's ES policy fitted to :func:`law`."""
    import torch

    from es_impedance.learn.tasks import make_policy
    from es_impedance.policy.torch_reference import TorchESPolicy

    torch.manual_seed(seed)
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    paths = law_rollout(env, starts).trajectories.obs.reshape(-1, 4)
    X = np.concatenate([rng.uniform([0, -1], [1, 0.5], (n // 4, 2)), rng.uniform([0.2, -0.5], [0.7, 0.3], (n // 4, 2)),
                        np.c_[rng.uniform(0.2, 0.45, n // 8), -0.1 + rng.normal(0, 0.01, n // 8)]]) - env.goal
    E = np.concatenate([X, paths[:, :2] + rng.normal(0, 0.005, paths[:, :2].shape)])
    V = np.concatenate([rng.normal(0, 0.3, X.shape), paths[:, 2:] + rng.normal(0, 0.05, paths[:, 2:].shape)])
    U = law(E, V)
    w = np.where((np.abs(E[:, 1]) < 0.02) & (E[:, 0] > -0.25) & (E[:, 0] < 0.01), 5.0, 1.0)  # the slot mouth
    tp = TorchESPolicy.from_policy(make_policy("block2d", seed))
    Et, Vt, Ut, Wt = (torch.tensor(a) for a in (E, V, U, w))
    opt = torch.optim.Adam(tp.parameters(), lr=3e-3)
    for k in range(steps):
        idx = torch.randint(0, len(E), (4096,))
        loss = (Wt[idx, None] * (tp.action(Et[idx], Vt[idx], create_graph=True) - Ut[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if k == int(0.7 * steps):
            for g in opt.param_groups:
                g["lr"] *= 0.3
    return tp.to_flat()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--fit-seed", type=int, default=0)
    a = ap.parse_args(argv)

    import es_impedance as es
    from es_impedance.envs.block2d import Block2DInsertion
    from es_impedance.envs.rollout import prepare_population, rollout_starts
    from es_impedance.learn import CEMConfig, train
    from es_impedance.learn.tasks import make_policy

    env = Block2DInsertion()
    starts = Block2DInsertion(start=NAMED).nominal_starts()
    r = law_rollout(env, starts)
    print(f"1. law: inserted {r.success.tolist()}, depth {(1e3 * r.max_depth).round(1).tolist()} mm, "
          f"|u(x0)| max {np.abs(law(starts - env.goal, np.zeros_like(starts))).max():.2f} N")
    if not INIT.exists():
        t0 = time.perf_counter()
        pol = make_policy("block2d", 0)
        pol.set_params(distil(env, starts, a.fit_seed))
        es.save_policy(pol, INIT)
        print(f"   distilled in {time.perf_counter() - t0:.0f} s")
    pol = es.load_policy(INIT)
    res = rollout_starts(env, prepare_population(pol, pol.get_params(), 2, "eval"), starts)
    print(f"2. distilled ES policy {INIT.name}: inserted {res.success.tolist()}, "
          f"depth {(1e3 * res.max_depth).round(1).tolist()} mm")
    for s in a.seeds:
        out = RUNS / f"block2d_named_warm_s{s}"
        t0 = time.perf_counter()
        tr = train(out, "block2d", s, cem=CEMConfig(init_std=FINE_TUNE_STD, iterations=ITERATIONS),
                   task_kwargs={"start": NAMED}, starts=3, init_from=INIT)
        pol.set_params(tr.final_params)
        res = rollout_starts(env, prepare_population(pol, tr.final_params, 2, "eval"), starts)
        print(f"3. fine-tuned seed {s}: inserted {res.success.tolist()}, depth {(1e3 * res.max_depth).round(1).tolist()} "
              f"mm ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
