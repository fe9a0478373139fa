"""The block's named starts with the geodesic reward and the worst-start score
(RESULTS.md "Robust training").

    python experiments/block_geodesic.py right          # 10 runs, ~3 min on two cores
    python experiments/block_geodesic.py named          # 10 runs, ~8 min
    python experiments/block_geodesic.py curriculum     # 5 runs, ~4 min (after right)
    python experiments/block_geodesic.py successes      # 5 runs, ~4 min
    python experiments/block_geodesic.py restarts       # 5 runs of 3 candidates, ~4 min
    python experiments/block_geodesic.py validated      # the same, every mean validated, ~4 min
    python experiments/block_geodesic.py screened       # the same, candidates screened by validation
    python experiments/block_geodesic.py screened5      # the same with 5 candidates
    python experiments/block_geodesic.py report         # the tables of block_geodesic.json

The paper's reward measures the straight-line distance to the goal. From the right start
(0.9, -0.3) the walls are in the way: the block pressed on the back wall's right face is
0.2 m from the goal by that measure and about 1 m along the shortest way round, so moving
down the face towards the way round lowers the return and CEM stops on the face.
``reward_distance="geodesic"`` (``es-impedance train block2d --reward-distance geodesic``)
puts the length of the shortest path around the walls in the position term instead
(:mod:`es_impedance.envs.geodesic`); physics, observation and success criteria are the same.
On the three named starts a sample's mean return trades one start for the others; the
worst-start score with a success bonus (``--start-score worst --success-bonus 2000``,
:mod:`es_impedance.learn.scores`) ranks by the start it misses instead.

CEM throughout: 45 samples, 9 elites, init std 0.25, 100 iterations, no std floor, no
validation (the paper's CEM with three times the samples), seeds 0-4.

* right: the right start alone (K = 1), each reward: runs/block2d_right_<reward>_s<seed>.
* named: the three named starts (K = 3), geodesic reward, from a fresh initialisation, scored
  by the mean return (runs/block2d_named_geodesic_mean_s<seed>) and by the worst start with
  a success bonus of 2000 (runs/block2d_named_geodesic_worst_s<seed>).
* curriculum: the three named starts, geodesic, worst + bonus, from the final mean of the
  right-start geodesic run of the same seed (``init_from``, init std 0.1):
  runs/block2d_named_geodesic_curriculum_s<seed>.
* successes: the three named starts, geodesic, scored by 2000 per start inserted from plus
  the worst return (``start_score="successes"``), fresh initialisation:
  runs/block2d_named_geodesic_successes_s<seed>.
* restarts: the same with 3 candidate runs screened for 40 iterations, the best run on
  (:func:`es_impedance.learn.restarts.train_with_restarts`):
  runs/block2d_named_geodesic_restarts_s<seed> (the candidates under candidates/).
* validated: the restarts runs with every CEM mean validated on the three named starts
  (``validation=3``; no start noise, so the validation starts are the named starts and the
  validated mean's score is its result on them; validation draws nothing, so the means and
  the chosen candidates are those of restarts): runs/block2d_named_geodesic_validated_s<seed>.
* screened: validated, with the candidates screened by validation (``screen_by="validation"``:
  the candidate whose best mean inserts from most named starts within the screening, then
  the highest return): runs/block2d_named_geodesic_screened_s<seed>.
* screened5: screened with 5 candidates (seeds S, S + 1000, ..., S + 4000; the first three are
  screened's): runs/block2d_named_geodesic_screened5_s<seed>.

Every final mean is rolled out from the three named starts in the task as the paper
defines it (euclidean reward, so the returns of all rows compare) and the result is stored
in block_geodesic.json next to this file.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs"
RESULTS = HERE / "block_geodesic.json"
NAMES = ("default", "upper_left", "right")
NAMED = ",".join(NAMES)
SEEDS = (0, 1, 2, 3, 4)
CEM = dict(num_samples=45, num_elites=9, init_std=0.25)
BONUS = 2000.0
RESTARTS, SCREEN = 3, 40
MORE_RESTARTS = 5  # the screened5 stage


def _run(job: dict) -> dict:
    import numpy as np

    from block_named_search import named_start_scores
    from es_impedance.learn import CEMConfig, train

    from es_impedance.learn.restarts import train_with_restarts

    out = RUNS / f"{job['name']}_s{job['seed']}"
    init_from = job.get("init_from")
    t0 = time.perf_counter()
    kwargs = dict(starts=len(job["start"].split(",")), validation=job.get("validation", 0),
                  task_kwargs=dict(start=job["start"], reward_distance=job["reward"]),
                  cem=CEMConfig(**{**CEM, "init_std": job.get("init_std", CEM["init_std"])}),
                  start_score=job.get("score", "mean"), success_bonus=job.get("bonus", 0.0),
                  **({} if init_from is None else {"init_from": init_from}))
    extra = {}
    if job.get("restarts"):
        run = train_with_restarts(out, "block2d", job["seed"], restarts=job["restarts"],
                                  screen_iterations=job["screen"], iterations=100,
                                  screen_by=job.get("screen_by", "best_return"), **kwargs)
        extra = {"screen_scores": [round(c.screen_score, 1) for c in run.record.candidates],
                 "screen_success": [c.screen_success_rate for c in run.record.candidates],
                 "chosen": run.record.chosen}
    else:
        train(out, "block2d", seed=job["seed"], iterations=100, **kwargs)
    wall = time.perf_counter() - t0
    inserted, depth, returns = named_start_scores(out / "final.safetensors")
    if job.get("validation"):
        validated, _, _ = named_start_scores(out / "validated.safetensors")
        summary = json.loads((out / "summary.json").read_text())
        extra.update(validated_inserted=[bool(s) for s in validated],
                     validated_iteration=summary["validated_mean"]["validation"]["iteration"])
    return _with_best({**job, "run": out.name, "inserted": [bool(s) for s in inserted],
                       "depth_mm": np.round(1000 * depth, 1).tolist(), "returns": np.round(returns, 1).tolist(),
                       "wall_s": round(wall, 1), **extra})


def _with_best(row: dict) -> dict:
    """The row with the named starts the run's best sample (best.safetensors) inserts from."""
    from block_named_search import named_start_scores

    inserted, _, _ = named_start_scores(RUNS / row["run"] / "best.safetensors")
    return {**row, "best_inserted": [bool(s) for s in inserted]}


