"""Speed of the ES policy: compiled fast path vs references, in one run.

    python benchmarks/bench_policy.py [--repeats N]

1. Single-state action(), dim 3, ICNN (24, 24), damping (12, 12): fast path vs the
   numpy reference vs torch autograd (TorchESPolicy.action).
2. Population: 15 policies x 1 state each in one population_action call vs a Python
   loop over 15 torch policies.
Targets (issue 2): single <= 20 us and >= 20x torch; population <= 60 us and >= 50x
the torch loop. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
from _timing import time_call, us  # noqa: E402

import es_impedance as es  # noqa: E402
from es_impedance.policy.torch_reference import TorchESPolicy  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3000)
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)

    pi = es.ESPolicy(3, icnn_hidden=(24, 24), damping_hidden=(12, 12), seed=0)
    x = rng.normal(scale=0.1, size=3)
    v = rng.normal(scale=0.1, size=3)
    tp = TorchESPolicy(pi)
    xt, vt = torch.tensor(x), torch.tensor(v)

    assert np.allclose(pi.action(x, v), tp.action(xt, vt).detach().numpy(), atol=1e-12)
    fast = time_call(lambda: pi.action(x, v), repeats=args.repeats, inner=10)
    ref_np = time_call(lambda: pi.action_reference(x, v), repeats=max(args.repeats // 10, 50))
    ref_t = time_call(lambda: tp.action(xt, vt), repeats=max(args.repeats // 10, 50))

    P = 15
    thetas = pi.get_params() + 0.2 * rng.normal(size=(P, pi.num_params))
    xs = rng.normal(scale=0.1, size=(P, 3))
    vs = rng.normal(scale=0.1, size=(P, 3))
    tpols = []
    for p in range(P):
        q = es.ESPolicy(3, icnn_hidden=(24, 24), damping_hidden=(12, 12), seed=0)
        q.set_params(thetas[p])
        tpols.append(TorchESPolicy(q))
    xts, vts = torch.tensor(xs), torch.tensor(vs)

    def torch_loop():
        return [tpols[p].action(xts[p], vts[p]) for p in range(P)]

    ref_loop = np.stack([u.detach().numpy() for u in torch_loop()])
    assert np.allclose(pi.population_action(thetas, xs, vs), ref_loop, atol=1e-12)
    pop = time_call(lambda: pi.population_action(thetas, xs, vs), repeats=args.repeats, inner=5)
    pop_ref = time_call(lambda: pi.population_action_reference(thetas, xs, vs), repeats=max(args.repeats // 10, 50))
    loop = time_call(torch_loop, repeats=max(args.repeats // 30, 30))

    res = {
        "single_fast_median_s": fast["median"],
        "single_fast_p99_s": fast["p99"],
        "single_numpy_ref_median_s": ref_np["median"],
        "single_torch_autograd_median_s": ref_t["median"],
        "single_speedup_vs_torch": ref_t["median"] / fast["median"],
        "population15_fast_median_s": pop["median"],
        "population15_numpy_ref_median_s": pop_ref["median"],
        "population15_torch_loop_median_s": loop["median"],
        "population_speedup_vs_torch_loop": loop["median"] / pop["median"],
    }
    print("ES policy, dim 3, ICNN (24, 24), damping (12, 12), num_params", pi.num_params)
    print(f"single action   fast {us(fast['median'])} (p99 {us(fast['p99'])})")
    print(f"                numpy reference {us(ref_np['median'])}   torch autograd {us(ref_t['median'])}")
    print(f"                speed-up vs torch autograd: {res['single_speedup_vs_torch']:.1f}x  (target >= 20x, <= 20 us)")
    print(f"population 15x1 fast {us(pop['median'])} (p99 {us(pop['p99'])})")
    print(f"                numpy reference {us(pop_ref['median'])}   loop over 15 torch policies {us(loop['median'])}")
    print(f"                speed-up vs torch loop: {res['population_speedup_vs_torch_loop']:.1f}x  (target >= 50x, <= 60 us)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


if __name__ == "__main__":
    main()
