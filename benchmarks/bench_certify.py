"""Default-budget wall time of verify.certify() and verify.certify_controller() for the
paper-size policy (dim 3, ICNN (24, 24), damping (12, 12), 1236 parameters, freshly
initialised) on the YuMi arm, and the evaluations per second of each check.

    python benchmarks/bench_certify.py [--repeats 3] [--skip-controller]

Target (issue 9, kept by issue 21): <= 30 s each on 2 cores. Figures are printed, never
asserted. The same run times the new default budget against the reference path of before
issue 21 (the ``OLD`` budget below: no domain searches for minimum_at_goal, damping, action
and passivity, no random restarts, 4096 C^1 segments with 64 bisected) and prints both, the
ratio, each check's time in both, the 30 s budget over the new time (headroom), the domain
falsifier's share and the machine's load average (the machine is shared: compare only figures
of the same run). With the controller: certify_controller at 1 kHz, and the discrete-time
check alone with the new scan (perturbed starts, screened rates) against the scan of before
(one start, every rate in full).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import es_impedance as es
import verify

#: the reference path: the default budget with the searches issue 21 added switched off
OLD = verify.BUDGETS["default"].replace(cover_minimum=0, cover_damping=0, cover_action=0, cover_passivity=0,
                                       restarts=0, continuity=4096, suspects=64)


def _time(pi, budget, repeats):
    times, certs = [], []
    for seed in range(repeats):
        t0 = time.perf_counter()
        cert = verify.certify(pi, seed=seed, budget=budget)
        times.append(time.perf_counter() - t0)
        certs.append(cert)
        assert cert.ok and cert.proved, cert
    return float(np.median(times)), times, certs[int(np.argsort(times)[len(times) // 2])]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-controller", action="store_true")
    args = ap.parse_args(argv)
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    verify.certify(pi, seed=0, budget="quick")  # warm-up: compile kernels, import hypothesis
    load0 = os.getloadavg()
    med_old, times_old, cert_old = _time(pi, OLD, args.repeats)
    med, times, cert = _time(pi, "default", args.repeats)
    load1 = os.getloadavg()
    evals = cert.evaluations
    print(f"load average {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} before, "
          f"{load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f} after (1 / 5 / 15 min, {os.cpu_count()} cores)")
    print(f"certify(ESPolicy(3, (24, 24), (12, 12))), reference path (before issue 21): median {med_old:.2f} s over "
          f"{args.repeats} seeds (min {min(times_old):.2f}, max {max(times_old):.2f})")
    print(f"certify(ESPolicy(3, (24, 24), (12, 12))), default budget: median {med:.2f} s over {args.repeats} seeds "
          f"(min {min(times):.2f}, max {max(times):.2f}); new / reference {med / med_old:.2f}x; {evals} evaluations, "
          f"{evals / med:,.0f} evaluations/s; budget 30 s -> {30 / med:.1f}x headroom; result {cert.status_line()}")
    print(f"    {'check':<26} {'new':>8} {'evals':>9} {'evals/s':>12}   {'reference':>9} {'evals':>9}")
    for c in cert.checks.values():
        o = cert_old.checks[c.name]
        print(f"    {c.name:<26} {c.seconds:6.2f} s {c.evaluations:>9} {c.evaluations / max(c.seconds, 1e-9):>12,.0f}"
              f"   {o.seconds:7.2f} s {o.evaluations:>9}")
    fz = sum(c.details.get("falsifier", {}).get("evaluations", 0) for c in cert.checks.values())
    print(f"    domain falsifier: {fz} of the {evals} evaluations")
    print("    coverage (positions, convexity): " + cert.checks["convexity"].details["coverage"]["statement"])
    res = {"certify_median_s": med, "certify_reference_median_s": med_old, "certify_evaluations": evals,
           "certify_evals_per_s": evals / med, "load_average": [load0, load1]}
    if not args.skip_controller:
        from es_impedance.control.controller import CartesianESController
        from verify.controller import check_discrete_time

        t0 = time.perf_counter()
        ccert = verify.certify_controller(pi, robot="yumi_right", rate=1000.0, seed=0)
        took = time.perf_counter() - t0
        res["certify_controller_s"] = took
        n = sum(c.evaluations for c in ccert.checks.values())
        print(f"certify_controller(fresh paper-size policy, yumi_right, 1 kHz), default budget: {took:.2f} s "
              f"({'ok' if ccert.ok else 'FAILED'}; budget 30 s -> {30 / took:.1f}x headroom)")
        for c in ccert.checks.values():
            print(f"    {c.name:<26} {c.seconds:6.2f} s  {c.kind:<10} {c.evidence}")
        res["certify_controller_samples"] = n
        # the discrete-time check alone: the new scan against the scan of before issue 21
        # (one start, every rate in full), same controller, same run
        ctrl = CartesianESController(es.load_robot("yumi_right"), pi)
        seed_dt = verify.check_seed(0, "discrete_time")
        t0 = time.perf_counter()
        new = check_discrete_time(ctrl, 1000.0, seed_dt, starts=verify.BUDGETS["default"].rate_starts)
        t_new = time.perf_counter() - t0
        t0 = time.perf_counter()
        old = check_discrete_time(ctrl, 1000.0, seed_dt, starts=1, screen=False)
        t_old = time.perf_counter() - t0
        res.update({"discrete_time_s": t_new, "discrete_time_reference_s": t_old})
        print(f"discrete_time at 1 kHz: {t_new:.2f} s with {verify.BUDGETS['default'].rate_starts} perturbed starts per "
              f"rate (screened scan) vs {t_old:.2f} s for the reference (one start, every rate in full): "
              f"{t_new / t_old:.2f}x; {'ok' if new.passed else 'FAILED'} / {'ok' if old.passed else 'FAILED'}")
    return res


if __name__ == "__main__":
    main()
