"""Default-budget wall time of verify.certify() and verify.certify_controller() for the
paper-size policy (dim 3, ICNN (24, 24), damping (12, 12), 1236 parameters, freshly
initialised) on the YuMi arm, and the evaluations per second of each check.

    python benchmarks/bench_certify.py [--repeats 3] [--skip-controller]

Target (issue 9): <= 30 s each on 2 cores. Figures are printed, never asserted; the ratio
printed is the 30 s budget over the measured time (headroom), and the domain falsifier's
share of certify (the new searches against the rest of the checks, same run).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import es_impedance as es
import verify


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-controller", action="store_true")
    args = ap.parse_args(argv)
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    verify.certify(pi, seed=0, budget="quick")  # warm-up: compile kernels, import hypothesis
    times, certs = [], []
    for seed in range(args.repeats):
        t0 = time.perf_counter()
        cert = verify.certify(pi, seed=seed)
        times.append(time.perf_counter() - t0)
        certs.append(cert)
        assert cert.ok and cert.proved, cert
    med = float(np.median(times))
    cert = certs[int(np.argsort(times)[len(times) // 2])]
    evals = cert.evaluations
    print(f"certify(ESPolicy(3, (24, 24), (12, 12))), default budget: median {med:.2f} s over {args.repeats} seeds "
          f"(min {min(times):.2f}, max {max(times):.2f}); {evals} evaluations, {evals / med:,.0f} evaluations/s; "
          f"budget 30 s -> {30 / med:.1f}x headroom; result {cert.status_line()}")
    for c in cert.checks.values():
        print(f"    {c.name:<26} {c.seconds:6.2f} s  {c.evaluations:>8} evals  {c.evaluations / max(c.seconds, 1e-9):>12,.0f} /s")
    fz = sum(c.details.get("falsifier", {}).get("evaluations", 0) for c in cert.checks.values())
    print(f"    domain falsifier: {fz} of the {evals} evaluations")
    res = {"certify_median_s": med, "certify_evaluations": evals, "certify_evals_per_s": evals / med}
    if not args.skip_controller:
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
    return res


if __name__ == "__main__":
    main()
