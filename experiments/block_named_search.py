"""Two more searches for a block policy that inserts from all three named starts, from a
random initialisation (issue 13; RESULTS.md, "Right start"):

    python experiments/block_named_search.py population    # CEM, 150 samples, 15 elites, init std 0.5 (~5 min)
    python experiments/block_named_search.py bias          # CEM, paper settings, ICNN with biases (~4 min)

Both train on the three named starts (K = 3, no noise, 100 iterations, seed 0 unless
--seed) with ``es_impedance.learn.train`` into runs/block2d_named_<kind>_s<seed> and print,
for the final and best checkpoints, which named starts they insert from, the insertion
depths (mm) and the per-start returns.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from es_impedance.envs.block2d import BLOCK_STARTS, Block2DInsertion
from es_impedance.envs.rollout import prepare_population, run_episodes
from es_impedance.policy.files import load_policy
from es_impedance.learn import CEMConfig, train

RUNS = Path(__file__).resolve().parent / "runs"
NAMES = ("default", "upper_left", "right")
KINDS = {
    "population": dict(cem=CEMConfig(num_samples=150, num_elites=15, init_std=0.5)),
    "bias": dict(policy_kwargs=dict(icnn_bias=True)),
}


def named_start_scores(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inserted (3,) bool, max depth (3,) m, return (3,)) of a policy file from the named starts."""
    policy = load_policy(path)
    starts = np.array([BLOCK_STARTS[n] for n in NAMES])
    pop = prepare_population(policy, np.repeat(policy.get_params()[None], len(NAMES), 0), 2, "block2d")
    res = run_episodes(Block2DInsertion(), pop, starts)
    return res.success, res.max_depth, res.returns


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=list(KINDS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=100)
    args = ap.parse_args(argv)
    out = RUNS / f"block2d_named_{args.kind}_s{args.seed}"
    t0 = time.perf_counter()
    train(out, "block2d", seed=args.seed, iterations=args.iterations, starts=3,
          task_kwargs=dict(start=",".join(NAMES)), **KINDS[args.kind])
    print(f"{args.kind}, seed {args.seed}: trained in {time.perf_counter() - t0:.0f} s ({out})")
    for checkpoint in ("final", "best"):
        inserted, depth, returns = named_start_scores(out / f"{checkpoint}.safetensors")
        print(f"  {checkpoint:5s} " + ", ".join(
            f"{n}: {'inserted' if s else 'missed'} {1000 * d:.0f} mm, return {r:.0f}"
            for n, s, d, r in zip(NAMES, inserted, depth, returns)))


if __name__ == "__main__":
    main()
