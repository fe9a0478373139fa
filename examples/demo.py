"""The main job on a built-in default: build an ES policy, certify it, plot it.

    python examples/demo.py [--out out/demo] [--seed 0]

1. Builds the paper's block-task architecture: ESPolicy(2, (16, 16), (8, 8)) (559
   parameters), saved to OUT/policy.safetensors.
2. Certifies it with ``verify.certify`` and prints the certificate (JSON in
   OUT/certificate.json).
3. Simulates a unit-mass system  x'' = u(x, x') - x'  (gravity-free, fully actuated,
   with the viscous friction of the paper's block scene) from
   several starts with RK4 at 100 Hz for 20 s and writes OUT/policy.png: the shaped
   potential V_d with the closed-loop paths, and the storage V = V_d + |v|^2 / 2 over
   time (it never increases: the system is passive and the policy dissipative).
Exits 1 when the certificate fails.
"""

from __future__ import annotations

import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import es_impedance as es  # noqa: E402
import verify  # noqa: E402


def simulate_unit_mass(policy: es.ESPolicy, x0: np.ndarray, dt: float = 0.01, steps: int = 2000,
                       friction: float = 1.0):
    """RK4 of x'' = u(x, x') - b x' (unit mass, viscous friction b in N s/m, like the
    block task's joint damping of 1) for starts x0 (N, dim), zero initial velocity.
    Returns positions (steps+1, N, dim), velocities, storage V (steps+1, N)."""
    x = np.array(x0, dtype=float)
    v = np.zeros_like(x)
    xs, vs = [x.copy()], [v.copy()]

    def f(x, v):
        return v, policy.action(x, v) - friction * v

    for _ in range(steps):
        k1x, k1v = f(x, v)
        k2x, k2v = f(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = f(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = f(x + dt * k3x, v + dt * k3v)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        xs.append(x.copy())
        vs.append(v.copy())
    xs, vs = np.array(xs), np.array(vs)
    storage = policy.potential(xs) + 0.5 * np.sum(vs * vs, axis=-1)
    return xs, vs, storage


def plot(policy, xs, storage, dt, path):
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.6))
    lim = 1.1 * max(1.0, np.abs(xs).max())
    g = np.linspace(-lim, lim, 161)
    X, Y = np.meshgrid(g, g)
    V = policy.potential(np.stack([X, Y], axis=-1))
    cs = ax0.contourf(X, Y, V, levels=30, cmap="viridis")
    fig.colorbar(cs, ax=ax0, label="V_d [J]")
    for n in range(xs.shape[1]):
        ax0.plot(xs[:, n, 0], xs[:, n, 1], color="w", lw=1.6)
        ax0.plot(*xs[0, n], "o", color="w", ms=5)
    ax0.plot(0, 0, "r*", ms=12, label="goal")
    ax0.set(xlabel="x1 [m]", ylabel="x2 [m]", title="Shaped potential and closed-loop paths")
    ax0.legend(loc="upper right")
    t = np.arange(storage.shape[0]) * dt
    for n in range(storage.shape[1]):
        ax1.plot(t, storage[:, n])
    ax1.set(xlabel="time [s]", ylabel="V = V_d + |v|^2/2 [J]", title="Storage function (non-increasing)")
    ax1.set_yscale("symlog", linthresh=1e-4)
    ax1.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    policy = es.ESPolicy(2, icnn_hidden=(16, 16), damping_hidden=(8, 8), seed=args.seed)
    print(f"policy: {policy}")
    ckpt = os.path.join(args.out, "policy.safetensors")
    es.save_policy(policy, ckpt)
    print(f"saved {ckpt}")

    cert = verify.certify(policy, seed=args.seed)
    print(cert)
    with open(os.path.join(args.out, "certificate.json"), "w") as fh:
        fh.write(cert.to_json())

    starts = np.array([[0.0, -0.6], [0.8, 0.3], [-0.7, 0.5], [-0.5, -0.8], [0.9, -0.9]])
    dt = 0.01
    xs, vs, storage = simulate_unit_mass(policy, starts, dt=dt)
    increase = float(np.max(np.diff(storage, axis=0)))
    print(f"closed loop: final |x| max {np.abs(xs[-1]).max():.2e} m, "
          f"largest one-step storage increase {increase:.2e} J (RK4 error scale)")
    png = os.path.join(args.out, "policy.png")
    plot(policy, xs, storage, dt, png)
    print(f"wrote {png}")
    return 0 if cert.ok else 1


if __name__ == "__main__":
    sys.exit(main())
