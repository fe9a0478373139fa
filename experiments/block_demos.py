"""Demonstration warm start + RL on the block: a scripted waypoint controller
demonstrates, an ES policy is fitted to a handful of its demonstrations, CEM refines it;
against CEM from scratch with the same seeds.

    python experiments/block_demos.py                        # seeds 0-4 (about 25 min on 2 shared cores)
    python experiments/block_demos.py --seeds 0 --iterations 20 --out out/block_demos_quick   # smoke run
    python experiments/block_demos.py --report               # the RESULTS.md section from block_demos.json

1. Demonstrations. The scripted controller (:func:`scripted_episode`) drives the block
   (es_impedance/Block2DInsertion-v0's scene: MuJoCo, +-5 N per axis) through three
   waypoints: to (0.26, -0.42) m, just left of and below the lower slot wall's corner, up the
   lane x = 0.26 m to the slot's axis y = -0.1 m, then right into the slot (the goal);
   u = clip(40 (w - p) - 8 v, +-5 N), the next waypoint once within 6 cm. Every leg has a
   component towards the goal, which a convex potential needs (its force always has one);
   a "left-first" variant (left to x = 0.22 m at the start's height, then up and in: its
   first leg is perpendicular to the goal direction) inserts as well, and its fit is
   reported next to it. It is tried from
   the 21 starts of :data:`GRID` (x 0.25-0.55 m, y -0.8 to -0.6 m, 5 and 10 cm apart:
   the fresh-start distribution N((0.4, -0.7), 0.05^2 I) out to 3 and 2 sigma), recording
   states and commanded forces at 100 Hz.
2. Fit. ``fit_demonstrations`` with method "regression" on the recorded forces (the
   block's dynamics have joint damping, armature and contacts: the force is what the
   demonstrator commanded, so it is fitted directly; no rollout through MuJoCo), the block
   task's architecture (ICNN (16, 16), damping (8, 8)); the fit uses :data:`DEMO_STARTS`
   (the nominal start and the four corners of the central 10 x 20 cm, 5 demonstrations).
   Certified (PROVED), written to OUT/fit.safetensors.
3. CEM. ``es_impedance.learn.train`` with the defaults of ``es-impedance train block2d``
   (K = 5 starts per sample and iteration, start noise 0.05 m, CEM std floor 0.02, 20
   validation starts), 100 iterations, seeds 0-4: from scratch (init std 0.25, the
   default) and warm-started from the fit (``init_from``, init std ``--warm-std``, 0.05).
   Every ``--every`` iterations the CEM mean is scored on the 400 fresh starts of
   experiments/RESULTS.md (default_rng(777), sigma 0.05 m; a test set no iteration and no
   validation draws); the target is >= 90 % of them. Episodes count the training episodes:
   per iteration (15 samples + the mean) x 5 starts + 20 validation episodes = 100, plus
   the demonstrations for the warm start.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS_JSON = HERE / "block_demos.json"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from report_sections import replace_section  # noqa: E402

REPORT = HERE / "RESULTS.md"
BEGIN, END = "<!-- block-demos:begin -->", "<!-- block-demos:end -->"

GRID = np.array([(x, y) for y in (-0.8, -0.7, -0.6) for x in (0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55)])
DEMO_STARTS = np.array([(0.4, -0.7), (0.35, -0.8), (0.45, -0.8), (0.35, -0.6), (0.45, -0.6)])
LANE_X, CORNER_Y, KP, KD, SWITCH = 0.26, -0.42, 40.0, 8.0, 0.06
LANE_X_LEFT_FIRST = 0.22
N_FRESH, FRESH_SEED, SIGMA, TARGET = 400, 777, 0.05, 0.90
SAMPLES, STARTS, VALIDATION = 15, 5, 20
#: the fit: regression of the commanded forces; the model's mass, joint damping and force limit are the scene's
FIT_KWARGS = dict(method="regression", regression_steps=1000, mass=1.04, plant_damping=1.0, force_limit=5.0)
EPISODES_PER_ITERATION = (SAMPLES + 1) * STARTS + VALIDATION


def waypoints(env, start, demonstrator: str = "corner"):
    """The waypoints (m) of a demonstrator: "corner" (the default) to the lane x = LANE_X just
    below the lower wall's corner, up the lane to the slot's axis, into the slot; "left-first"
    left at the start's height to the lane first (a leg perpendicular to the goal direction)."""
    goal = env.goal
    first = np.array([LANE_X, CORNER_Y]) if demonstrator == "corner" else np.array([LANE_X_LEFT_FIRST, start[1]])
    lane = first[0]
    return [first, np.array([lane, goal[1]]), goal.copy()]