def _jobs(stage: str) -> list[dict]:
    if stage == "right":
        return [dict(name=f"block2d_right_{reward}", seed=s, start="right", reward=reward)
                for reward in ("euclidean", "geodesic") for s in SEEDS]
    if stage == "named":
        return [dict(name=f"block2d_named_geodesic_{score}", seed=s, start=NAMED, reward="geodesic", score=score,
                     bonus=BONUS if score == "worst" else 0.0) for score in ("mean", "worst") for s in SEEDS]
    if stage in ("successes", "restarts", "validated", "screened", "screened5"):
        more = dict(restarts=MORE_RESTARTS if stage == "screened5" else RESTARTS, screen=SCREEN) \
            if stage != "successes" else {}
        if stage in ("validated", "screened", "screened5"):  # no start noise: the validation starts are the named
            more["validation"] = len(NAMES)                  # starts
        if stage in ("screened", "screened5"):
            more["screen_by"] = "validation"
        return [dict(name=f"block2d_named_geodesic_{stage}", seed=s, start=NAMED, reward="geodesic", score="successes",
                     bonus=BONUS, **more) for s in SEEDS]
    return [dict(name="block2d_named_geodesic_curriculum", seed=s, start=NAMED, reward="geodesic", score="worst",
                 bonus=BONUS, init_std=0.1, init_from=str(RUNS / f"block2d_right_geodesic_s{s}" / "final.safetensors"))
            for s in SEEDS]


def _table(rows: list[dict]) -> list[str]:
    validated = any("validated_inserted" in r for r in rows)
    L = ["| run | trained on | reward | score | final mean inserts from default / upper_left / right | depth mm | "
         "returns | best sample inserts from | " + ("validated mean (iteration) inserts from | " if validated else "")
         + "wall s |",
         "|---|---|---|---|---|---|---|---|---|" + ("---|" if validated else "")]
    for r in rows:
        score = r.get("score", "mean") + (f" + {r['bonus']:.0f} per success" if r.get("bonus") else "")
        if r.get("score") == "successes":
            score = f"{r['bonus']:.0f} per success + worst return"
        start = r["start"] + (" (from the right-start run)" if r.get("init_from") else "")
        if r.get("restarts"):
            start += (f" ({r['restarts']} candidates screened {r['screen']} iterations, scores "
                      f"{' / '.join(_screen_cell(r, k) for k in range(len(r['screen_scores'])))}, ran on "
                      f"r{r['chosen']})")
        L.append(f"| {r['run']} | {start} | {r['reward']} | {score} | "
                 f"{' / '.join('yes' if s else 'no' for s in r['inserted'])} | "
                 f"{' / '.join(f'{d:.0f}' for d in r['depth_mm'])} | {' / '.join(f'{x:.0f}' for x in r['returns'])} | "
                 f"{' / '.join('yes' if s else 'no' for s in r['best_inserted'])} | "
                 + (f"({r['validated_iteration']}) {' / '.join('yes' if s else 'no' for s in r['validated_inserted'])} | "
                    if validated else "") + f"{r['wall_s']:.0f} |")
    return L


