"""CEM against CMA-ES on the block at equal episode budgets (RESULTS.md "Optimisers").

    python experiments/optimizers.py                # 10 runs (2 optimisers x seeds 0-4), 2 at a time
    python experiments/optimizers.py --report       # only the RESULTS.md section from optimizers.json

Both with the defaults of ``es-impedance train block2d`` (robust training: K = 5 starts per
candidate and iteration, sigma = 0.05 m, 20 validation starts), from the same initial policy
of each seed and the same initial std (0.25):

* cem: ``es-impedance train block2d --seed S`` -- 15 samples x 100 iterations (std floor 0.02);
* cma: ``es-impedance train block2d --optimizer cma --seed S --iterations I`` -- the default
  population lambda = 4 + floor(3 ln 559) = 22 (separable CMA-ES, sigma_0 = 0.25), with
  I = round(100 x 15 / 22) = 68 iterations, so that both score about the same number of
  candidate episodes: 15 x 5 x 100 = 7500 (CEM) and 22 x 5 x 68 = 7480 (CMA-ES). The rollouts of
  the mean (K per iteration) and of the validation (20 per iteration) come on top of this
  budget and follow the iteration count (CMA-ES: 68 % of CEM's).

Per run (from log.jsonl and summary.json): the final sampling std (the log's spread), the training-start success of the last iteration
(the fraction of candidate x start episodes inserted, and whether the mean inserted from all
of its K starts), the final and the validated mean on the 20 fresh starts the train command
prints, candidate episodes to the first inserted episode, and the wall time of the run (on
a 2-core machine shared with other work: compare within the table only).
Results: experiments/optimizers.json; the RESULTS.md section between the markers
``<!-- optimizers:begin -->`` and ``<!-- optimizers:end -->``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs"
RESULTS = HERE / "optimizers.json"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from report_sections import replace_section  # noqa: E402

REPORT = HERE / "RESULTS.md"
BEGIN, END = "<!-- optimizers:begin -->", "<!-- optimizers:end -->"
SEEDS = (0, 1, 2, 3, 4)
CEM_SAMPLES, CEM_ITERATIONS = 15, 100
N_PARAMS = 559  # block2d's policy
CMA_POPULATION = 4 + math.floor(3 * math.log(N_PARAMS))
CMA_ITERATIONS = round(CEM_ITERATIONS * CEM_SAMPLES / CMA_POPULATION)
K = 5  # robust training's starts per candidate


def command(optimizer: str, seed: int, out: Path) -> list[str]:
    extra = ["--optimizer", "cma", "--iterations", str(CMA_ITERATIONS)] if optimizer == "cma" else []
    return [sys.executable, "-m", "es_impedance.cli", "train", "block2d", "--seed", str(seed), *extra,
            "--out", str(out), "--quiet", "--threads", "1"]


def one_run(optimizer: str, seed: int) -> dict:
    out = RUNS / f"block2d_opt_{optimizer}_s{seed}"
    cmd = command(optimizer, seed, out)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr}")
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines() if line.strip()]
    summary = json.loads((out / "summary.json").read_text())
    population = CMA_POPULATION if optimizer == "cma" else CEM_SAMPLES
    first = next((r["iteration"] for r in rows if r["success_rate"] > 0), None)
    first_mean = next((r["iteration"] for r in rows if r["mean_policy_success"]), None)
    return {
        "optimizer": optimizer, "seed": seed, "command": " ".join(["es-impedance", *cmd[3:]]).replace(str(HERE.parent) + os.sep, ""),
        "iterations": len(rows), "population": population, "candidate_episodes": len(rows) * population * K,
        "last_iteration_success_rate": rows[-1]["success_rate"],
        "last_iteration_mean_success": bool(rows[-1]["mean_policy_success"]),
        "final_fresh_success": summary["final_mean"]["fresh_starts"]["success_rate"],
        "validated_fresh_success": summary["validated_mean"]["fresh_starts"]["success_rate"],
        "n_fresh": summary["final_mean"]["fresh_starts"]["n"],
        "episodes_to_first_success": None if first is None else (first + 1) * population * K,
        "episodes_to_first_mean_success": None if first_mean is None else (first_mean + 1) * population * K,
        "final_spread": rows[-1]["cem_std_mean"],  # the mean per-parameter sampling std at the end
        "train_elapsed_s": summary["elapsed_s"], "wall_s": wall,
    }


def run_all(workers: int) -> dict:
    jobs = [(o, s) for s in SEEDS for o in ("cem", "cma")]
    with ThreadPoolExecutor(workers) as pool:
        rows = list(pool.map(lambda job: one_run(*job), jobs))
    return {"cma_population": CMA_POPULATION, "cma_iterations": CMA_ITERATIONS, "cem_samples": CEM_SAMPLES,
            "cem_iterations": CEM_ITERATIONS, "K": K, "workers": workers, "rows": rows}


def _pct(x) -> str:
    return f"{100 * x:.0f} %"


def section(res: dict) -> list[str]:
    L = [BEGIN, "## Optimisers: CEM and CMA-ES at equal episode budgets (`experiments/optimizers.py`)", ""]
    if not res:
        return L + ["not run (`python experiments/optimizers.py`)", END]
    L += [f"Block, the defaults of `es-impedance train block2d` (robust: K = {res['K']} starts per candidate, "
          "sigma = 0.05 m, 20 validation starts), seeds 0-4, same initial policy and initial std 0.25. "
          f"CEM: {res['cem_samples']} samples x {res['cem_iterations']} iterations; CMA-ES (separable, pycma 4.5.0): "
          f"the default population {res['cma_population']} x {res['cma_iterations']} iterations, so both score "
          f"{res['cem_samples'] * res['K'] * res['cem_iterations']} / "
          f"{res['cma_population'] * res['K'] * res['cma_iterations']} candidate episodes. "
          "Last iteration = the fraction of its candidate x start episodes that inserted; fresh = the 20 fresh "
          "starts the train command prints (final mean, and the validated mean: the deliverable). Episodes to "
          "first success: candidate episodes up to and including the first iteration with an inserted episode. "
          f"Wall: per run, {res['workers']} runs at a time on the shared 2-core machine.", "",
          "| optimizer | seed | iterations | last iteration success | mean inserted from its K starts | "
          "final mean fresh | validated mean fresh | episodes to first success | wall s |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(res["rows"], key=lambda r: (r["optimizer"], r["seed"])):
        first = "-" if r["episodes_to_first_success"] is None else str(r["episodes_to_first_success"])
        L.append(f"| {r['optimizer']} | {r['seed']} | {r['iterations']} | {_pct(r['last_iteration_success_rate'])} | "
                 f"{'yes' if r['last_iteration_mean_success'] else 'no'} | {_pct(r['final_fresh_success'])} | "
                 f"{_pct(r['validated_fresh_success'])} | {first} | {r['wall_s']:.0f} |")
    L += ["", "| optimizer | mean final fresh | mean validated fresh | seeds with validated >= 90 % | "
          "median episodes to first success | mean final sampling std | mean wall s |", "|---|---|---|---|---|---|---|"]
    for name in ("cem", "cma"):
        rows = [r for r in res["rows"] if r["optimizer"] == name]
        firsts = sorted(r["episodes_to_first_success"] for r in rows if r["episodes_to_first_success"] is not None)
        med = "-" if not firsts else f"{firsts[len(firsts) // 2]} ({len(firsts)}/{len(rows)} seeds)"
        L.append(f"| {name} | {_pct(sum(r['final_fresh_success'] for r in rows) / len(rows))} | "
                 f"{_pct(sum(r['validated_fresh_success'] for r in rows) / len(rows))} | "
                 f"{sum(r['validated_fresh_success'] >= 0.9 for r in rows)}/{len(rows)} | {med} | "
                 f"{sum(r['final_spread'] for r in rows) / len(rows):.3f} | {sum(r['wall_s'] for r in rows) / len(rows):.0f} |")
    L += ["", "Mean final sampling std: the mean per-parameter std of the search distribution after the last "
          "iteration (the log's `cem_std_mean`; CEM's has a floor of 0.02 in robust training, CMA-ES's none)."]
    return L + ["", END]


def write_section(lines: list[str], path: Path = REPORT) -> None:
    replace_section(path, BEGIN, END, lines, "optimisers")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", action="store_true", help="only the RESULTS.md section from optimizers.json")
    ap.add_argument("--workers", type=int, default=2, help="runs at a time")
    args = ap.parse_args(argv)
    if not args.report:
        RESULTS.write_text(json.dumps(run_all(args.workers), indent=1) + "\n")
    res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    write_section(section(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
