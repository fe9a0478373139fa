"""CEM against CMA-ES on the block and the peg at equal episode budgets (RESULTS.md "Optimisers").

    python experiments/optimizers.py                # block: 10 runs (2 optimisers x seeds 0-4), 2 at a time
    python experiments/optimizers.py --task peg     # the peg: the same 10 runs (training in the fast physics)
    python experiments/optimizers.py --report       # only the RESULTS.md section from optimizers.json

The peg (``--task peg``): ``es-impedance train peg --physics fast`` (robust: K = 4 starts per
candidate, sigma = 0.1 rad, validation every 5th iteration on 20 starts in each hole), the
training rollouts in the fast physics and every reported figure (validation, fresh starts)
in the reference physics; CEM 15 x 100, CMA-ES lambda = 4 + floor(3 ln 1236) = 25 x 60.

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
#: per task: the policy's parameter count, robust training's starts per candidate, extra train options
TASKS = {"block2d": {"n_params": 559, "K": 5, "extra": []},
         "peg": {"n_params": 1236, "K": 4, "extra": ["--physics", "fast"]}}


def cma_population(task: str) -> int:
    return 4 + math.floor(3 * math.log(TASKS[task]["n_params"]))


def cma_iterations(task: str) -> int:
    return round(CEM_ITERATIONS * CEM_SAMPLES / cma_population(task))


# the block's figures (the module's first version)
N_PARAMS, K = TASKS["block2d"]["n_params"], TASKS["block2d"]["K"]
CMA_POPULATION, CMA_ITERATIONS = cma_population("block2d"), cma_iterations("block2d")


def command(optimizer: str, seed: int, out: Path, task: str = "block2d") -> list[str]:
    extra = ["--optimizer", "cma", "--iterations", str(cma_iterations(task))] if optimizer == "cma" else []
    return [sys.executable, "-m", "es_impedance.cli", "train", task, "--seed", str(seed), *extra,
            *TASKS[task]["extra"], "--out", str(out), "--quiet", "--threads", "1"]


def one_run(optimizer: str, seed: int, task: str = "block2d") -> dict:
    out = RUNS / f"{task}_opt_{optimizer}_s{seed}"
    cmd = command(optimizer, seed, out, task)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr}")
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines() if line.strip()]
    summary = json.loads((out / "summary.json").read_text())
    population = cma_population(task) if optimizer == "cma" else CEM_SAMPLES
    K = TASKS[task]["K"]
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


def run_all(workers: int, task: str = "block2d") -> dict:
    jobs = [(o, s) for s in SEEDS for o in ("cem", "cma")]
    with ThreadPoolExecutor(workers) as pool:
        rows = list(pool.map(lambda job: one_run(*job, task=task), jobs))
    return {"cma_population": cma_population(task), "cma_iterations": cma_iterations(task),
            "cem_samples": CEM_SAMPLES, "cem_iterations": CEM_ITERATIONS, "K": TASKS[task]["K"], "workers": workers,
            "rows": rows}


def _pct(x) -> str:
    return f"{100 * x:.0f} %"


def section(res: dict) -> list[str]:
    L = [BEGIN, "## Optimisers: CEM and CMA-ES at equal episode budgets (`experiments/optimizers.py`)", ""]
    if not res:
        return L + ["not run (`python experiments/optimizers.py`)", END]
    peg = res.get("peg")
    L += [f"Block, the defaults of `es-impedance train block2d` (robust: K = {res['K']} starts per candidate, "
          "sigma = 0.05 m, 20 validation starts), seeds 0-4, same initial policy and initial std 0.25. "
          f"CEM: {res['cem_samples']} samples x {res['cem_iterations']} iterations; CMA-ES (separable, pycma 4.5.0): "
          f"the default population {res['cma_population']} x {res['cma_iterations']} iterations, so both score "
          f"{res['cem_samples'] * res['K'] * res['cem_iterations']} / "
          f"{res['cma_population'] * res['K'] * res['cma_iterations']} candidate episodes. "
          "Last iteration = the fraction of its candidate x start episodes that inserted; fresh = the 20 fresh "
          "starts the train command prints (final mean, and the validated mean: the deliverable). Episodes to "
          "first success: candidate episodes up to and including the first iteration with an inserted episode. "
          f"Wall: per run, {res['workers']} runs at a time on the shared 2-core machine.", ""]
    L += _rows(res["rows"])
    L += _summary(res["rows"])
    if peg:
        L += ["", f"Peg (`python experiments/optimizers.py --task peg`), the defaults of `es-impedance train peg` (robust: "
              f"K = {peg['K']} starts per candidate, sigma = 0.1 rad, the means of every 5th iteration validated on 20 "
              "starts in each hole) with `--physics fast` (training rollouts in implicitfast; every figure here in the "
              f"reference RK4 physics), seeds 0-4. CEM: {peg['cem_samples']} x {peg['cem_iterations']}; CMA-ES: "
              f"{peg['cma_population']} x {peg['cma_iterations']}: {peg['cem_samples'] * peg['K'] * peg['cem_iterations']}"
              f" / {peg['cma_population'] * peg['K'] * peg['cma_iterations']} candidate episodes. Fresh: 20 starts at "
              f"sigma 0.1 rad in our hole. Wall: {peg['workers']} runs at a time.", ""]
        L += _rows(peg["rows"])
        L += _summary(peg["rows"])
    L += ["", "Mean final sampling std: the mean per-parameter std of the search distribution after the last "
          "iteration (the log's `cem_std_mean`; CEM's has a floor of 0.02 (block) and 0.05 (peg) in robust training, "
          "CMA-ES's none)."]
    return L + ["", END]


def _rows(rows) -> list[str]:
    """The per-run table (header and one row per run)."""
    L = ["| optimizer | seed | iterations | last iteration success | mean inserted from its K starts | "
         "final mean fresh | validated mean fresh | episodes to first success | wall s |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["optimizer"], r["seed"])):
        first = "-" if r["episodes_to_first_success"] is None else str(r["episodes_to_first_success"])
        L.append(f"| {r['optimizer']} | {r['seed']} | {r['iterations']} | {_pct(r['last_iteration_success_rate'])} | "
                 f"{'yes' if r['last_iteration_mean_success'] else 'no'} | {_pct(r['final_fresh_success'])} | "
                 f"{_pct(r['validated_fresh_success'])} | {first} | {r['wall_s']:.0f} |")
    return L


def _summary(all_rows) -> list[str]:
    L = ["", "| optimizer | mean final fresh | mean validated fresh | seeds with validated >= 90 % | "
         "median episodes to first success | mean final sampling std | mean wall s |", "|---|---|---|---|---|---|---|"]
    for name in ("cem", "cma"):
        rows = [r for r in all_rows if r["optimizer"] == name]
        firsts = sorted(r["episodes_to_first_success"] for r in rows if r["episodes_to_first_success"] is not None)
        med = "-" if not firsts else f"{firsts[len(firsts) // 2]} ({len(firsts)}/{len(rows)} seeds)"
        L.append(f"| {name} | {_pct(sum(r['final_fresh_success'] for r in rows) / len(rows))} | "
                 f"{_pct(sum(r['validated_fresh_success'] for r in rows) / len(rows))} | "
                 f"{sum(r['validated_fresh_success'] >= 0.9 for r in rows)}/{len(rows)} | {med} | "
                 f"{sum(r['final_spread'] for r in rows) / len(rows):.3f} | {sum(r['wall_s'] for r in rows) / len(rows):.0f} |")
    return L


def write_section(lines: list[str], path: Path = REPORT) -> None:
    replace_section(path, BEGIN, END, lines, "optimisers")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", action="store_true", help="only the RESULTS.md section from optimizers.json")
    ap.add_argument("--workers", type=int, default=2, help="runs at a time")
    ap.add_argument("--task", choices=sorted(TASKS), default="block2d", help="the task to compare on (default block2d)")
    args = ap.parse_args(argv)
    res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if not args.report:
        out = run_all(args.workers, args.task)
        if args.task == "block2d":
            res = {**out, **({"peg": res["peg"]} if "peg" in res else {})}
        else:
            res = {**res, "peg": out}
        RESULTS.write_text(json.dumps(res, indent=1) + "\n")
    write_section(section(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