def _screen_cell(row: dict, k: int) -> str:
    """Candidate k's screening score: the return, or (screened by validation) the validated
    mean's success rate on the named starts and its return."""
    success = (row.get("screen_success") or [None] * len(row["screen_scores"]))[k]
    score = f"{row['screen_scores'][k]:.0f}"
    return score if success is None else f"{100 * success:.0f} % {score}"


def _count(rows: list[dict], name: str, k: int | None, key: str = "inserted") -> str:
    """"n/m" seeds of run ``name`` whose final mean (key "best_inserted": best sample)
    inserts from start k (or from all three, k = None)."""
    mine = [r for r in rows if r["name"] == name]
    hits = sum(all(r[key]) if k is None else r[key][k] for r in mine)
    return f"{hits}/{len(mine)}"


def target_bullets() -> list[str]:
    """The named-starts target lines of RESULTS.md's list "Against the issue's targets"."""
    if not RESULTS.exists():
        return []
    rest = json.loads(RESULTS.read_text()).get("restarts", [])
    if not rest:
        return []
    name = "block2d_named_geodesic_restarts"
    return [f"* block, three named starts K=3, geodesic reward, successes score, {RESTARTS} restarts "
            f"(`experiments/block_geodesic.py`): the best sample (the deliverable: no start noise, so its score is its "
            f"result on these starts) inserts from all three on {_count(rest, name, None, 'best_inserted')} seeds; the "
            f"final mean on {_count(rest, name, None)}."] + _validated_bullets(json.loads(RESULTS.read_text()))


def _validated_bullets(res: dict) -> list[str]:
    """The target lines of the validated restarts runs, screened by the best sample and by
    validation (none before they ran)."""
    L = []
    for stage, screening in (("validated", "screened by the best sample"), ("screened", "screened by validation"),
                             ("screened5", "screened by validation")):
        if res.get(stage):
            L.append(f"* block, three named starts K=3, geodesic reward, successes score, {res[stage][0]['restarts']} "
                     f"restarts "
                     f"{screening}, every mean validated on the three named starts (`experiments/block_geodesic.py "
                     f"{stage}`): {_outcomes(res[stage], f'block2d_named_geodesic_{stage}')}.")
    return L


def _outcomes(rows: list[dict], name: str) -> str:
    """How many seeds' validated mean, final mean and best sample insert from all three."""
    return (f"the validated mean (validated.safetensors) inserts from all three on "
            f"{_count(rows, name, None, 'validated_inserted')} seeds, the final mean on {_count(rows, name, None)}, "
            f"the best sample on {_count(rows, name, None, 'best_inserted')}")


