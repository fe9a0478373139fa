"""The block's fresh-start target (>= 90 % of 400 fresh starts on 5/5 seeds) through
validation and restarts (RESULTS.md "Robust training").

    python experiments/block_fresh.py validation100     # 5 runs, ~2 min each on one core
    python experiments/block_fresh.py restarts          # 5 runs of 3 candidates, ~4 min each
    python experiments/block_fresh.py report            # the table of block_fresh.json

Both stages train the default of ``es-impedance train block2d`` (robust: K = 5 starts per
sample and iteration at sigma = 0.05 m, CEM std floor 0.02, 100 iterations) with more
validation, through the command's own parser (``command_train_arguments``), seeds 0-4:

* validation100: ``--validation 100``: every iteration's mean scored on 100 validation starts
  instead of 20 (validation draws nothing: the CEM means are the default runs' own);
  runs/block2d_fresh_v100_s<seed>.
* restarts: the same with ``--restarts 3 --screen-iterations 40 --screen-by validation``:
  candidates of seeds S, S + 1000, S + 2000 run 40 iterations, the one whose best validated
  mean scores best on the validation starts (most insertions, then the return) runs on to
  100 (:func:`es_impedance.learn.restarts.train_with_restarts`);
  runs/block2d_fresh_restarts_s<seed> (the candidates under candidates/).

Every run's final and validated means are evaluated as the robust rows are
(``robust.eval_block``): the nominal start, 20 fresh starts (default_rng(2026)), 400 further
fresh starts (default_rng(777)) and the three named starts; none of them is a training or a
validation start (the validation starts come from SeedSequence([seed, 0x7A11])).

Why: with 20 validation starts the kept mean is the best of about 100 noisy estimates, and
many means tie at 20/20 (the default's seed 2: its validated mean inserts from 89.5 % of the
400 while its final mean inserts from 95.5 %); and a CEM walk can stay in a basin where no
mean generalises (seed 0: no mean validated on 100 starts beats its 80.0 %; candidate seed
1002 of the same default: 12 %).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
RUNS = HERE / "runs"
RESULTS = HERE / "block_fresh.json"
SEEDS = (0, 1, 2, 3, 4)
RESTARTS, SCREEN = 3, 40
STAGES = {  # stage -> (run name, command-line options of es-impedance train block2d, restarts)
    "validation100": ("block2d_fresh_v100", ["--validation", "100"], 1),
    "restarts": ("block2d_fresh_restarts", ["--validation", "100"], RESTARTS),
}
LABELS = {"validation100": "default, 100 validation starts",
          "restarts": f"default, 100 validation starts, {RESTARTS} restarts screened {SCREEN} iterations by validation"}


def _run(job: dict) -> dict:
    from robust import eval_block  # experiments/robust.py

    from es_impedance.learn import train
    from es_impedance.learn.cli_train import command_train_arguments
    from es_impedance.learn.restarts import train_with_restarts

    name, options, restarts = STAGES[job["stage"]]
    out = RUNS / f"{name}_s{job['seed']}"
    kwargs = {**command_train_arguments("block2d", options), "threads": job["threads"]}
    t0 = time.perf_counter()
    extra = {}
    if restarts > 1:
        run = train_with_restarts(out, "block2d", job["seed"], restarts=restarts, screen_iterations=SCREEN,
                                  screen_by="validation", **kwargs)
        extra = {"chosen": run.record.chosen,
                 "screen": [[c.screen_success_rate, round(c.screen_score, 1)] for c in run.record.candidates]}
    else:
        train(out, "block2d", job["seed"], **kwargs)
    wall = time.perf_counter() - t0
    return {**job, "run": out.name, "wall_s": round(wall, 1), **extra, "eval": eval_block(out)}


def _pct(e: dict) -> str:
    return f"{100 * e['fresh_large']['success']:.1f} %"


def _default_rows() -> dict:
    """The default runs' figures (robust.py's block2d_robust rows in results.json), by seed."""
    res = json.loads((HERE / "results.json").read_text()).get("robust", {}).get("block", {})
    return {int(n.rsplit("_s", 1)[1]): r for n, r in res.items() if n.startswith("block2d_robust_s")}


def target_bullets() -> list[str]:
    """The fresh-start target lines of RESULTS.md's list "Against the issue's targets"."""
    if not RESULTS.exists():
        return []
    res = json.loads(RESULTS.read_text())
    L = []
    for stage, rows in res.items():
        vals = [r["eval"]["validated"] for r in rows]
        L.append(f"* block, {LABELS[stage]} (`experiments/block_fresh.py {stage}`), validated mean (the "
                 f"deliverable): >= 90 % of the 400 fresh starts on {sum(v['fresh_large']['success'] >= 0.9 for v in vals)}"
                 f"/{len(vals)} seeds ({', '.join(_pct(v) for v in vals)}); >= 90 % of the 20 fresh starts on "
                 f"{sum(v['fresh']['success'] >= 0.9 for v in vals)}/{len(vals)}; nominal start "
                 f"{sum(bool(v['nominal']['success']) for v in vals)}/{len(vals)}.")
    return L


