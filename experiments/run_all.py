"""The paper's experiments, one command:

    python experiments/run_all.py --full            # everything below, the paper's 5 seeds on the block
    python experiments/run_all.py --quick           # 2 seeds x 20 iterations, a smoke version (~2 min)
    python experiments/run_all.py --stages nf plots # some stages only

Stages (runs go to experiments/runs/<name>_s<seed>/, figures to experiments/figures/;
a run whose summary.json exists is reused, so a stage can be re-entered after a crash):

* es:        ES-CEM with ``es_impedance.learn.train`` (the paper's settings; block init
             std 0.25, peg 0.2) on the block (and the peg for --peg-seeds).
* nf:        NF-CEM (RealNVP spring-damper, init std 0.15) on the block with K = 1 I and
             K = 2 I, and on the peg with K = 4 I for --nf-peg-seeds.
* ablation:  the block ablation (both / icnn_only / quadratic_only), same CEM settings as es.
ANN-PPO (stable-baselines3) is slow and runs on its own: ``python experiments/ppo_curves.py``
(the plots and report stages pick up its runs, experiments/runs/<task>_ppo_s<seed>/).
--quick writes to experiments/runs_quick/, figures_quick/ and RESULTS_quick.md instead.
* generalisation: the trained peg policy (--peg-policy) under initial joint noise
             sigma in {0.02, 0.04, 0.05, 0.1} rad, 15 trials each.
* verify:    ``python -m verify`` on every ES policy file of the results; verify.certify
             on the NF policies of seed --contour-seed (not ES policies: the finding is recorded).
* plots:     learning curves, success per iteration, ablation, contour plots.
* report:    experiments/RESULTS.md from all of the above (results.json).

Why one module of this length: it is the one command that regenerates every result; its
stages share the run directories, the settings record and the report writer.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs"
FIG = HERE / "figures"
RESULTS_JSON = HERE / "results.json"
REPORT = HERE / "RESULTS.md"
SIGMAS = (0.02, 0.04, 0.05, 0.1)


def _load_results() -> dict:
    return json.loads(RESULTS_JSON.read_text()) if RESULTS_JSON.exists() else {}


def _store(key: str, value) -> None:
    res = _load_results()
    res[key] = value
    RESULTS_JSON.write_text(json.dumps(res, indent=1) + "\n")


def _rows(path: Path) -> list[dict]:
    f = path / "log.jsonl"
    return [json.loads(l) for l in f.read_text().splitlines() if l.strip()] if f.exists() else []


def _summary(path: Path) -> dict | None:
    f = path / "summary.json"
    return json.loads(f.read_text()) if f.exists() else None


# ---------------------------------------------------------------------- stages
def stage_es(a) -> None:
    from es_impedance.learn import train

    for task, seeds in (("block2d", a.seeds), ("peg", a.peg_seeds)):
        for s in seeds:
            out = RUNS / f"{task}_es_s{s}" if task == "block2d" else RUNS / f"peg_es_s{s}"
            summ = _summary(out)
            if summ is not None and summ["iterations"] >= a.iterations:
                continue
            t0 = time.perf_counter()
            train(out, task=task, seed=s, iterations=a.iterations)
            print(f"es {task} seed {s}: {time.perf_counter() - t0:.1f} s", flush=True)


def stage_nf(a) -> None:
    from es_impedance.learn import CEMConfig
    from es_impedance.learn.baselines import NFPolicy, run_cem

    jobs = [("block2d", 2, k, s) for k in a.nf_block_k for s in a.seeds] + [("peg", 3, 4.0, s) for s in a.nf_peg_seeds]
    for task, dim, k, s in jobs:
        tag = f"_minstd{a.nf_min_std:g}" if a.nf_min_std else ""
        out = RUNS / f"{task}_nf_k{k:g}{tag}_s{s}"
        summ = _summary(out)
        if summ is not None and summ["iterations"] >= a.iterations:
            continue
        t0 = time.perf_counter()
        cfg = CEMConfig(iterations=a.iterations, init_std=0.15, min_std=a.nf_min_std)
        run_cem(task, NFPolicy(dim, stiffness=k, seed=s), seed=s, cem=cfg, out=out, record_iterations=(0, -1))
        print(f"nf {task} k={k:g} seed {s}: {time.perf_counter() - t0:.1f} s", flush=True)


def stage_ablation(a) -> None:
    from es_impedance.learn.baselines import ABLATIONS, ablation_setup, run_cem
    from es_impedance.learn.tasks import default_init_std

    for name in ABLATIONS:
        for s in a.seeds:
            out = RUNS / f"block2d_abl_{name}_s{s}"
            summ = _summary(out)
            if summ is not None and summ["iterations"] >= a.iterations:
                continue
            policy, theta, frozen = ablation_setup(name, s)
            t0 = time.perf_counter()
            run_cem("block2d", policy, seed=s, iterations=a.iterations, init_std=default_init_std("block2d"),
                    init_mean=theta, frozen=frozen, out=out)
            print(f"ablation {name} seed {s}: {time.perf_counter() - t0:.1f} s", flush=True)


def stage_generalisation(a) -> None:
    import es_impedance as es
    from es_impedance.learn import make_task

    path = Path(a.peg_policy)
    if not path.exists():
        print(f"generalisation: no peg policy at {path}; skipped", flush=True)
        return
    policy = es.load_policy(path)
    theta = np.tile(policy.get_params(), (a.trials, 1))
    table = {"policy": str(path.relative_to(HERE) if path.is_relative_to(HERE) else path), "trials": a.trials,
             "noise_seed": a.noise_seed, "rows": []}
    for sigma in (0.0,) + SIGMAS:
        env = make_task("peg", {"initial_joint_noise": sigma})
        t0 = time.perf_counter()
        res = env.rollout_population(policy, theta, a.noise_seed)
        table["rows"].append({
            "sigma": sigma, "success_depth": float(res.success_depth.mean()),
            "success_distance": float(res.success_distance.mean()), "n_success_depth": int(res.success_depth.sum()),
            "mean_max_depth_mm": float(1e3 * res.max_depth.mean()), "mean_final_distance_mm": float(1e3 * res.final_distance.mean()),
            "clipped_episodes": int((res.clipped_steps > 0).sum()), "wall_s": time.perf_counter() - t0,
        })
        print(f"generalisation sigma={sigma}: {table['rows'][-1]}", flush=True)
    _store("generalisation", table)


def _verify_file(path: Path) -> dict:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "verify", str(path)], capture_output=True, text=True)
    lines = [l.strip() for l in p.stdout.splitlines() if l.strip().startswith(("PASS", "FAIL"))]
    return {"file": str(path.relative_to(HERE)), "rc": p.returncode, "passed": p.returncode == 0,
            "checks": lines, "wall_s": time.perf_counter() - t0}


def stage_verify(a) -> None:
    import verify
    from es_impedance.learn.baselines import NFPolicy

    out = {"es": [], "nf": []}
    # a file verified before (same path, same modification time) is not verified again
    old = {r["file"]: r for kind in ("es", "nf") for r in _load_results().get("verify", {}).get(kind, [])}

    def cached(f, kind):
        r = old.get(str(f.relative_to(HERE)))
        if r is not None and r.get("mtime") == f.stat().st_mtime:
            out[kind].append(r)
            return True
        return False

    files = sorted(RUNS.glob("*_es_s*/final.safetensors")) + sorted(RUNS.glob("block2d_abl_*/final.safetensors"))
    for f in files:
        if cached(f, "es"):
            continue
        r = _verify_file(f)
        r["mtime"] = f.stat().st_mtime
        out["es"].append(r)
        print(f"verify {r['file']}: rc {r['rc']} ({r['wall_s']:.1f} s)", flush=True)
    for f in sorted(RUNS.glob(f"*_nf_*_s{a.contour_seed}/final.safetensors")):
        if cached(f, "nf"):
            continue
        pol = NFPolicy.load(f)
        t0 = time.perf_counter()
        cert = verify.certify(pol, seed=0, budget="quick")
        checks = {n: {"passed": bool(c.passed), "message": str(getattr(c, "message", ""))[:300]}
                  for n, c in cert.checks.items()}
        out["nf"].append({"file": str(f.relative_to(HERE)), "ok": bool(cert.ok), "checks": checks,
                          "wall_s": time.perf_counter() - t0, "mtime": f.stat().st_mtime})
        print(f"certify {f.relative_to(HERE)}: ok={cert.ok} " + " ".join(f"{n}={c['passed']}" for n, c in checks.items()), flush=True)
    _store("verify", out)


# ---------------------------------------------------------------------- plots
def _curves(prefix: str, seeds, key: str, ppo: bool = False):
    runs = [_rows(RUNS / f"{prefix}_s{s}") for s in seeds if (RUNS / f"{prefix}_s{s}" / "summary.json").exists()]
    runs = [r for r in runs if r]
    if not runs:
        return None
    n = min(len(r) for r in runs)
    arr = np.array([[row[key] for row in r[:n]] for r in runs], dtype=float)
    return arr


def _band(ax, arr, label, color=None, clip=None):
    it = np.arange(arr.shape[1])
    m, s = arr.mean(0), arr.std(0)
    lo, hi = m - s, m + s
    if clip is not None:
        lo, hi = np.clip(lo, *clip), np.clip(hi, *clip)
    line, = ax.plot(it, m, label=f"{label} (n={arr.shape[0]})", color=color)
    ax.fill_between(it, lo, hi, alpha=0.2, color=line.get_color())


def _save(fig, name: str) -> None:
    FIG.mkdir(parents=True, exist_ok=True)
    path = FIG / name
    fig.savefig(path, dpi=90)
    size = path.stat().st_size
    if size > 300_000:
        fig.savefig(path, dpi=60)
    print(f"figure {path.relative_to(HERE)} ({path.stat().st_size / 1e3:.0f} kB)", flush=True)


def stage_plots(a) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = list(range(10))
    for task, methods in (
        ("block2d", [("ES-CEM", "block2d_es"), ("NF-CEM K=1I", "block2d_nf_k1"), ("NF-CEM K=2I", "block2d_nf_k2"),
                     ("NF-CEM K=4I", "block2d_nf_k4"), ("ANN-PPO", "block2d_ppo")]),
        ("peg", [("ES-CEM", "peg_es"), ("NF-CEM K=4I", "peg_nf_k4"), ("ANN-PPO", "peg_ppo")]),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        any_ = False
        for label, prefix in methods:
            ret = _curves(prefix, seeds, "mean_return")
            suc = _curves(prefix, seeds, "success_rate")
            if ret is None:
                continue
            any_ = True
            _band(axes[0], ret, label)
            _band(axes[1], suc, label, clip=(0.0, 1.0))
        if not any_:
            plt.close(fig)
            continue
        axes[0].set_ylabel("mean return of the iteration's 15 episodes")
        axes[1].set_ylabel("success rate of the iteration's 15 episodes")
        for ax in axes:
            ax.set_xlabel("iteration")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8)
        fig.suptitle(f"{task}: mean +- std over seeds")
        fig.tight_layout()
        _save(fig, f"{task}_learning_curves.png")
        plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    any_ = False
    for name, label in (("both", "both (ES)"), ("icnn_only", "ICNN only (S = 1e-3 I fixed)"),
                        ("quadratic_only", "quadratic only (Psi = 0)")):
        ret = _curves(f"block2d_abl_{name}", seeds, "mean_return")
        suc = _curves(f"block2d_abl_{name}", seeds, "success_rate")
        if ret is None:
            continue
        any_ = True
        _band(axes[0], ret, label)
        _band(axes[1], suc, label, clip=(0.0, 1.0))
    if any_:
        axes[0].set_ylabel("mean return")
        axes[1].set_ylabel("success rate (samples)")
        for ax in axes:
            ax.set_xlabel("iteration")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=8)
        fig.suptitle("block2d ablation: mean +- std over seeds")
        fig.tight_layout()
        _save(fig, "block2d_ablation.png")
    plt.close(fig)
    _contours(plt, a)


def _contours(plt, a) -> None:
    import es_impedance as es
    from es_impedance.envs.block2d import BLOCK_WALLS
    from es_impedance.learn import make_policy, make_task
    from es_impedance.learn.baselines import NFPolicy, evaluate_population

    env = make_task("block2d")
    goal = np.array(env.config.goal)
    gx, gy = np.meshgrid(np.linspace(0.0, 1.0, 121), np.linspace(-1.0, 0.5, 151))
    X = np.stack([gx - goal[0], gy - goal[1]], axis=-1)
    cases = []
    s = a.contour_seed
    es_dir = RUNS / f"block2d_es_s{s}"
    if (es_dir / "final.safetensors").exists():
        p0 = make_policy("block2d", s)
        p1 = es.load_policy(es_dir / "final.safetensors")
        cases.append(("ES-CEM", p0, p1, "block2d_contour_es.png"))
    nf_dir = RUNS / f"block2d_nf_k2_s{s}"
    if (nf_dir / "final.safetensors").exists():
        cases.append(("NF-CEM K=2I", NFPolicy(2, stiffness=2.0, seed=s), NFPolicy.load(nf_dir / "final.safetensors"),
                      "block2d_contour_nf.png"))
    for label, p0, p1, name in cases:
        fig, axes = plt.subplots(1, 2, figsize=(10, 6))
        for ax, pol, title in ((axes[0], p0, "iteration 0 (initial mean)"), (axes[1], p1, "after the last iteration (final mean)")):
            V = pol.potential(X)
            ax.contourf(gx, gy, np.log10(V + 1e-6), levels=25, cmap="viridis")
            ax.contour(gx, gy, np.log10(V + 1e-6), levels=12, colors="k", linewidths=0.3)
            res = evaluate_population(env, pol, pol.get_params(), record=True)
            traj = res.trajectories.obs[0, :, :2] + goal
            ax.plot(traj[:, 0], traj[:, 1], "r-", lw=2, label="rollout (block centre)")
            ax.plot(*env.config.start, "wo", ms=6)
            ax.plot(*goal, "w*", ms=12)
            for (cx, cy), (hx, hy) in BLOCK_WALLS.values():
                ax.add_patch(plt.Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, color="0.6", ec="k"))
            ax.set_title(f"{title}\nreturn {res.returns[0]:.0f}, success {bool(res.success[0])}", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        axes[1].legend(fontsize=8, loc="upper left")
        fig.suptitle(f"{label}, seed {s}: log10 of the learned potential V_d with the mean policy's rollout")
        fig.tight_layout()
        _save(fig, name)
        plt.close(fig)


# ---------------------------------------------------------------------- report
def _final_table(prefix: str, seeds) -> dict | None:
    out = {"seeds": [], "final_success": [], "best_success": [], "final_return": [], "first_success_iteration": [],
           "last_iter_sample_success": [], "elapsed_s": []}
    for s in seeds:
        summ = _summary(RUNS / f"{prefix}_s{s}")
        rows = _rows(RUNS / f"{prefix}_s{s}")
        if summ is None or not rows:
            continue
        out["seeds"].append(s)
        if "final_mean" in summ:
            out["final_success"].append(bool(summ["final_mean"]["success"]))
            out["best_success"].append(bool(summ["best_sample"]["success"]))
            out["final_return"].append(float(summ["final_mean"]["return"]))
            out["first_success_iteration"].append(summ.get("first_mean_success_iteration"))
            out["elapsed_s"].append(float(summ["elapsed_s"]))
        else:  # PPO
            out["final_return"].append(float(rows[-1]["mean_return"]))
            out["elapsed_s"].append(float(summ.get("wall_s", rows[-1]["elapsed_s"])))
        out["last_iter_sample_success"].append(float(rows[-1]["success_rate"]))
        out["iterations"] = len(rows)
    return out if out["seeds"] else None


def stage_report(a) -> None:
    res = _load_results()
    seeds = list(range(10))
    L = ["# Experiment results", "",
         "Generated by `python experiments/run_all.py --stages report` from experiments/runs/ and",
         "experiments/results.json (hand-written notes: experiments/NOTES.md). The run directories are",
         "not kept in git: `python experiments/run_all.py --full` regenerates them; the deliverables of",
         "the default block and peg runs are in pretrained/ (with a SHA-256 manifest). Machine: 2 shared CPU cores.",
         "Success = the task's default criterion (block: insertion depth >= 25 mm; peg: >= 35 mm).", ""]
    L += ["## Final policies", "",
          "| task | method | seeds | iterations | final mean inserted | best sample inserted | final mean return (mean +- std) | first iteration the mean inserts | sample success at the last iteration (mean) | wall s per run (mean) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    methods = [("block2d", "ES-CEM", "block2d_es"), ("block2d", "NF-CEM K=1I", "block2d_nf_k1"),
               ("block2d", "NF-CEM K=2I", "block2d_nf_k2"), ("block2d", "NF-CEM K=4I (extra)", "block2d_nf_k4"),
               ("block2d", "NF-CEM K=2I, min std 0.02 (extra)", "block2d_nf_k2_minstd0.02"),
               ("block2d", "ANN-PPO", "block2d_ppo"),
               ("block2d", "ablation: both", "block2d_abl_both"), ("block2d", "ablation: ICNN only", "block2d_abl_icnn_only"),
               ("block2d", "ablation: quadratic only", "block2d_abl_quadratic_only"),
               ("peg", "ES-CEM", "peg_es"), ("peg", "NF-CEM K=4I", "peg_nf_k4"), ("peg", "ANN-PPO", "peg_ppo")]
    tables = {}
    for task, label, prefix in methods:
        t = _final_table(prefix, seeds)
        if t is None:
            L.append(f"| {task} | {label} | not run | | | | | | | |")
            continue
        tables[prefix] = t
        fr = np.array(t["final_return"])
        fs = f"{sum(t['final_success'])}/{len(t['final_success'])}" if t["final_success"] else "n/a (stochastic policy)"
        bs = f"{sum(t['best_success'])}/{len(t['best_success'])}" if t["best_success"] else "n/a"
        first = t["first_success_iteration"]
        L.append(f"| {task} | {label} | {','.join(map(str, t['seeds']))} | {t['iterations']} | {fs} | {bs} | "
                 f"{fr.mean():.0f} +- {fr.std():.0f} | {', '.join('-' if f is None else str(f) for f in first) if first else 'n/a'} | "
                 f"{np.mean(t['last_iter_sample_success']):.2f} | {np.mean(t['elapsed_s']):.1f} |")
    _store("tables", tables)
    figs = sorted(FIG.glob("*.png"))
    if figs:
        L += ["", "Figures (experiments/" + FIG.name + "/): " + ", ".join(f"`{f.name}`" for f in figs) + "."]
    gen = res.get("generalisation")
    L += ["", "## Generalisation (simulated peg, initial joint noise)", ""]
    if gen:
        L += [f"Policy `{gen['policy']}`, {gen['trials']} trials per sigma, noise draws numpy default_rng([{gen['noise_seed']}, trial]).", "",
              "| sigma (rad) | success (depth >= 35 mm) | success (x-y < 4 mm) | mean max depth (mm) | mean final distance (mm) | episodes with torque clipping | paper (physical robot) |",
              "|---|---|---|---|---|---|---|"]
        paper = {0.02: "100 %", 0.04: "80 %", 0.05: "60 %", 0.1: "33.3 %"}
        for r in gen["rows"]:
            L.append(f"| {r['sigma']} | {r['n_success_depth']}/{gen['trials']} ({100 * r['success_depth']:.1f} %) | "
                     f"{100 * r['success_distance']:.1f} % | {r['mean_max_depth_mm']:.1f} | {r['mean_final_distance_mm']:.1f} | "
                     f"{r['clipped_episodes']} | {paper.get(r['sigma'], '-')} |")
    else:
        L.append("not run")
    sys.path.insert(0, str(HERE))
    from robust import section as robust_section  # experiments/robust.py

    L += robust_section(res)
    ver = res.get("verify")
    L += ["", "## Verification", ""]
    if ver:
        n_ok = sum(r["passed"] for r in ver["es"])
        L += [f"`python -m verify FILE` (default budget) on every ES policy file of the results: {n_ok}/{len(ver['es'])} pass (exit status 0).", "",
              "| policy file | exit status | wall s |", "|---|---|---|"]
        L += [f"| {r['file']} | {r['rc']} | {r['wall_s']:.1f} |" for r in ver["es"]]
        if ver["nf"]:
            names = list(ver["nf"][0]["checks"])
            L += ["", "NF policies are not ES policies; `verify.certify(nf_policy, budget='quick')` on the final NF means:", "",
                  "| NF policy file | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
            for r in ver["nf"]:
                L.append(f"| {r['file']} | " + " | ".join("pass" if r["checks"][n]["passed"] else "FAIL" for n in names) + " |")
    else:
        L.append("not run")
    notes = HERE / "NOTES.md"
    if notes.exists():
        L += ["", notes.read_text().strip()]
    from report_sections import kept_sections  # experiments/report_sections.py

    L += kept_sections(REPORT.read_text() if REPORT.exists() else "")
    REPORT.write_text("\n".join(L) + "\n")
    print(f"wrote {REPORT.relative_to(HERE.parent)}", flush=True)




STAGES = {"es": stage_es, "nf": stage_nf, "ablation": stage_ablation, "generalisation": stage_generalisation,
          "verify": stage_verify, "plots": stage_plots, "report": stage_report}


def main() -> None:
    global RUNS, FIG, RESULTS_JSON, REPORT
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="2 seeds x 20 iterations, no peg training")
    mode.add_argument("--full", action="store_true", help="5 seeds x 100 iterations (the default)")
    ap.add_argument("--stages", nargs="+", choices=list(STAGES), default=list(STAGES))
    ap.add_argument("--seeds", type=int, nargs="*", default=None, help="block seeds (default 0-4)")
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--peg-seeds", type=int, nargs="*", default=None, help="peg ES-CEM seeds (default 0 1 2)")
    ap.add_argument("--nf-peg-seeds", type=int, nargs="*", default=None, help="peg NF-CEM seeds (default 0)")
    ap.add_argument("--nf-min-std", type=float, default=0.0, help="CEM std floor of the NF runs (extra diagnostic)")
    ap.add_argument("--nf-block-k", type=float, nargs="*", default=[1.0, 2.0], help="NF stiffness k on the block")
    ap.add_argument("--peg-policy", default=str(RUNS / "peg_es_s2" / "final.safetensors"))
    ap.add_argument("--trials", type=int, default=15)
    ap.add_argument("--noise-seed", type=int, default=0)
    ap.add_argument("--contour-seed", type=int, default=0)
    a = ap.parse_args()
    if a.quick:
        RUNS, FIG, RESULTS_JSON, REPORT = (HERE / "runs_quick", HERE / "figures_quick", HERE / "results_quick.json",
                                           HERE / "RESULTS_quick.md")
        if a.peg_policy == str(HERE / "runs" / "peg_es_s2" / "final.safetensors"):
            a.peg_policy = str(RUNS / "none.safetensors")
        a.seeds = a.seeds or [0, 1]
        a.iterations = a.iterations or 20
        a.peg_seeds = [] if a.peg_seeds is None else a.peg_seeds
        a.nf_peg_seeds = [] if a.nf_peg_seeds is None else a.nf_peg_seeds
    a.seeds = a.seeds if a.seeds is not None else [0, 1, 2, 3, 4]
    a.iterations = a.iterations or 100
    a.peg_seeds = [0, 1, 2] if a.peg_seeds is None else a.peg_seeds
    a.nf_peg_seeds = [0] if a.nf_peg_seeds is None else a.nf_peg_seeds
    RUNS.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for name in STAGES:
        if name in a.stages:
            t = time.perf_counter()
            STAGES[name](a)
            print(f"stage {name}: {time.perf_counter() - t:.1f} s", flush=True)
    print(f"total {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