def scripted_episode(env, start, demonstrator: str = "corner"):
    """One episode of the waypoint controller from ``start`` (m): (Demonstration, info)."""
    from es_impedance.learn.demonstrations import Demonstration

    obs, info = env.reset(options={"start": np.asarray(start, dtype=float)})
    goal = env.goal
    ways = waypoints(env, start, demonstrator)
    k = 0
    pos, vel, force = [], [], []
    for _ in range(env.horizon):
        p, v = obs[:2] + goal, obs[2:]
        while k < len(ways) - 1 and np.linalg.norm(ways[k] - p) < SWITCH:
            k += 1
        u = np.clip(KP * (ways[k] - p) - KD * v, -env.force_limit, env.force_limit)
        pos.append(p)
        vel.append(v.copy())
        force.append(u)
        obs, _, _, _, info = env.step(u)
    t = env.config.timestep * env.config.frame_skip * np.arange(len(pos))
    vel = np.array(vel)
    demo = Demonstration(t, np.array(pos), vel, np.gradient(vel, t, axis=0), np.array(force),
                         name=f"scripted({start[0]:.2f}, {start[1]:.2f})")
    return demo, info


def fresh_starts() -> np.ndarray:
    """The 400 fresh starts (m): N((0.4, -0.7), SIGMA^2 I) with default_rng(FRESH_SEED), as in
    experiments/robust.py's "of 400" columns (clipped to the joints, redrawn off the walls)."""
    from es_impedance.envs.block2d import Block2DInsertion

    return Block2DInsertion(start_noise=SIGMA).draw_starts(np.random.default_rng(FRESH_SEED), N_FRESH)


def fresh_success(env, policy, theta, starts) -> float:
    from es_impedance.envs.rollout import prepare_population, rollout_starts

    res = rollout_starts(env, prepare_population(policy, np.asarray(theta)[None], 2, "eval"), starts, threads=2)
    return float(res.success.mean())


def named_success(policy, theta) -> list[bool]:
    from es_impedance.envs.block2d import Block2DInsertion
    from es_impedance.envs.rollout import prepare_population, rollout_starts

    env = Block2DInsertion(start="default,upper_left,right")
    res = rollout_starts(env, prepare_population(policy, np.asarray(theta)[None], 2, "eval"), env.nominal_starts())
    return [bool(s) for s in res.success]


def stage_demos(out: Path) -> dict:
    import verify

    import es_impedance as es
    from es_impedance.envs.block2d import Block2DInsertion
    from es_impedance.learn.demonstrations import FitConfig, fit_demonstrations
    from es_impedance.learn.tasks import make_policy

    FIT = FitConfig(**FIT_KWARGS)
    env = Block2DInsertion()
    trials = [scripted_episode(env, s) for s in GRID]
    inserted = [bool(info["success"]) for _, info in trials]
    depth = [float(info["max_insertion_depth"]) for _, info in trials]
    print(f"1. scripted controller: inserted from {sum(inserted)}/{len(GRID)} grid starts "
          f"(depth {1e3 * min(depth):.0f}-{1e3 * max(depth):.0f} mm)", flush=True)
    demos = [scripted_episode(env, s)[0] for s in DEMO_STARTS]
    t0 = time.perf_counter()
    fit = fit_demonstrations(demos, FIT, goal=env.goal)
    wall = time.perf_counter() - t0
    cert = verify.certify(fit.policy, seed=0)
    out.mkdir(parents=True, exist_ok=True)
    es.save_policy(fit.policy, out / "fit.safetensors")
    assert fit.policy.config() == make_policy("block2d", 0).config()  # --init-from takes it
    fresh = fresh_starts()
    rate = fresh_success(env, fit.policy, fit.policy.get_params(), fresh)
    named = named_success(fit.policy, fit.policy.get_params())
    print(f"2. fit on {len(demos)} demonstrations ({wall:.0f} s, regression loss {fit.regression_loss:.3f}): "
          f"certificate {'PROVED' if cert.proved else 'NOT proved'}; inserts from {100 * rate:.1f} % of the "
          f"{N_FRESH} fresh starts, named starts {named}", flush=True)
    # the other demonstrator: its first leg is perpendicular to the goal direction
    left = [scripted_episode(env, s, "left-first") for s in GRID]
    left_fit = fit_demonstrations([scripted_episode(env, s, "left-first")[0] for s in DEMO_STARTS], FIT, goal=env.goal)
    left_rate = fresh_success(env, left_fit.policy, left_fit.policy.get_params(), fresh)
    print(f"   left-first demonstrator: inserted from {sum(bool(i['success']) for _, i in left)}/{len(GRID)} grid "
          f"starts; its fit inserts from {100 * left_rate:.1f} % of the fresh starts", flush=True)
    # the same fit on all 21 grid demonstrations
    all21 = fit_demonstrations([d for d, _ in trials], FIT, goal=env.goal)
    all21_rate = fresh_success(env, all21.policy, all21.policy.get_params(), fresh)
    print(f"   fit on all {len(GRID)} grid demonstrations: inserts from {100 * all21_rate:.1f} % of the fresh starts",
          flush=True)
    return {"all_grid_fit_fresh_success": all21_rate, "left_first": {"grid_inserted": [bool(i["success"]) for _, i in left], "fit_fresh_success": left_rate,
                           "regression_loss": left_fit.regression_loss},
            "fit_config": FIT.to_dict(),
            "grid": GRID.tolist(), "grid_inserted": inserted, "grid_depth_m": depth,
            "demo_starts": DEMO_STARTS.tolist(), "fit_wall_s": wall, "regression_loss": fit.regression_loss,
            "proved": bool(cert.proved), "fit_fresh_success": rate, "fit_named_success": named}


