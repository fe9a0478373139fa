"""The peg's physics for training, chosen by measurement (RESULTS.md "Peg physics").

    python experiments/peg_physics.py                 # measure every candidate, write the table
    python experiments/peg_physics.py --report        # only the RESULTS.md section from peg_physics.json
    python experiments/peg_physics.py --candidates ref implicitfast_5ms --policies 3 --starts 4   # quicker
    python experiments/peg_physics.py --generalisation 0 1 2 3 4 # train with --physics fast, evaluate in the reference

The reference scene integrates with RK4 at 10 ms, 5 physics steps per policy step (20 Hz).
Each candidate keeps the policy period (timestep x frame_skip = 0.05 s) and every other
setting of the scene, and changes the integrator and the timestep (frame_skip follows). With
the default inner loop the law (gravity, rotational spring-damper, joint damping, J^T u with
u held) is evaluated at every physics step, so the controller's inner rate is the physics rate.

Fixed policies, the same for every candidate: the five pretrained peg deliverables
(``pretrained/peg/s0-s4``) and CEM samples like those of a training run: samples of the first
iteration (seed 0's initial policy, std 0.2, the peg's initial std) and samples around the
seed-0 deliverable at the robust std floor 0.05 (late iterations). Starts: the nominal one and
draws at sigma = 0.1 rad per joint (``default_rng(2026)``), the same in both holes: ours
(square, 2 mm clearance, frictionless) and the paper's physical one (round, 1 mm clearance,
friction 0.3, no margin).

Per candidate and hole, over all policy x start episodes:

* penetration: the largest -dist over the peg's MuJoCo contacts, at the state after every
  physics step (a probe MjData with the step's qpos, ``mj_fwdPosition``: the same collision
  pass for every integrator; RK4's own contact arrays hold its last stage);
* success (depth >= 35 mm) and the episodes where it differs from the reference's;
* jammed: not inserted, the tip at the end inside the opening below its top (depth > 1 mm),
  its speed under 1 cm/s (resting, wedged in the hole);
* |max depth - reference's| (mm, mean and max) and the final tip's distance from the
  reference's final tip (mm, mean);
* Spearman rank correlation of the episode returns with the reference's (CEM ranks samples
  by return: the training signal);
* time per episode: the batched rollout of training (``rollout_starts``, one thread),
  candidates timed interleaved (A B C A B C ...) on the same episodes, median of the repeats;
  the ratio to the reference is the comparable number on a shared machine.

Generalisation (``--generalisation SEEDS``): ``es-impedance train peg --physics fast --seed S
--iterations 80`` (the peg's robust defaults: K = 4, sigma 0.1 rad, CEM std floor 0.05, the
means of every 5th iteration validated on 20 starts in each hole, in the reference physics;
80 iterations as the reference-physics deliverables of ``pretrained/peg``), its validated and
final means evaluated in the REFERENCE physics on experiments/robust.py's protocol (sigma in
{0, 0.02, 0.04, 0.05, 0.1} rad, 20 trials each, ``default_rng(2026 + 1000 sigma)``, both holes),
next to the target >= 100/95/90/80 %. Runs in experiments/runs/peg_fast_s<S>/ (reused when
complete).

The episodes of the penetration probe are stepped one physics step at a time through the
same compiled law-and-step call as training (``MemberSims.step_law`` with fs = 1); their
depths and successes are checked to be identical to the batched rollout's.
Results: experiments/peg_physics.json; the RESULTS.md section between the markers
``<!-- peg-physics:begin -->`` and ``<!-- peg-physics:end -->``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from es_impedance.envs.member_sims import MemberSims  # noqa: E402
from es_impedance.envs.peg_scene import PHYSICS, hole_scene  # noqa: E402
from es_impedance.envs.rollout import prepare_population, rollout_starts  # noqa: E402
from es_impedance.learn import CEM, CEMConfig, make_policy, make_task  # noqa: E402
from es_impedance.policy.files import load_policy  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "peg_physics.json"
REPORT = HERE / "RESULTS.md"
BEGIN, END = "<!-- peg-physics:begin -->", "<!-- peg-physics:end -->"
sys.path.insert(0, str(HERE))
from report_sections import replace_section  # noqa: E402

PERIOD = 0.05  # s, the policy period of the reference (0.01 s x 5)
#: name -> (integrator, timestep s); frame_skip = PERIOD / timestep
CANDIDATES = {
    "ref": ("RK4", 0.01),
    "implicitfast_10ms": ("implicitfast", 0.01),
    "implicitfast_8.3ms": ("implicitfast", PERIOD / 6),
    "implicitfast_6.25ms": ("implicitfast", 0.00625),
    "implicitfast_5ms": ("implicitfast", 0.005),
    "implicitfast_2.5ms": ("implicitfast", 0.0025),
    "euler_10ms": ("Euler", 0.01),
    "euler_8.3ms": ("Euler", PERIOD / 6),
    "euler_5ms": ("Euler", 0.005),
    "rk4_16.7ms": ("RK4", PERIOD / 3),
    "rk4_25ms": ("RK4", 0.025),
}
NOISE, START_SEED = 0.1, 2026
SUCCESS_DEPTH = 0.035


#: why the fast physics is the one chosen (read off the table this script prints)
CHOICE_NOTES = [
    "* Penetration: implicitfast (and Euler) at every timestep tried penetrated no deeper than the reference "
    "(whose own contacts reach 9.5-9.7 mm: the soft contacts under the law's forces); RK4 at 16.7 and 25 ms "
    "penetrated 1.4-2.6x deeper. No candidate jammed an episode (nor did the reference): the proxy scene's jam at "
    "10 ms implicitfast does not occur in this scene.",
    "* Insertion: in our hole implicitfast at 10 ms inserted in exactly the reference's episodes (0 lost, 0 gained; "
    "max depth within 2 mm in every episode). In the physical hole (1 mm clearance, friction 0.3) every candidate, "
    "5 ms included, loses and gains 2-4 of 150 borderline episodes whose depth differs by ~40 mm (an insertion one "
    "way, resting on the rim the other): these episodes change with any perturbation of the integration, and "
    "halving the timestep does not bring them back (5 ms: 2 / 3, 10 ms: 4 / 3).",
    "* Return ranks (what CEM sees): 0.970 in our hole and 0.912 in the physical one at 10 ms, against 0.989 / 0.927 "
    "at 5 ms.",
    "* Time: 3.2x per episode at 10 ms (one collision pass per physics step instead of RK4's four), 1.7x at 5 ms "
    "(twice the steps and twice the law evaluations of the inner loop). The 100-iteration run target (<= 30 s, "
    "half the reference's 60 s) rules 5 ms out; 8.3 and 6.25 ms are slower (2.7x, 2.1x) and no closer in "
    "insertions (each gains one episode in our hole that the reference does not insert).",
    "* Euler gives the same bits as implicitfast here (the only velocity-dependent forces are the joints' own "
    "damping, implicit in both; the motors are torque-controlled) at the same cost, so the MuJoCo-recommended "
    "implicitfast is the choice.",
]


def physics_kwargs(name: str) -> dict:
    integrator, dt = CANDIDATES[name]
    return {"integrator": integrator, "timestep": dt, "frame_skip": int(round(PERIOD / dt))}


def fixed_policies(n_samples: int) -> tuple[list[str], np.ndarray]:
    """(labels, thetas): the pretrained deliverables and CEM samples (module docstring)."""
    labels, thetas = [], []
    for s in range(5):
        labels.append(f"pretrained s{s}")
        thetas.append(load_policy(ROOT / "pretrained" / "peg" / f"s{s}" / "validated.safetensors").get_params())
    env = make_task("peg")
    template = make_policy("peg", 0)
    for label, mean, std in (("iteration-0 sample", template.get_params(), 0.2),
                             ("sample at the floor around s0", thetas[0], 0.05)):
        cem = CEM(mean, CEMConfig(init_std=std), seed=1)
        th, _, _ = cem.ask(lambda t: env.initial_action_within_limits(template, t))
        for i in range(n_samples):
            labels.append(f"{label} {i}")
            thetas.append(th[i])
    return labels, np.array(thetas)


def probe_episodes(env, pop, starts) -> dict:
    """Every member of ``pop`` from ``starts`` (E rows each), stepped one physics step at a
    time with the training law; per episode: the largest penetration (m), the max depth, the
    final depth, tip and speed."""
    E = starts.shape[0]
    m = env.model
    sims = MemberSims(m, E)
    sims.reset(starts)
    Q, Qd = starts.copy(), np.zeros_like(starts)
    probe = mujoco.MjData(m)
    peg = m.geom("peg").id
    kin = env.kinematics(Q, Qd)
    max_depth = env.insertion_depth(kin.tip)
    pen = np.zeros(E)
    lo, hi = env.torque_lower, env.torque_upper
    for _ in range(env.horizon):
        U = pop.action(kin.x, kin.law.xdot)
        for _ in range(env.config.frame_skip):
            sims.step_law(env.chain, env.law_args, U, Q, Qd, 1, lo, hi)
            for e, d in enumerate(sims.datas):
                probe.qpos[:] = d.qpos
                mujoco.mj_fwdPosition(m, probe)
                n = probe.ncon
                if n:
                    geoms = probe.contact.geom[:n]
                    mine = (geoms[:, 0] == peg) | (geoms[:, 1] == peg)
                    if mine.any():
                        pen[e] = max(pen[e], float(-probe.contact.dist[:n][mine].min()))
        kin = env.kinematics(Q, Qd)
        np.maximum(max_depth, env.insertion_depth(kin.tip), out=max_depth)
    sims.check_warnings("probe")
    return {"penetration": pen, "max_depth": max_depth, "final_depth": env.insertion_depth(kin.tip),
            "final_tip": kin.tip.copy(), "final_speed": np.linalg.norm(kin.law.xdot, axis=1)}


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def measure(names: list[str], n_samples: int, n_starts: int, repeats: int) -> dict:
    labels, thetas = fixed_policies(n_samples)
    template = make_policy("peg", 0)
    base = make_task("peg", {"initial_joint_noise": NOISE})
    starts = np.vstack([base.nominal_starts(), base.draw_starts(np.random.default_rng(START_SEED), n_starts - 1)])
    K = starts.shape[0]
    out = {"policies": labels, "starts": K, "noise": NOISE, "candidates": {}}
    envs = {}
    for name in names:
        for hole in ("sim", "physical"):
            env = envs[name, hole] = make_task("peg", hole_scene(physics_kwargs(name), hole))
            pop = prepare_population(template, thetas, env.dim, "peg")
            t0 = time.perf_counter()
            res = rollout_starts(env, pop, starts)
            batched_s = time.perf_counter() - t0
            probe = probe_episodes(env, pop.repeat(K), np.tile(starts, (pop.size, 1)))
            same = bool(np.array_equal(probe["max_depth"], res.max_depth))
            out["candidates"].setdefault(name, {})[hole] = {
                "returns": res.returns.tolist(), "success": res.success.tolist(), "max_depth": res.max_depth.tolist(),
                "final_depth": probe["final_depth"].tolist(), "final_tip": probe["final_tip"].tolist(),
                "final_speed": probe["final_speed"].tolist(), "penetration": probe["penetration"].tolist(),
                "probe_equals_batched": same, "first_batched_s": batched_s}
            print(f"{name:22s} {hole:9s} success {res.success.mean():.2f}  max penetration "
                  f"{1e3 * probe['penetration'].max():.2f} mm  probe = batched: {same}", flush=True)
    out["candidates"] = {n: {**out["candidates"][n], **t} for n, t in timing(names, n_samples, n_starts, repeats).items()}
    out["load_average"] = os.getloadavg()[0]
    return out


def timing(names: list[str], n_samples: int, n_starts: int, repeats: int) -> dict:
    """name -> {"episode_ms", "episode_ms_median"}: the batched training rollout of the fixed
    policies from the starts in our hole, one thread, the candidates timed in turn (A B C A B
    C ...); episode_ms is the fastest of the repeats (the one least disturbed by other jobs on
    the shared cores), episode_ms_median the median."""
    _, thetas = fixed_policies(n_samples)
    template = make_policy("peg", 0)
    base = make_task("peg", {"initial_joint_noise": NOISE})
    starts = np.vstack([base.nominal_starts(), base.draw_starts(np.random.default_rng(START_SEED), n_starts - 1)])
    envs = {n: make_task("peg", physics_kwargs(n)) for n in names}
    pops = {n: prepare_population(template, thetas, envs[n].dim, "peg") for n in names}
    for n in names:  # warm-up (numba, MjData pools)
        rollout_starts(envs[n], pops[n], starts[:1])
    times = {n: [] for n in names}
    for _ in range(repeats):
        for n in names:
            t0 = time.perf_counter()
            rollout_starts(envs[n], pops[n], starts)
            times[n].append(time.perf_counter() - t0)
    episodes = thetas.shape[0] * starts.shape[0]
    return {n: {"episode_ms": 1e3 * float(np.min(times[n])) / episodes,
                "episode_ms_median": 1e3 * float(np.median(times[n])) / episodes} for n in names}


def with_timing(rows: list[dict], res: dict) -> list[dict]:
    """The rows with the time per episode and the speed-ups of ``res["candidates"]``."""
    ref = res["candidates"]["ref"]
    out = []
    for r in rows:
        cand = res["candidates"][r["candidate"]]
        out.append({**r, "episode_ms": cand["episode_ms"], "speedup": ref["episode_ms"] / cand["episode_ms"],
                    "speedup_median": ref.get("episode_ms_median", ref["episode_ms"]) / cand.get(
                        "episode_ms_median", cand["episode_ms"])})
    return out


def compact(res: dict) -> dict:
    """What peg_physics.json keeps: the rows of :func:`summarise` and the timings (the
    per-episode arrays are dropped; the script measures them again)."""
    rows = summarise(res)
    out = {k: v for k, v in res.items() if k != "candidates"}
    out["rows"] = [{k: v for k, v in r.items() if k not in ("episode_ms", "speedup", "speedup_median")} for r in rows]
    out["candidates"] = {n: {k: c[k] for k in ("episode_ms", "episode_ms_median") if k in c}
                         for n, c in res["candidates"].items()}
    return out


def write_results(res: dict) -> None:
    RESULTS.write_text(json.dumps(res if "rows" in res else compact(res), indent=1) + "\n")


def summarise(res: dict) -> list[dict]:
    """One row per candidate and hole (module docstring), against "ref"."""
    if "rows" in res:
        return with_timing(res["rows"], res)
    ref = res["candidates"]["ref"]
    rows = []
    for name, cand in res["candidates"].items():
        for hole in ("sim", "physical"):
            c, r = cand[hole], ref[hole]
            succ, rsucc = np.array(c["success"]), np.array(r["success"])
            fd, sp = np.array(c["final_depth"]), np.array(c["final_speed"])
            jammed = (~succ) & (fd > 0.001) & (sp < 0.01)
            rj = (~rsucc) & (np.array(r["final_depth"]) > 0.001) & (np.array(r["final_speed"]) < 0.01)
            dd = np.abs(np.array(c["max_depth"]) - np.array(r["max_depth"]))
            tip = np.linalg.norm(np.array(c["final_tip"]) - np.array(r["final_tip"]), axis=1)
            rows.append({
                "candidate": name, "hole": hole, "integrator": CANDIDATES[name][0], "timestep": CANDIDATES[name][1],
                "frame_skip": physics_kwargs(name)["frame_skip"], "episodes": int(succ.size),
                "penetration_max_mm": 1e3 * max(c["penetration"]),
                "penetration_p95_mm": 1e3 * float(np.percentile(c["penetration"], 95)),
                "success": float(succ.mean()), "lost": int(np.sum(rsucc & ~succ)), "gained": int(np.sum(succ & ~rsucc)),
                "jammed": int(jammed.sum()), "ref_jammed": int(rj.sum()),
                "depth_diff_mean_mm": 1e3 * float(dd.mean()), "depth_diff_max_mm": 1e3 * float(dd.max()),
                "final_tip_diff_mean_mm": 1e3 * float(tip.mean()),
                "return_spearman": spearman(np.array(c["returns"]), np.array(r["returns"])),
                "episode_ms": cand["episode_ms"], "speedup": ref["episode_ms"] / cand["episode_ms"],
                "speedup_median": ref.get("episode_ms_median", ref["episode_ms"]) / cand.get(
                    "episode_ms_median", cand["episode_ms"]),
                "probe_equals_batched": c["probe_equals_batched"],
            })
    return rows


def table(res: dict) -> list[str]:
    L = ["| candidate | hole | integrator, dt, frame_skip | max penetration mm (p95) | success | lost / gained vs "
         "ref | jammed (ref) | |depth - ref| mm mean / max | final tip vs ref mm | return rank corr. | ms / episode "
         "| speed-up |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in summarise(res):
        L.append(f"| {r['candidate']} | {r['hole']} | {r['integrator']} {1e3 * r['timestep']:.3g} ms x "
                 f"{r['frame_skip']} | {r['penetration_max_mm']:.2f} ({r['penetration_p95_mm']:.2f}) | "
                 f"{100 * r['success']:.0f} % of {r['episodes']} | {r['lost']} / {r['gained']} | "
                 f"{r['jammed']} ({r['ref_jammed']}) | {r['depth_diff_mean_mm']:.2f} / {r['depth_diff_max_mm']:.1f} | "
                 f"{r['final_tip_diff_mean_mm']:.2f} | {r['return_spearman']:.3f} | {r['episode_ms']:.1f} | "
                 f"{r['speedup']:.2f}x (median {r['speedup_median']:.2f}x) |")
    return L


def section(res: dict) -> list[str]:
    fast = PHYSICS["fast"]
    L = [BEGIN, "## Peg physics for training (`experiments/peg_physics.py`)", "",
         f"{len(res['policies'])} fixed policies ({', '.join(sorted({p.rsplit(' ', 1)[0] for p in res['policies']}))}) "
         f"x {res['starts']} starts (the nominal one and draws at sigma {res['noise']} rad, default_rng(2026)) per "
         "hole; every candidate keeps the policy period 0.05 s and every other setting of the scene. Penetration: "
         "-dist of the peg's contacts after every physics step; jammed: not inserted, resting (tip speed < 1 cm/s) "
         "with the tip inside the opening deeper than 1 mm; return rank correlation: Spearman over the episodes, "
         "against the reference (CEM ranks samples by return); ms / episode: the batched training rollout, one "
         f"thread, candidates interleaved, the fastest of {res.get('timing', {}).get('repeats', 'the')} repeats "
         f"({res.get('timing', {}).get('episodes', '')} episodes each; the speed-up of the medians in parentheses; "
         f"load average {res.get('load_average', float('nan')):.1f} on 2 shared cores: compare the speed-ups).",
         ""]
    L += table(res)
    L += ["", f"Chosen for `--physics fast`: **{fast['integrator']} at {1e3 * fast['timestep']:g} ms x "
          f"{fast['frame_skip']}** (`es_impedance.envs.peg_scene.PHYSICS['fast']`). Training with it validates its "
          "means and evaluates its deliverable in the reference physics (RK4 10 ms x 5).", ""]
    L += CHOICE_NOTES
    gen = generalisation_table(res.get("generalisation", {}))
    return L + ([""] + gen if gen else []) + ["", END]


GEN_ITERATIONS = 80
SIGMAS = (0.0, 0.02, 0.04, 0.05, 0.1)
TARGET = {0.02: 1.0, 0.04: 0.95, 0.05: 0.9, 0.1: 0.8}


def generalisation(seeds: list[int]) -> dict:
    """Train with --physics fast and evaluate in the reference physics (module docstring)."""
    import subprocess

    from robust import eval_peg  # experiments/robust.py: the reference-physics protocol of RESULTS.md

    runs = HERE / "runs"
    old = json.loads(RESULTS.read_text()).get("generalisation", {}) if RESULTS.exists() else {}
    for s in seeds:
        out = runs / f"peg_fast_s{s}"
        wall = old.get(str(s), {}).get("wall_s")
        if not (out / "summary.json").exists():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "es_impedance.cli", "train", "peg", "--physics", "fast", "--seed",
                            str(s), "--iterations", str(GEN_ITERATIONS), "--quiet", "--out", str(out)], check=True)
            wall = time.perf_counter() - t0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["physics"]["training"] == "fast"
        ev = eval_peg(out, 20)
        old[str(s)] = {"wall_s": wall, "elapsed_s": summary["elapsed_s"],
                       "validated_iteration": summary["validated_mean"]["validation"]["iteration"],
                       "final": ev, "load_average": os.getloadavg()[0]}
        res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        res["generalisation"] = old
        write_results(res)
        print(f"seed {s}: {wall and round(wall)} s; validated (iteration {old[str(s)]['validated_iteration']}): "
              + "; ".join(f"{h} " + " / ".join(f"{100 * r['success']:.0f}" for r in ev['validated'][h])
                          for h in ("ours", "physical_hole")), flush=True)
    return old


def generalisation_table(gen: dict) -> list[str]:
    if not gen:
        return []
    L = ["### Trained with `--physics fast`, evaluated in the reference physics", "",
         f"`es-impedance train peg --physics fast --seed S --iterations {GEN_ITERATIONS}` (the robust defaults: K = 4, "
         "sigma 0.1 rad, floor 0.05, validated every 5th iteration on 20 starts per hole in the reference physics); "
         "success (depth >= 35 mm) in the REFERENCE physics over 20 trials per sigma (experiments/robust.py's "
         "starts), our hole / the physical hole. Reference-physics training: the `robust K=4, sigma 0.1, floor 0.05` "
         "rows of the two 'Peg generalisation' tables above.", "",
         "| seed | checkpoint | hole | sigma 0 | 0.02 | 0.04 | 0.05 | 0.1 rad | meets target | wall s (elapsed in "
         "the loop) |", "|---|---|---|---|---|---|---|---|---|---|"]
    met = {"validated": 0, "final": 0}
    for s in sorted(gen, key=int):
        g = gen[s]
        for ck in ("validated", "final"):
            ev = g["final"]["validated"] if ck == "validated" else g["final"]
            ok_all = True
            for hole, label in (("ours", "ours"), ("physical_hole", "physical")):
                rates = [r["success"] for r in ev[hole]]
                ok = all(r["success"] >= TARGET[r["sigma"]] - 1e-9 for r in ev[hole] if r["sigma"] in TARGET)
                ok_all &= ok
                name = f"validated (iteration {g['validated_iteration']})" if ck == "validated" else "final"
                wall = f"{g['wall_s']:.0f} ({g['elapsed_s']:.0f})" if g.get("wall_s") else f"({g['elapsed_s']:.0f})"
                L.append(f"| {s} | {name} | {label} | " + " | ".join(f"{100 * r:.0f} %" for r in rates)
                         + f" | {'yes' if ok else 'no'} | {wall} |")
            met[ck] += ok_all
    n = len(gen)
    L += ["| target | | | - | 100 % | 95 % | 90 % | 80 % | | |", "",
          f"Both holes at the target: validated means {met['validated']}/{n} seeds, final means {met['final']}/{n}.",
          "", "Wall: one run at a time with 2 rollout threads on the 2 shared cores (load average "
          + ", ".join(f"{gen[s].get('load_average', float('nan')):.1f}" for s in sorted(gen, key=int))
          + " at the end of each seed's evaluation; other engineers' jobs and this session's tests ran alongside). "
          "The reference-physics runs of the same settings (the rows above) took 410-468 s each when they were "
          "measured, at another time and load: not a same-run comparison (that is bench_cem.py --full-peg's)."]
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", action="store_true", help="only the RESULTS.md section from peg_physics.json")
    ap.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    ap.add_argument("--policies", type=int, default=3, help="CEM samples of each kind (plus the 5 pretrained)")
    ap.add_argument("--starts", type=int, default=8, help="starts per policy and hole (the nominal one included)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved timing repeats")
    ap.add_argument("--timing-only", action="store_true",
                    help="only the timing (--repeats), into the stored results of the same candidates")
    ap.add_argument("--timing-starts", type=int, default=2, help="with --timing-only: starts per policy")
    ap.add_argument("--generalisation", type=int, nargs="+", default=None, metavar="SEED",
                    help="train these seeds with --physics fast and evaluate them in the reference physics")
    args = ap.parse_args(argv)
    if args.generalisation is not None:
        generalisation(args.generalisation)
    elif args.timing_only:
        res = json.loads(RESULTS.read_text())
        names = list(res["candidates"])
        for n, t in timing(names, args.policies, args.timing_starts, args.repeats).items():
            res["candidates"][n].update(t)
        res["timing"] = {"repeats": args.repeats, "episodes": (5 + 2 * args.policies) * args.timing_starts,
                         "load_average": os.getloadavg()[0]}
        res["load_average"] = res["timing"]["load_average"]
        write_results(res)
    elif not args.report:
        names = ["ref"] + [n for n in args.candidates if n != "ref"]
        res = measure(names, args.policies, args.starts, args.repeats)
        old = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        res["notes"] = old.get("notes", [])
        if "generalisation" in old:
            res["generalisation"] = old["generalisation"]
        write_results(res)
    res = json.loads(RESULTS.read_text())
    print("\n".join(table(res)))
    replace_section(REPORT, BEGIN, END, section(res), "peg physics")
    return 0


if __name__ == "__main__":
    sys.exit(main())
