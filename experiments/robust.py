"""Robust CEM experiments: training over start distributions, next to the paper's
single-start setting, and the generalisation of both.

    python experiments/robust.py --stages train eval report     # everything (hours on 2 cores)
    python experiments/robust.py --stages eval report           # evaluate existing runs

Stages (runs in experiments/runs/<name>_s<seed>/, a run with a summary.json is reused):

* train:  ``es_impedance.learn.train`` with the defaults of ``es-impedance train``:
          block2d_robust (K = 5 starts per sample and iteration, sigma = 0.05 m per axis,
          CEM std floor 0.02, 20 validation starts), block2d_named (the three named starts,
          no noise: K = 3, each once; validated on those three),
          peg_robust (K = 3, sigma = 0.05 rad per joint, floor 0.02, --peg-iterations).
* eval:   the FINAL CEM means of the paper runs (<task>_es_s*, from run_all.py) and of the
          robust runs, and the VALIDATED means (the deliverable of a run with validation:
          block training's default) on starts no training iteration used:
          block: the nominal start, 20 starts at sigma = 0.05 m (numpy default_rng(2026),
          the same starts for every policy), the three named starts;
          peg: initial joint noise sigma in {0, 0.02, 0.04, 0.05, 0.1} rad, 20 trials each
          (default_rng(2026 + 1000 sigma)), on our scene and on the paper's physical hole
          (``es_impedance.envs.peg.PHYSICAL_HOLE``: round, 1 mm clearance, friction 0.3).
* report: stores everything in results.json ("robust"); ``run_all.py --stages report``
          renders it into RESULTS.md (:func:`section`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from es_impedance.envs.peg_scene import PHYSICAL_HOLE

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs"
RESULTS_JSON = HERE / "results.json"
SIGMAS = (0.0, 0.02, 0.04, 0.05, 0.1)
BLOCK_SIGMA, N_FRESH, EVAL_SEED = 0.05, 20, 2026
N_LARGE, LARGE_SEED = 400, 777  # a larger fresh sample for the block's success rates (default_rng(777))
PAPER_PEG = {0.02: "100 %", 0.04: "80 %", 0.05: "60 %", 0.1: "33.3 %"}
TARGET_PEG = {0.02: "100 %", 0.04: "95 %", 0.05: "90 %", 0.1: "80 %"}

#: peg run kinds in the tables: name prefix -> label
PEG_KINDS = (("peg_es", "paper"), ("peg_robust", "robust K=3, sigma 0.05, floor 0.02"),
             ("peg_robust_k4_floor02", "robust K=4, sigma 0.1, floor 0.02"),
             ("peg_robust_k4", "robust K=4, sigma 0.1, floor 0.05"),
             ("peg_physical", "robust K=4, sigma 0.1, floor 0.05, trained in the physical hole"))

#: block run kinds in the tables: name prefix -> label
BLOCK_KINDS = (("block2d_es", "paper"), ("block2d_robust", "robust K=5, sigma 0.05"),
               ("block2d_named", "three named starts K=3"),
               ("block2d_named_warm", "three named starts K=3, warm start from a distilled law"))

CONFIGS = {  # name -> (task, train kwargs; "init_std" / "iterations": CEM settings other than the task default)
    # validation: every iteration's mean scored on 20 validation starts, the best delivered (the CLI default)
    "block2d_robust": ("block2d", {"starts": 5, "task_kwargs": {"start_noise": 0.05}, "min_std": 0.02, "validation": 20}),
    # exact starts, each once: K = 3 runs the same CEM as the former K = 6 (each start twice) at half the cost
    "block2d_named": ("block2d", {"starts": 3, "task_kwargs": {"start": "default,upper_left,right"}, "min_std": 0.02,
                                  "validation": 20}),
    "peg_robust": ("peg", {"starts": 3, "task_kwargs": {"initial_joint_noise": 0.05}, "min_std": 0.02}),
    "peg_robust_k4_floor02": ("peg", {"starts": 4, "task_kwargs": {"initial_joint_noise": 0.1}, "min_std": 0.02}),
    # the peg default: validated every 5th iteration on 20 starts in each hole (ours and the paper's physical one)
    "peg_robust_k4": ("peg", {"starts": 4, "task_kwargs": {"initial_joint_noise": 0.1}, "min_std": 0.05,
                              "validation": 20, "validation_every": 5,
                              "validation_scenes": [{"initial_joint_noise": 0.1},
                                                    {"initial_joint_noise": 0.1, **PHYSICAL_HOLE}]}),
    "peg_physical": ("peg", {"starts": 4, "task_kwargs": {"initial_joint_noise": 0.1, **PHYSICAL_HOLE}, "min_std": 0.05}),
}


#: why the block targets are missed (numbers: experiments/block_right_start.py and the issue-13 notes)
BLOCK_NOTES = [
    "Why the final means miss the block targets, and why the named starts are missed without the geodesic reward "
    "and restarts, the next subsection "
    "(`python experiments/block_right_start.py` prints the numbers):",
    "",
    "* The learned field depends on the direction only. Psi is an ICNN without biases (smooth ReLU), so beyond the "
    "smoothing scale Psi(2e) = 2 Psi(e) and -grad Psi is a function of the direction of e from the goal (named-start "
    "policy, seed 0: grad Psi(e) = grad Psi(2e) = (1.594, -3.311) N at e = (0.2, -0.3) m); S is diagonal and small "
    "after training (0.001-0.9 N/m).",
    "* Right start (0.9, -0.3): the block reaches the back wall's right face (block centre x = 0.6 m, directions -56 to "
    "+56 deg from the goal) and, the contact being frictionless, slides along it to where the force's y-component "
    "changes sign: up below about -5 deg, down above, so it rests at y = -0.09 m, 0.2 m from the goal. Going around "
    "below needs the opposite sign over the whole lower face down to the corner direction (-56 deg), then a leftward "
    "force under the walls (-56 to -108 deg): a field only the right start visits. A partial change moves the resting "
    "point down the face, away from the goal, and lowers the return; only the complete one pays. Random ES policies "
    "(300 per init std 0.25/0.5/1/2 around fresh initialisations) insert from the right start 0 of 1200 times "
    "(default start 34, upper-left 116); CEM from the right start alone (init std 0.25 and 0.5, 100-150 iterations, "
    "population 15 and 30), with noise around the named starts (sigma 0.05, 0.1), with an extra start below the "
    "corner (0.9, -0.45), and a curriculum moving the start up from (0.9, -0.45) all ended on the face (all with the "
    "paper's euclidean reward, the cause: with the geodesic reward of the next subsection the right start alone is "
    "learnt). So did CEM "
    "on the three named starts with ten times the population (150 samples, 15 elites, init std 0.5, 100 iterations, "
    "seed 0: default and upper_left inserted with returns -1908 and -1023, right on the face at -3627) and with an "
    "ICNN with biases (seed 0, 100 iterations: none of the three). The return does not stand in the way: the "
    "warm-started policies below that insert from the right start score -3160 to -3250 there, the policies on the "
    "face -3622 to -3666; what is missing is a slope from the face to them (`python experiments/block_named_search.py "
    "population|bias`).",
    "* The policy class can do it: u = -grad Psi(e) - d v with the convex smooth-max potential Psi(e) = "
    "tau logsumexp(G e / tau) of four force pieces (G, tau, d in the script; passive, minimum 3 mm from the goal) "
    "inserts from the right start in the same MuJoCo scene, 48.6 mm deep, by sliding down the face past the corner "
    "and going under the walls. It does not insert from the other two starts: a single law for all three is a "
    "search problem that CEM with 15 samples per iteration over 559 parameters does not solve.",
    "* Fresh starts: the misses of the robust runs end pressed on the lower wall's left face 10-95 mm below the "
    "slot mouth, or under the lower wall. The block enters the 2 mm-clearance slot only if the force's y-component "
    "changes sign within about 1 deg of the slot axis on that face (2 mm at 0.1 m); in the misses it lies 6-43 deg "
    "below the axis, and starts that arrive slowly (left of the nominal start) stop there. The success rate on 20 fresh starts varies "
    "from seed to seed (the CEM mean keeps moving: its own success on the iteration's 5 starts swings between 0 and 5 "
    "until the last iteration). Tried on 5 seeds each (fresh starts inserted of 20): the defaults 16/20/20/18/20; "
    "init std 0.5 17/18/20/20/20; 150 iterations 18/19/15/19/9; init std 0.5 and 6 elites 20/17/20/11; "
    "on seed 0 only: K = 10 17, 200 iterations 18, std floor 0.05 11, 0.01 13, population 30 (6 elites) 15, "
    "training sigma 0.07 11, 6 elites 8, S initialised at 1 N/m (init std 0.5) 8, training from default and upper_left (sigma 0.05) 20 "
    "(seeds 1-3: 16, 0, 14). None of these final means meets >= 90 % on 5/5 seeds. What does: validation "
    "(`--validation 20`, now the block default): the same CEM runs (validation changes no draw: the final means "
    "above are reproduced exactly) also score each iteration's mean on 20 validation starts and deliver the best; "
    "those validated means insert from 18, 20, 18, 20, 20 of the 20 fresh starts (seeds 0-4; chosen at iterations "
    "17, 94, 97, 96, 28), so the fresh-start target is met on 5/5 seeds by the deliverable. On 400 further fresh "
    "starts the validated means insert 80.0, 94.2, 89.5, 95.2, 98.2 % (the final means 75.0, 86.8, 95.5, 85.0, "
    "87.0 %): validation raises the rate on 4 of 5 seeds, but the rate itself is >= 90 % on 3/5 (seed 0's CEM walk "
    "never passes a mean much better than 80 %; 50 validation starts instead of 20 picked its final mean). "
    "Validation does not help "
    "the named starts: no mean of any run inserts from the right start.",
    "* Named starts through a warm start (`python experiments/block_named_warm.py`, the "
    "`three named starts K=3, warm start` rows): a six-piece smooth-max convex law that inserts from all three "
    "named starts (100 / 75 / 100 mm) was found by a CEM over that 14-parameter family with a shaped score (return, "
    "per-start success bonus, slot capture, face penalty; with the return alone it fell back to the face). Distilled "
    "into the task's ES policy by least squares it inserts from all three (100 / 86 / 100 mm); CEM fine-tuning on the "
    "three named starts from it (`--init-from`, init std 0.01, 100 iterations) keeps all three on seeds 0, 3, 4 and "
    "loses upper_left on seeds 1 and 2 (larger init stds lose the right start too). The solution is fragile: 1 % "
    "relative noise on the law keeps all three in 33 of 100 draws, and the fine-tuned policies insert from 0 of the "
    "20 fresh starts around the nominal one (sigma 5 cm). So the class holds a law for all three, CEM keeps it from a distilled warm start on 3/5 "
    "seeds, and finds it from a random start on 0/5 with the paper's reward (with the geodesic reward and the "
    "worst-start score: the next subsection).",
]


def _load() -> dict:
    return json.loads(RESULTS_JSON.read_text()) if RESULTS_JSON.exists() else {}


def _store(key: str, value) -> None:
    res = _load()
    res[key] = value
    RESULTS_JSON.write_text(json.dumps(res, indent=1) + "\n")


def stage_train(a) -> None:
    from es_impedance.learn import CEMConfig, train
    from es_impedance.learn.tasks import default_init_std

    for name in a.configs:
        task, kw = CONFIGS[name]
        iterations = a.peg_iterations if task == "peg" else a.iterations
        for s in a.seeds:
            out = RUNS / f"{name}_s{s}"
            if (out / "summary.json").exists():
                continue
            cem = CEMConfig(init_std=kw.get("init_std", default_init_std(task)), iterations=kw.get("iterations", iterations),
                            min_std=kw["min_std"])
            t0 = time.perf_counter()
            train(out, task, s, cem=cem, task_kwargs=kw["task_kwargs"], starts=kw["starts"], threads=a.threads,
                  validation=kw.get("validation", 0), validation_every=kw.get("validation_every", 1),
                  validation_scenes=kw.get("validation_scenes"))
            print(f"{name} seed {s}: {time.perf_counter() - t0:.0f} s", flush=True)


def _final(path: Path, checkpoint: str = "final"):
    import es_impedance as es

    return es.load_policy(path / f"{checkpoint}.safetensors")


def _rate(env, policy, starts) -> dict:
    from es_impedance.envs.rollout import prepare_population, rollout_starts

    pop = prepare_population(policy, policy.get_params(), env.dim, "eval")
    res = rollout_starts(env, pop, starts, threads=2)
    return {"n": int(starts.shape[0]), "success": float(res.success.mean()), "n_success": int(res.success.sum()),
            "success_distance": float(res.success_distance.mean()), "mean_return": float(res.returns.mean()),
            "mean_max_depth_mm": float(1e3 * res.max_depth.mean())}


def eval_block(path: Path) -> dict:
    from es_impedance.envs.block2d import Block2DInsertion

    env = Block2DInsertion(start_noise=BLOCK_SIGMA)
    fresh = env.draw_starts(np.random.default_rng(EVAL_SEED), N_FRESH)
    large = env.draw_starts(np.random.default_rng(LARGE_SEED), N_LARGE)
    named = Block2DInsertion(start="default,upper_left,right").nominal_starts()

    def rates(policy):
        return {"nominal": _rate(env, policy, env.nominal_starts()), "fresh": _rate(env, policy, fresh),
                "fresh_large": _rate(env, policy, large), "named": _rate(env, policy, named)}

    out = rates(_final(path))
    if (path / "validated.safetensors").exists():
        out["validated"] = rates(_final(path, "validated"))
        out["validated"]["iteration"] = _summary(path.name)["validated_mean"]["validation"]["iteration"]
    return out


def eval_peg(path: Path, trials: int) -> dict:
    from es_impedance.envs.peg import PHYSICAL_HOLE, PegInHole

    def rates(policy):
        out = {}
        for scene, kw in (("ours", {}), ("physical_hole", PHYSICAL_HOLE)):
            env = PegInHole(**kw)
            rows = []
            for sigma in SIGMAS:
                draw = PegInHole(**kw, initial_joint_noise=sigma) if sigma else env
                starts = draw.draw_starts(np.random.default_rng(EVAL_SEED + int(round(1000 * sigma))), trials if sigma else 1)
                rows.append({"sigma": sigma, **_rate(env, policy, starts)})
            out[scene] = rows
        return out

    out = rates(_final(path))
    if (path / "validated.safetensors").exists():
        out["validated"] = rates(_final(path, "validated"))
        out["validated"]["iteration"] = _summary(path.name)["validated_mean"]["validation"]["iteration"]
    return out


def stage_eval(a) -> None:
    res = _load().get("robust", {})
    res.setdefault("block", {})
    res.setdefault("peg", {})
    for path in sorted(RUNS.glob("block2d_*_s*")):
        kind = path.name.rsplit("_s", 1)[0]
        if path.name in res["block"] and not a.force:
            continue
        if kind in dict(BLOCK_KINDS) and (path / "final.safetensors").exists():
            res["block"][path.name] = eval_block(path)
            _store("robust", {**res, "settings": _settings(a)})
            print(path.name, res["block"][path.name]["fresh"], flush=True)
    for path in sorted(RUNS.glob("peg_*_s*")):
        kind = path.name.rsplit("_s", 1)[0]
        if path.name in res["peg"] and not a.force:
            continue
        if kind in dict(PEG_KINDS) and (path / "final.safetensors").exists():
            t0 = time.perf_counter()
            res["peg"][path.name] = eval_peg(path, a.trials)
            _store("robust", {**res, "settings": _settings(a)})
            print(path.name, [r["success"] for r in res["peg"][path.name]["ours"]], f"{time.perf_counter() - t0:.0f} s",
                  flush=True)
    _store("robust", {**res, "settings": _settings(a)})


def _settings(a) -> dict:
    return {"block_sigma": BLOCK_SIGMA, "n_fresh": N_FRESH, "eval_seed": EVAL_SEED, "peg_trials": a.trials}


def _summary(name: str) -> dict | None:
    f = RUNS / name / "summary.json"
    return json.loads(f.read_text()) if f.exists() else None


def _runs(res_part: dict, kind: str) -> list[str]:
    return sorted(k for k in res_part if k.rsplit("_s", 1)[0] == kind)


def section(results: dict) -> list[str]:
    """RESULTS.md lines of the robust experiments (rendered by run_all.py's report)."""
    rob = results.get("robust")
    L = ["", "## Robust training next to the paper's setting", ""]
    if not rob:
        return L + ["not run (`python experiments/robust.py --stages train eval`)"]
    st = rob["settings"]
    L += ["CEM means (the deliverables; `best.safetensors` is the best single sample on its own "
          "iteration's starts) evaluated on starts no training iteration used. Paper setting = "
          "`es-impedance train --paper` (runs/<task>_es_s*, one nominal start); robust = the defaults of "
          "`es-impedance train` (block: K = 5 starts per sample and iteration, sigma = 0.05 m, CEM std floor 0.02, "
          "20 validation starts; "
          "peg: K = 4, sigma = 0.1 rad, floor 0.05, 80 iterations, the means of every 5th iteration validated on 20 "
          "starts in each hole, ours and the paper's physical one: the `peg_robust_k4` rows, final and validated "
          "means; common random numbers). "
          "The other peg rows are the settings tried before (K = 3, sigma = 0.05, floor 0.02: the former default) and "
          "the same robust setting trained in the paper's physical hole (`--hole physical`). Wall: training time "
          "per run on the 2-core machine shared with other runs (inflated, compare within this table only).",
          "", f"### Block ({st['n_fresh']} fresh starts at sigma = {st['block_sigma']} m, numpy default_rng({st['eval_seed']}))", "",
          "Final mean = the last CEM mean (`final.safetensors`); validated mean = the CEM mean of the iteration "
          "that scored best on the run's 20 validation starts (`validated.safetensors`, the deliverable of a run "
          "with validation, the default of block training; its validation starts are drawn apart from the "
          "training starts and from the fresh starts of this table), with that iteration.", "",
          f"The \"of {N_LARGE}\" columns: the success rate on {N_LARGE} further fresh starts (default_rng({LARGE_SEED})), "
          "a closer estimate of the rate the 20 starts sample.", "",
          f"| setting | seed | final mean: nominal start | fresh starts inserted | of {N_LARGE} | three named starts | "
          f"validated mean (iteration): nominal start | fresh starts inserted | of {N_LARGE} | three named starts | wall s |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for kind, label in BLOCK_KINDS:
        for name in _runs(rob["block"], kind):
            r, summ = rob["block"][name], _summary(name) or {}
            def large(e):
                return f"{100 * e['fresh_large']['success']:.1f} %" if "fresh_large" in e else "-"

            cells = [f"{'yes' if r['nominal']['success'] else 'no'}", f"{r['fresh']['n_success']}/{r['fresh']['n']}",
                     large(r), f"{r['named']['n_success']}/3"]
            v = r.get("validated")
            cells += ([f"{'yes' if v['nominal']['success'] else 'no'} ({v['iteration']})",
                       f"{v['fresh']['n_success']}/{v['fresh']['n']}", large(v), f"{v['named']['n_success']}/3"]
                      if v else ["-"] * 4)
            L.append(f"| {label} | {name.rsplit('_s', 1)[1]} | " + " | ".join(cells) +
                     f" | {summ.get('elapsed_s', float('nan')):.0f} |")
    L += ["", "Against the issue's targets (from the tables here):", ""]
    for kind, label in BLOCK_KINDS:
        label = f"block, {label}"
        names = _runs(rob["block"], kind)
        if names:
            nom = int(sum(rob["block"][n]["nominal"]["success"] for n in names))
            ge90 = sum(rob["block"][n]["fresh"]["success"] >= 0.9 for n in names)
            all3 = sum(rob["block"][n]["named"]["n_success"] == 3 for n in names)
            L.append(f"* {label}, final mean: nominal start {nom}/{len(names)} seeds; >= 90 % of the fresh starts on "
                     f"{ge90}/{len(names)} seeds; all three named starts on {all3}/{len(names)} seeds.")
            vals = [rob["block"][n]["validated"] for n in names if "validated" in rob["block"][n]]
            if vals:
                L.append(f"* {label}, validated mean (the deliverable): nominal start "
                         f"{sum(bool(v['nominal']['success']) for v in vals)}/{len(vals)} seeds; >= 90 % of the fresh "
                         f"starts on {sum(v['fresh']['success'] >= 0.9 for v in vals)}/{len(vals)} seeds; all three "
                         f"named starts on {sum(v['named']['n_success'] == 3 for v in vals)}/{len(vals)} seeds.")
    from block_fresh import target_bullets as fresh_bullets  # experiments/block_fresh.py
    from block_geodesic import target_bullets  # experiments/block_geodesic.py

    L += fresh_bullets() + target_bullets()

    def peg_bullet(label: str, evals: list) -> str:
        ins = sum(e["ours"][0]["success"] == 1.0 for e in evals)
        met = {scene: sum(all(r["success"] >= float(TARGET_PEG[r["sigma"]].rstrip(" %")) / 100 for r in e[scene][1:])
                          for e in evals) for scene in ("ours", "physical_hole")}
        both = sum(all(r["success"] >= float(TARGET_PEG[r["sigma"]].rstrip(" %")) / 100
                       for scene in ("ours", "physical_hole") for r in e[scene][1:]) for e in evals)
        return (f"* peg, {label}: inserts from the nominal start on {ins}/{len(evals)} seeds; meets the "
                f"generalisation target on our scene on {met['ours']}/{len(evals)} seeds, in the physical hole on "
                f"{met['physical_hole']}/{len(evals)} seeds, in both on {both}/{len(evals)} seeds.")

    for kind, label in PEG_KINDS:
        names = _runs(rob["peg"], kind)
        if names:
            L.append(peg_bullet(f"{label}, final mean", [rob["peg"][n] for n in names]))
            vals = [rob["peg"][n]["validated"] for n in names if "validated" in rob["peg"][n]]
            if vals:
                L.append(peg_bullet(f"{label}, validated mean (the deliverable)", vals))
    if _runs(rob["block"], "block2d_named"):
        L += ["", *BLOCK_NOTES]
        from block_geodesic import section as geodesic_section  # experiments/block_geodesic.py

        L += geodesic_section()
        from block_fresh import section as fresh_section  # experiments/block_fresh.py

        L += fresh_section()
    for scene, title in (("ours", "our scene (square hole, 2 mm clearance, frictionless)"),
                         ("physical_hole", "the paper's physical hole (round, 1 mm clearance, friction 0.3)")):
        L += ["", f"### Peg generalisation, {title}: success (depth >= 35 mm) over {st['peg_trials']} trials per sigma", "",
              "| setting | seed | sigma 0 | 0.02 | 0.04 | 0.05 | 0.1 rad | wall s |", "|---|---|---|---|---|---|---|---|"]
        for kind, label in PEG_KINDS:
            for name in _runs(rob["peg"], kind):
                summ = _summary(name) or {}
                run = rob["peg"][name]
                for which, ev in (("", run), ("validated", run.get("validated"))):
                    if ev is None:
                        continue
                    tag = f"{label}, validated mean (iteration {ev['iteration']})" if which else label
                    L.append(f"| {tag} | {name.rsplit('_s', 1)[1]} | "
                             + " | ".join(f"{100 * r['success']:.0f} %" for r in ev[scene])
                             + f" | {summ.get('elapsed_s', float('nan')):.0f} |")
        L.append("| paper's table (physical robot) | | - | " + " | ".join(PAPER_PEG[s] for s in SIGMAS[1:]) + " | |")
        L.append("| target | | - | " + " | ".join(TARGET_PEG[s] for s in SIGMAS[1:]) + " | |")
    return L


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", nargs="+", default=["train", "eval", "report"], choices=["train", "eval", "report"])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--peg-iterations", type=int, default=80)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--force", action="store_true", help="re-evaluate runs already in results.json")
    a = ap.parse_args(argv)
    if "train" in a.stages:
        stage_train(a)
    if "eval" in a.stages:
        stage_eval(a)
    if "report" in a.stages:
        subprocess_report()


def subprocess_report() -> None:
    import subprocess

    subprocess.run([sys.executable, str(HERE / "run_all.py"), "--stages", "report"], check=True)


if __name__ == "__main__":
    main()