def section() -> list[str]:
    """RESULTS.md lines of these experiments (rendered by robust.py's section)."""
    if not RESULTS.exists():
        return ["", "### Block fresh starts through validation and restarts", "",
                "not run (`python experiments/block_fresh.py validation100`, then `restarts`)"]
    res = json.loads(RESULTS.read_text())
    default = _default_rows()
    L = ["", "### Block fresh starts through validation and restarts (`experiments/block_fresh.py`)", "",
         "The default of `es-impedance train block2d` (robust, K = 5, sigma 0.05 m, 100 iterations) with 100 "
         "validation starts instead of 20 (`--validation 100`), and with restarts screened by validation "
         f"(`--validation 100 --restarts {RESTARTS} --screen-iterations {SCREEN} --screen-by validation`: candidates "
         f"of seeds S, S + 1000, S + 2000 run {SCREEN} iterations, the one whose best validated mean inserts most "
         "often (then the highest return) runs on to 100). The deliverable is the validated mean; \"of 400\": the "
         "success rate on the 400 fresh starts of the table above (default_rng(777)), which no training iteration "
         "and no validation used. The default's columns are the robust rows above (20 validation starts).", "",
         "| seed | default: validated mean, of 400 | 100 validation starts: validated mean (iteration), of 400 | "
         "final mean, of 400 | restarts: screening (validation success, return) r0 / r1 / r2 | chosen | validated "
         "mean (iteration), of 400 | 20 fresh | named | wall s (100 validation starts / restarts) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    v100 = {r["seed"]: r for r in res.get("validation100", [])}
    rest = {r["seed"]: r for r in res.get("restarts", [])}
    for s in SEEDS:
        d = default.get(s)
        a, b = v100.get(s), rest.get(s)
        cells = [_pct(d["validated"]) if d and "validated" in d else "-"]
        cells += ([f"({a['eval']['validated']['iteration']}) {_pct(a['eval']['validated'])}", _pct(a["eval"])]
                  if a else ["-", "-"])
        if b:
            v = b["eval"]["validated"]
            cells += [" / ".join(f"{100 * sr:.0f} %, {ret:.0f}" for sr, ret in b["screen"]), f"r{b['chosen']}",
                      f"({v['iteration']}) {_pct(v)}", f"{v['fresh']['n_success']}/{v['fresh']['n']}",
                      f"{v['named']['n_success']}/3"]
        else:
            cells += ["-"] * 5
        walls = " / ".join(f"{r['wall_s']:.0f}" if r else "-" for r in (a, b))
        L.append(f"| {s} | " + " | ".join(cells) + f" | {walls} |")
    L += ["", *target_bullets(),
          "* Wall: training plus the final evaluation, one run at a time with one rollout thread, while another "
          "experiment used the other core. Cost in episodes per seed: the default 100 x (15 x 5 + 20), 100 "
          f"validation starts 100 x (75 + 100), restarts ({RESTARTS} x {SCREEN} + {100 - SCREEN}) x (75 + 100) "
          "iterations' worth: 1.8x and 3.3x the default's."]
    return L


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=[*STAGES, "report"])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1, help="rollout threads per run")
    args = ap.parse_args(argv)
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if args.stage != "report":
        jobs = [{"stage": args.stage, "seed": s, "threads": args.threads} for s in args.seeds]
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(_run, jobs))
        kept = [r for r in results.get(args.stage, []) if r["seed"] not in args.seeds]
        results[args.stage] = sorted(kept + rows, key=lambda r: r["seed"])
        RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    print("\n".join(section()))


if __name__ == "__main__":
    main()
