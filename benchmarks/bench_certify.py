"""Wall time of verify.certify() with default settings on the peg-task policy
(dim 3, ICNN (24, 24), damping (12, 12), 1236 parameters), and of the controller
certificate on the YuMi arm.

    python benchmarks/bench_certify.py [--repeats 3]

Target (issue 2): certify() <= 30 s on 2 cores. Figures are printed, never asserted;
the ratio printed is budget / measured.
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
    times = []
    for seed in range(args.repeats):
        t0 = time.perf_counter()
        cert = verify.certify(pi, seed=seed)
        times.append(time.perf_counter() - t0)
        assert cert.ok, cert
    med = float(np.median(times))
    print(f"certify(ESPolicy(3, (24, 24), (12, 12))), default budget: median {med:.2f} s over {args.repeats} seeds "
          f"(min {min(times):.2f}, max {max(times):.2f}); budget 30 s -> {30 / med:.1f}x headroom")
    res = {"certify_median_s": med}
    if not args.skip_controller:
        stiff = es.ESPolicy(3, (24, 24), (12, 12), seed=0, eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)
        t0 = time.perf_counter()
        ccert = verify.certify_controller(stiff, robot="yumi_right", rate=1000.0, seed=0)
        res["certify_controller_s"] = time.perf_counter() - t0
        print(f"certify_controller(yumi_right, 1 kHz), default settings: {res['certify_controller_s']:.2f} s "
              f"({'ok' if ccert.ok else 'FAILED'})")
    return res


if __name__ == "__main__":
    main()
