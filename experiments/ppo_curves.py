"""ANN-PPO learning curves (stable-baselines3): ``python experiments/ppo_curves.py --task block2d --seeds 0 1 2``.

Writes experiments/runs/<task>_ppo_s<seed>/{log.jsonl,summary.json,ppo_model.zip}; a seed
whose summary.json exists is skipped (delete the directory to rerun it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from es_impedance.learn.baselines.ppo import train_ppo

RUNS = Path(__file__).resolve().parent / "runs"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--task", default="block2d", choices=("block2d", "peg"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--iterations", type=int, default=100)
    a = ap.parse_args()
    for s in a.seeds:
        out = RUNS / f"{a.task}_ppo_s{s}"
        if (out / "summary.json").exists():
            print(f"seed {s}: done already ({out})")
            continue
        t0 = time.perf_counter()
        rows = train_ppo(a.task, s, a.iterations, out=out)
        print(json.dumps({"task": a.task, "seed": s, "iterations": len(rows), "wall_s": time.perf_counter() - t0,
                          "final_success_rate": rows[-1]["success_rate"]}), flush=True)


if __name__ == "__main__":
    main()
