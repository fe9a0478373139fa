"""The block's geodesic distance: vectorised query vs a serial per-point reference, and its
share of a training iteration.

    python benchmarks/bench_geodesic.py [--points 27600] [--reference-points 1000]

1. ``GeodesicDistance(points)`` (separating-axis visibility over points x corners in numpy)
   against a serial reference: for each point and corner a Liang-Barsky clip of the segment
   against every box in plain Python, then the cheapest visible corner. Both on the same
   uniform points of the block's workspace; the values are compared (max abs difference) and
   the per-point times printed with their ratio.
2. One CEM iteration's batched rollout of the three named starts (K = 3, 45 samples + the
   mean = 138 episodes of 200 steps) with the euclidean and with the geodesic reward: the
   geodesic's extra time per iteration.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from es_impedance.envs.block2d import Block2DInsertion
from es_impedance.envs.rollout import prepare_population, rollout_starts
from es_impedance.learn import make_policy


def _clip_enters(a, b, lo, hi, graze=1e-9) -> bool:
    """True when segment a -> b passes through the open box (lo, hi) for longer than graze."""
    t0, t1 = 0.0, 1.0
    for k in range(2):
        d = b[k] - a[k]
        if abs(d) < graze:
            if not (lo[k] + graze < a[k] < hi[k] - graze):
                return False
            continue
        u, v = (lo[k] - a[k]) / d, (hi[k] - a[k]) / d
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
    return (t1 - t0) * math.hypot(b[0] - a[0], b[1] - a[1]) > 1e-6


def reference(g, points: np.ndarray) -> np.ndarray:
    """Serial geodesic distances of points that lie outside every box."""
    out = np.empty(len(points))
    for i, p in enumerate(points):
        best = math.inf
        for v, dv in zip(g.vertices, g.vertex_distance):
            if not any(_clip_enters(p, v, lo, hi) for lo, hi in g.boxes):
                best = min(best, math.hypot(v[0] - p[0], v[1] - p[1]) + dv)
        out[i] = best
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=27600, help="points of the vectorised query (200 x 138)")
    ap.add_argument("--reference-points", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args(argv)

    env = Block2DInsertion(reward_distance="geodesic", start="default,upper_left,right")
    g = env.geodesic
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.0, -1.0], [1.0, 0.5], (4 * args.points, 2))
    pts = pts[~g._inside(pts).any(axis=1)][: args.points]  # the reference has no move-out step
    fast = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        d_fast = g(pts)
        fast.append(time.perf_counter() - t0)
    sub = pts[: args.reference_points]
    t0 = time.perf_counter()
    d_ref = reference(g, sub)
    t_ref = (time.perf_counter() - t0) / len(sub)
    t_fast = float(np.median(fast)) / len(pts)
    print(f"geodesic query, {len(pts)} points: {1e3 * t_fast * len(pts):.1f} ms median of {args.repeats} "
          f"({1e6 * t_fast:.2f} us per point)")
    print(f"serial reference, {len(sub)} points: {1e6 * t_ref:.1f} us per point; ratio {t_ref / t_fast:.0f}x; "
          f"max |difference| {np.abs(d_fast[: len(sub)] - d_ref).max():.2e} m")

    pi = make_policy("block2d", 0)
    thetas = pi.get_params() + 0.25 * rng.standard_normal((46, pi.num_params))
    starts = env.nominal_starts()
    envs = {name: Block2DInsertion(reward_distance=name, start="default,upper_left,right")
            for name in ("euclidean", "geodesic")}
    pop = prepare_population(pi, thetas, 2, "block2d")
    times = {name: [] for name in envs}
    for _ in range(args.repeats):  # interleaved, so a change of machine load hits both
        for name, e in envs.items():
            t0 = time.perf_counter()
            rollout_starts(e, pop, starts)
            times[name].append(time.perf_counter() - t0)
    walls = {name: float(np.median(t)) for name, t in times.items()}
    for name, w in walls.items():
        print(f"one iteration's rollout (138 episodes), {name} reward: {1e3 * w:.0f} ms median of {args.repeats}")
    extra = walls["geodesic"] - walls["euclidean"]
    print(f"geodesic reward: {1e3 * extra:+.0f} ms per iteration ({100 * extra / walls['euclidean']:.0f} %)")


if __name__ == "__main__":
    main()
