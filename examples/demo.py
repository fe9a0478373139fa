"""The main job on a built-in default: train an ES policy on the paper's 2-D block
insertion with CEM, certify it, plot it.

    python examples/demo.py [--out out/demo] [--seed 0] [--iterations 100]

1. Trains ESPolicy(2, (16, 16), (8, 8)) (559 parameters) on Block2DInsertion with the
   paper's CEM (15 samples, 3 elites, 100 iterations; initial std 0.25) into OUT/run
   (resumable; logs, best and final policies as .safetensors).
2. Certifies the final policy with ``verify.certify`` and prints the certificate
   (JSON in OUT/certificate.json).
3. Writes OUT/demo.png: the learned shaped potential V_d over the workspace with the slot
   walls and closed-loop block paths from three starts, for the initial policy
   (iteration 0) and the trained one; and the learning curve (return and success of the
   CEM mean policy per iteration).
Exits 1 when the certificate fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

import es_impedance as es  # noqa: E402
import verify  # noqa: E402
from es_impedance.envs.block2d import BLOCK_STARTS, BLOCK_WALLS  # noqa: E402
from es_impedance.learn import make_policy, make_task, train  # noqa: E402

STARTS = ("default", "upper_left", "right")


def rollouts(env, policy, theta):
    """Block-centre paths (3, T + 1, 2) in world coordinates and success flags."""
    paths, ok = [], []
    for name in STARTS:
        res = env.rollout_population(policy, theta[None], record=True, start=name)
        paths.append(res.trajectories.obs[0, :, :2] + env.goal)
        ok.append(bool(res.success[0]))
    return np.array(paths), ok


def draw(ax, policy, paths, ok, goal, title):
    g = np.linspace(-0.05, 1.05, 151), np.linspace(-0.95, 0.45, 151)
    X, Y = np.meshgrid(*g)
    V = policy.potential(np.stack([X - goal[0], Y - goal[1]], axis=-1))
    cs = ax.contourf(X, Y, np.log10(V + 1e-4), levels=30, cmap="viridis")
    plt.colorbar(cs, ax=ax, label="log10(V_d + 1e-4) [J]")
    for (cx, cy), (sx, sy) in BLOCK_WALLS.values():
        ax.add_patch(Rectangle((cx - sx, cy - sy), 2 * sx, 2 * sy, color="0.85", ec="k"))
    for path, success, name in zip(paths, ok, STARTS):
        ax.plot(path[:, 0], path[:, 1], color="w" if success else "tab:red", lw=1.8)
        ax.plot(*BLOCK_STARTS[name], "o", color="w", ms=5)
    ax.plot(*goal, "r*", ms=12)
    ax.set(xlabel="x [m]", ylabel="y [m]", title=title + "\nwhite: inserted, red: not (trained from (0.4, -0.7))",
           aspect="equal")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=100)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    t0 = time.perf_counter()

    def progress(row, total):
        if row["iteration"] % 10 == 9 or row["iteration"] == total - 1:
            print(f"  iteration {row['iteration'] + 1:3d}/{total}: mean-policy return "
                  f"{row['mean_policy_return']:9.1f}, sample success {row['success_rate']:.2f}")

    print(f"training ES-CEM on the 2-D block insertion (seed {args.seed}, {args.iterations} iterations)")
    result = train(os.path.join(args.out, "run"), "block2d", seed=args.seed, iterations=args.iterations, progress=progress)
    print(f"trained in {time.perf_counter() - t0:.1f} s; final mean policy: {result.final_evaluation}")

    policy = es.load_policy(os.path.join(args.out, "run", "final.safetensors"))
    cert = verify.certify(policy, seed=args.seed)
    print(cert)
    with open(os.path.join(args.out, "certificate.json"), "w") as fh:
        fh.write(cert.to_json())

    env = make_task("block2d")
    initial = make_policy("block2d", seed=args.seed)
    paths0, ok0 = rollouts(env, initial, initial.get_params())
    paths1, ok1 = rollouts(env, policy, policy.get_params())
    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    draw(axes[0], initial, paths0, ok0, env.goal, "Iteration 0 (initial policy)")
    draw(axes[1], policy, paths1, ok1, env.goal, f"After {args.iterations} CEM iterations")
    it = [r["iteration"] + 1 for r in result.rows]
    ax = axes[2]
    ax.plot(it, [r["mean_policy_return"] for r in result.rows], label="return of the CEM mean")
    ax.plot(it, [r["max_return"] for r in result.rows], alpha=0.6, label="best sample")
    ax.set(xlabel="CEM iteration", ylabel="episode return", title="Learning curve (start (0.4, -0.7))")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(it, [r["success_rate"] for r in result.rows], "g--", alpha=0.7, label="sample success rate")
    ax2.set(ylabel="success rate", ylim=(-0.05, 1.05))
    ax.legend(loc="lower right", fontsize=8)
    ax2.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    png = os.path.join(args.out, "demo.png")
    fig.savefig(png, dpi=100)
    plt.close(fig)
    print(f"trained policy inserts from {sum(ok1)}/3 starts ({', '.join(STARTS)}); wrote {png}")
    return 0 if cert.ok else 1


if __name__ == "__main__":
    sys.exit(main())