def run_cem(kind: str, seed: int, iterations: int, every: int, out: Path, warm_std: float) -> dict:
    """One CEM run in chunks of ``every`` iterations; the CEM mean's fresh-start success after each."""
    from es_impedance.envs.block2d import Block2DInsertion
    from es_impedance.learn import CEMConfig, saved_iteration, train
    from es_impedance.learn.tasks import default_init_std, make_policy

    env = Block2DInsertion()
    fresh = fresh_starts()
    policy = make_policy("block2d", seed)
    init = out / "fit.safetensors" if kind == "warm" else None
    std = warm_std if kind == "warm" else default_init_std("block2d")
    run = out / f"{kind}_s{seed}"
    cem = CEMConfig(num_samples=SAMPLES, num_elites=3, init_std=std, iterations=iterations, min_std=0.02)
    kwargs = dict(cem=cem, task_kwargs={"start_noise": SIGMA}, starts=STARTS, validation=VALIDATION,
                  init_from=init, threads=2)
    if init is not None:
        from es_impedance.policy.files import load_policy

        theta0 = load_policy(init).get_params()
    else:
        theta0 = policy.get_params()
    curve = [(0, fresh_success(env, policy, theta0, fresh))]
    t0 = time.perf_counter()
    res = None
    while curve[-1][0] < iterations:
        res = train(run, "block2d", seed, stop_after=every, **kwargs)
        done = saved_iteration(run)
        curve.append((done, fresh_success(env, policy, res.final_params, fresh)))
        print(f"   {kind} seed {seed}: iteration {done:3d}: CEM mean inserts from {100 * curve[-1][1]:5.1f} % "
              f"of the fresh starts", flush=True)
    wall = time.perf_counter() - t0
    first = next((it for it, r in curve if r >= TARGET), None)
    validated = fresh_success(env, policy, res.validated_params, fresh)
    return {"kind": kind, "seed": seed, "init_std": std, "curve": curve, "first_iteration_at_target": first,
            "final_success": curve[-1][1], "validated_success": validated,
            "validated_iteration": res.validated_evaluation.get("validation", {}).get("iteration"),
            "final_named": named_success(policy, res.final_params), "wall_s": wall}


