"""Why CEM does not find the block's "right" start (0.9, -0.3), and that the energy-shaping
law class can insert from it (issue 13; RESULTS.md "Robust training").

    python experiments/block_right_start.py            # ~1 min on one core

1. The learned field is direction-only. Psi is an ICNN without biases (smooth ReLU), so
   beyond the smoothing scale Psi(2e) = 2 Psi(e) and -grad Psi depends on the direction of
   e from the goal only; S is diagonal. Printed: grad Psi at e and 2e, and the force along
   the back wall's right face (block centre x = 0.6) of the named-start policy, whose
   y-component changes sign about where the block comes to rest.
2. Needle in the search. Random ES policies (fresh initialisations plus N(0, s^2) per
   parameter, s = 0.25 ... 2) rolled out from the three named starts and from (0.9, -0.45),
   below the wall's corner: how many insert from each.
3. The class can do it. A hand-built law of the same family, u = -grad Psi(e) - d v with the
   convex smooth-max potential Psi(e) = tau logsumexp(G e / tau) (four force pieces G, N)
   and constant damping d (N s / m), passive by construction, inserts from the right start
   in the same MuJoCo scene by going under the walls (it does not insert from the other two
   starts: the 2 mm slot needs a field whose y-force changes sign on the slot axis).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: the hand-built law of item 3: force pieces G (4, 2) in N, tau in J, damping in N s / m
HAND_G = np.array([[-2.2046, -1.9397], [3.2048, -4.4868], [12.6376, 1.4957], [-2.2046, 1.0266]])
HAND_TAU, HAND_DAMPING = 0.0107, 2.4814


def smooth_max_rollout(env, G: np.ndarray, tau: float, d: float, starts: np.ndarray):
    """Episodes of u = -grad[tau logsumexp(G e / tau)] - d v from ``starts`` (E, 2) through
    the task's own rollout hooks (same physics and criteria as the ES policies)."""
    batch = env.episode_batch(np.asarray(starts, dtype=np.float64), 0, True)
    for _ in range(env.horizon):
        x, v = batch.observe()
        z = x @ G.T / tau
        w = np.exp(z - z.max(axis=1, keepdims=True))
        w /= w.sum(axis=1, keepdims=True)
        batch.step(-(w @ G) - d * v)
    return batch.finish(True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300, help="random policies per std")
    ap.add_argument("--policy", default=str(HERE / "runs" / "block2d_named_s0" / "final.safetensors"))
    a = ap.parse_args(argv)

    import es_impedance as es
    from es_impedance.envs.block2d import Block2DInsertion
    from es_impedance.envs.rollout import prepare_population, rollout_starts
    from es_impedance.learn.tasks import make_policy

    env = Block2DInsertion()
    goal = env.goal
    if Path(a.policy).exists():
        pol = es.load_policy(a.policy)
        net = pol.potential_net
        print(f"1. {a.policy}: S = {pol.stiffness.round(3).tolist()} N/m")
        for e in ([0.2, -0.3], [0.5, -0.2]):
            e = np.array(e)
            print(f"   grad Psi(e) {net.grad(e[None])[0].round(3).tolist()}  grad Psi(2e) {net.grad(2 * e[None])[0].round(3).tolist()}"
                  f"  (e = {e.tolist()} m)")
        print("   force u(x, 0) along the back wall's right face (block centre x = 0.6 m):")
        for y in np.arange(-0.40, 0.21, 0.05):
            e = np.array([0.6, y]) - goal
            u = pol.action(e[None], np.zeros((1, 2)))[0]
            print(f"     y = {y:+.2f} m  direction {np.degrees(np.arctan2(e[1], e[0])):+6.1f} deg  u = {u.round(2).tolist()} N")

    starts = np.array([*Block2DInsertion(start="default,upper_left,right").nominal_starts(), [0.9, -0.45]])
    labels = ["default", "upper_left", "right", "(0.9, -0.45)"]
    rng = np.random.default_rng(1)
    template = make_policy("block2d", 0)
    print(f"2. random ES policies, {a.samples} per std: how many insert from {', '.join(labels)}")
    for s in (0.25, 0.5, 1.0, 2.0):
        th = np.array([make_policy("block2d", 1000 + i).get_params() for i in range(a.samples)])
        th += s * rng.standard_normal(th.shape)
        res = rollout_starts(env, prepare_population(template, th, 2, "random"), starts, threads=1)
        print(f"   std {s}: {res.success.reshape(a.samples, len(starts)).sum(axis=0).tolist()}")

    from scipy.optimize import minimize

    def psi(e):
        z = HAND_G @ e / HAND_TAU
        return HAND_TAU * (z.max() + np.log(np.exp(z - z.max()).sum()))

    e_min = minimize(psi, np.zeros(2), method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-10}).x
    print(f"3. hand-built smooth-max law (convex Psi, minimum at e = {(1e3 * e_min).round(1).tolist()} mm from the goal)")
    res = smooth_max_rollout(env, HAND_G, HAND_TAU, HAND_DAMPING, starts[:3])
    print("   inserted", dict(zip(labels, res.success.tolist())),
          "max depth mm", (1e3 * res.max_depth).round(1).tolist())
    path = res.trajectories.obs[2, ::20, :2] + goal
    print("   right start path (every 0.2 s):", [tuple(p) for p in path.round(2).tolist()])


if __name__ == "__main__":
    main()