def section() -> list[str]:
    """RESULTS.md lines of these experiments (rendered by robust.py's section)."""
    if not RESULTS.exists():
        return ["", "### Block named starts with the geodesic reward", "",
                "not run (`python experiments/block_geodesic.py right`, then `named`, `curriculum`)"]
    res = json.loads(RESULTS.read_text())
    L = ["", "### Block named starts with the geodesic reward (`experiments/block_geodesic.py`)", "",
         "CEM with 45 samples, 9 elites, init std 0.25, 100 iterations, no std floor, no validation; the final means "
         "rolled out from the three named starts in the paper's task (euclidean reward: the returns of all rows "
         "compare). `reward_distance=\"geodesic\"` (`--reward-distance geodesic`) puts the length of the shortest path "
         "of the block centre around the walls in the reward's position term; `--start-score worst --success-bonus "
         "2000` scores a sample by its worst start's return plus 2000 for each start it inserts from.", ""]
    right = res.get("right", [])
    if right:
        L += [f"* Right start alone: the final mean inserts from it on {_count(right, 'block2d_right_geodesic', 2)} seeds "
              f"with the geodesic reward and on {_count(right, 'block2d_right_euclidean', 2)} with the paper's.", ]
    named = res.get("named", [])
    if named:
        L += [f"* Three named starts, geodesic reward, fresh initialisation: all three on "
              f"{_count(named, 'block2d_named_geodesic_mean', None)} seeds scored by the mean return, on "
              f"{_count(named, 'block2d_named_geodesic_worst', None)} by the worst start with the bonus "
              f"(right start: {_count(named, 'block2d_named_geodesic_mean', 2)} and "
              f"{_count(named, 'block2d_named_geodesic_worst', 2)}). The best single sample of the run "
              f"(best.safetensors, scored on exactly these three starts: no start noise, so its score is its "
              f"result) inserts from all three on {_count(named, 'block2d_named_geodesic_mean', None, 'best_inserted')} "
              f"and {_count(named, 'block2d_named_geodesic_worst', None, 'best_inserted')} seeds."]
    cur = res.get("curriculum", [])
    if cur:
        L += [f"* Curriculum (the right-start geodesic run's final mean, then the three named starts, worst start with "
              f"the bonus, init std 0.1): all three on {_count(cur, 'block2d_named_geodesic_curriculum', None)} seeds "
              f"(best sample: {_count(cur, 'block2d_named_geodesic_curriculum', None, 'best_inserted')})."]
    if named or cur:
        L += ["* What the misses do (paths printed by rolling the final means out, e.g. the curriculum's seed 1): the "
              "block slides along the walls' left faces at x = 0.3 m and swings across the slot mouth, the 4 mm window "
              "of the block centre at y = -0.1 m, without being caught (default between y = -0.18 and 0.12 m, "
              "upper_left between -0.18 and 0.03 m, sampled every 20 steps); from the right start it comes round (under or "
              "over the walls) from further left, slower, "
              "and enters.",
              "* Wall: per run, two runs at a time on the 2-core machine. The `named` rows ran with the first version "
              "of the distance's visibility test (the same distances, equal on 27,600 random points; about five times "
              "slower), which inflates their wall times."]
    succ, rest = res.get("successes", []), res.get("restarts", [])
    if succ:
        L += [f"* Scored by the successes first (`--start-score successes --success-bonus 2000`: 2000 per start "
              f"inserted from plus the worst start's return; with `worst` a start that is lost is not seen while "
              f"another failed start's return is lower), fresh initialisation: all three on "
              f"{_count(succ, 'block2d_named_geodesic_successes', None)} seeds (best sample: "
              f"{_count(succ, 'block2d_named_geodesic_successes', None, 'best_inserted')}). The way round that the "
              "right start learns is set in the first iterations by the initial policy's field: the seeds whose "
              "initial field slides the block up the back wall's face learn the way over the top, and from that "
              "field the block passes the slot mouth too fast from default and upper_left (seeds 1 and 3; the "
              "others go down the face and under the walls)."]
    if rest:
        chosen = ", ".join(f"seed {r['seed']}: r{r['chosen']}" for r in rest)
        L += [f"* With restarts (`--restarts {RESTARTS} --screen-iterations {SCREEN}`, "
              f"es_impedance.learn.restarts: {RESTARTS} candidate runs, seeds S, S + 1000, S + 2000, screened "
              f"{SCREEN} iterations, the one with the best score run on to 100; {chosen}): the best sample inserts "
              f"from all three on {_count(rest, 'block2d_named_geodesic_restarts', None, 'best_inserted')} seeds, "
              f"the final mean on {_count(rest, 'block2d_named_geodesic_restarts', None)}. With no start noise a "
              "sample's score is its result on exactly these three starts, so best.safetensors is the deliverable "
              "for the named-starts target. Cost: 3 x 40 + 60 = 180 iterations per seed."]
    val = res.get("validated", [])
    if val:
        iters = ", ".join(f"seed {r['seed']}: {r['validated_iteration']}" for r in val)
        L += [f"* Validated (`block_geodesic.py validated`): the restarts runs again, with every CEM mean (and the "
              f"final one) scored on the three named starts, the training's validation (`--validation 3`: no start "
              f"noise, so the validation starts are the named starts themselves and the validated mean's score is its "
              f"result there; validation draws nothing, so the CEM means and the choice of candidate are those of the "
              f"restarts rows; the validated mean has the most insertions, then the highest return; its "
              f"iterations {iters}): {_outcomes(val, 'block2d_named_geodesic_validated')}."]
    for stage in ("screened", "screened5"):
        scr = res.get(stage, [])
        if scr:
            L += [f"* Screened by validation (`block_geodesic.py {stage}`, `--screen-by validation`, "
                  f"{scr[0]['restarts']} candidates): the validated runs with the candidate chosen by its best "
                  f"validated mean within the {SCREEN} screening iterations (most named starts inserted from, then "
                  f"the return) instead of its best sample's score; "
                  + ", ".join(f"seed {r['seed']}: r{r['chosen']}" for r in scr)
                  + f": {_outcomes(scr, f'block2d_named_geodesic_{stage}')}."]
    for stage in ("right", "named", "curriculum", "successes", "restarts", "validated", "screened", "screened5"):
        if stage in res:
            L += ["", *_table(res[stage])]
    return L


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=["right", "named", "curriculum", "successes", "restarts", "validated", "screened", "screened5",
                                          "report"])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if args.stage != "report":
        with ProcessPoolExecutor(args.workers) as pool:
            results[args.stage] = list(pool.map(_run, _jobs(args.stage)))
        RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    print("\n".join(section()))


if __name__ == "__main__":
    main()