def section(res: dict) -> list[str]:
    d = res["demos"]
    L = [BEGIN, "### Demonstration warm start + RL on the block (`experiments/block_demos.py`)", "",
         f"The scripted waypoint controller (to ({LANE_X}, {CORNER_Y}) m below the lower wall's corner, up the lane "
         f"x = {LANE_X} m to the slot's axis, right into the slot; "
         f"u = clip({KP:g} (w - p) - {KD:g} v, +-5 N)) inserts from {sum(d['grid_inserted'])}/{len(d['grid'])} grid "
         f"starts (x 0.25-0.55 m, y -0.8 to -0.6 m; depth {1e3 * min(d['grid_depth_m']):.0f}-"
         f"{1e3 * max(d['grid_depth_m']):.0f} mm). The ES policy (the block task's architecture, 559 parameters) "
         f"fitted by regression of the commanded forces of {len(d['demo_starts'])} of them "
         f"({d['fit_wall_s']:.0f} s) certifies {'PROVED' if d['proved'] else 'NOT proved'} and inserts from "
         f"{100 * d['fit_fresh_success']:.1f} % of the {N_FRESH} fresh starts (default_rng({FRESH_SEED}), sigma "
         f"{SIGMA} m) before any RL; named starts default / upper_left / right: "
         f"{' / '.join('yes' if s else 'no' for s in d['fit_named_success'])}. The same fit on all "
         f"{len(d['grid'])} grid demonstrations inserts from {100 * d['all_grid_fit_fresh_success']:.1f} %. The "
         f"demonstrator matters: the left-first variant (left at the start's height first, a leg perpendicular to the "
         f"goal direction) inserts from {sum(d['left_first']['grid_inserted'])}/{len(d['grid'])} grid starts too, but "
         f"its fit inserts from {100 * d['left_first']['fit_fresh_success']:.1f} % of the fresh starts: a convex "
         "potential's force always has a component towards the goal, so that leg is not in the policy class.", "",
         f"CEM with the `es-impedance train block2d` defaults (K = {STARTS}, sigma {SIGMA} m, std floor 0.02, "
         f"{VALIDATION} validation starts; {EPISODES_PER_ITERATION} training episodes per iteration), from scratch "
         f"(init std 0.25) and warm-started from the fit (`--init-from`, init std {res['warm_std']}); the CEM mean "
         f"scored on the {N_FRESH} fresh starts every {res['every']} iterations. Target: >= {TARGET:.0%} of them. "
         "Episodes to the target = iterations x "
         f"{EPISODES_PER_ITERATION} (+ {len(d['demo_starts'])} demonstrations for the warm start).", "",
         "| seed | start | first iteration at >= 90 % | episodes to the target | checkpoints at >= 90 % | CEM mean at "
         "iteration 0 | final mean (100 it.) | validated mean (iteration) | final mean: named starts | wall s (with the "
         "checks; shared cores) |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        first = r["first_iteration_at_target"]
        extra = len(d["demo_starts"]) if r["kind"] == "warm" else 0
        eps = "-" if first is None else f"{first * EPISODES_PER_ITERATION + extra}"
        L.append(f"| {r['seed']} | {'demonstrations' if r['kind'] == 'warm' else 'scratch'} | "
                 f"{'not within ' + str(r['curve'][-1][0]) if first is None else first} | {eps} | "
                 f"{sum(c[1] >= TARGET for c in r['curve'])}/{len(r['curve'])} | "
                 f"{100 * r['curve'][0][1]:.1f} % | {100 * r['final_success']:.1f} % | "
                 f"{100 * r['validated_success']:.1f} % ({r['validated_iteration']}) | "
                 f"{' / '.join('yes' if s else 'no' for s in r['final_named'])} | {r['wall_s']:.0f} |")
    L += [""] + res.get("findings", []) + [END]
    return L


def findings(res: dict) -> list[str]:
    out = []
    for kind, label in (("scratch", "from scratch"), ("warm", "warm-started from the demonstrations")):
        runs = [r for r in res["runs"] if r["kind"] == kind]
        if not runs:
            continue
        hit = [r["first_iteration_at_target"] for r in runs if r["first_iteration_at_target"] is not None]
        finals = ", ".join(f"{100 * r['final_success']:.1f}" for r in runs)
        validated = ", ".join(f"{100 * r['validated_success']:.1f}" for r in runs)
        named = sum(all(r["final_named"]) for r in runs)
        reached = f", after {', '.join(map(str, hit))} iterations (median {int(np.median(hit))})" if hit else ""
        out.append(f"* {label}: the CEM mean reaches >= 90 % of the fresh starts on {len(hit)}/{len(runs)} seeds"
                   f"{reached}; final means {finals} %, validated means {validated} %; all three named starts by "
                   f"the final mean on {named}/{len(runs)} seeds.")
    return out


def write_section(lines: list[str], path: Path = REPORT) -> None:
    replace_section(path, BEGIN, END, lines, "block-demonstrations")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--every", type=int, default=5, help="score the CEM mean on the fresh starts every N iterations")
    ap.add_argument("--warm-std", type=float, default=0.05, help="initial CEM std of the warm start")
    ap.add_argument("--kinds", nargs="+", choices=["scratch", "warm"], default=["scratch", "warm"])
    ap.add_argument("--out", default=str(ROOT / "out" / "block_demos"), help="run directories (not committed)")
    ap.add_argument("--json", default=str(RESULTS_JSON))
    ap.add_argument("--report", action="store_true", help="only the RESULTS.md section from the JSON")
    a = ap.parse_args(argv)
    out, js = Path(a.out), Path(a.json)
    if a.report:
        res = json.loads(js.read_text())
    else:
        import torch

        torch.set_num_threads(1)
        t0 = time.perf_counter()
        res = {"demos": stage_demos(out), "runs": [], "warm_std": a.warm_std, "every": a.every,
               "iterations": a.iterations}
        for seed in a.seeds:
            for kind in a.kinds:
                res["runs"].append(run_cem(kind, seed, a.iterations, a.every, out, a.warm_std))
                res["wall_s"] = time.perf_counter() - t0
                js.write_text(json.dumps(res, indent=1) + "\n")
        res["findings"] = findings(res)
        js.write_text(json.dumps(res, indent=1) + "\n")
        print("\n".join(res["findings"]))
    if js.resolve() == RESULTS_JSON.resolve():
        write_section(section(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
