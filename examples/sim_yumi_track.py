"""A moving goal through an energy tank on the simulated YuMi right arm.

    python examples/sim_yumi_track.py [--out out/yumi_track] [--rate 1000] [--turns 2] [--after-jump 3]
                                      [--no-error-estimate]

The target runs on a circle (radius 5 cm, 0.2 Hz, in the y-z plane, two turns) while a
compliant wall (2000 N/m, 20 N s/m) cuts through the path; then it jumps 0.3 m. It is
streamed into the controller with ``set_goal`` at every control step and the controller
runs ``update``. Two runs of the same policy:

* with the tank (capacity 5 J, start 4 J, goal speed <= 0.25 m/s, velocity feed-forward):
  the goal follows the circle as far as the tank pays and the jump becomes a ramp;
* without the tank: ``set_goal`` jumps the goal to every new target (the controller's
  goal follows the target exactly, which is not covered by the passivity guarantee).

Prints the tracking error on the circle (RMS of |p - target|, over the samples where the
tank holds energy) for both, how the jump was executed (peak tool and goal speed, time to 1 cm)
and the energy ledger H(t) <= H(0) + err (H = storage + wall + tank). Writes
OUT/yumi_track.png: the tool path against the target, the tank level, the ledger.
Exits 1 when the tank run's ledger fails.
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
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.control.spec import NO_RATE_LIMITS  # noqa: E402
from es_impedance.closedloop.passive import Wall  # noqa: E402
from es_impedance.robots import load_robot  # noqa: E402
from es_impedance.closedloop.tracking import simulate_tracking  # noqa: E402

RADIUS, FREQ, TURNS = 0.05, 0.2, 2
JUMP = np.array([0.1, 0.2, -0.2])  # m, |JUMP| = 0.3 (forward, away from the wall, down)


def default_policy() -> es.ESPolicy:
    return es.ESPolicy(3, (24, 24), (12, 12), seed=0, eta_init=300.0, eta_bounds=(1e-3, 2000.0), d_min=15.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/yumi_track")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller rate (Hz)")
    ap.add_argument("--turns", type=float, default=TURNS, help="turns of the circle before the jump")
    ap.add_argument("--after-jump", type=float, default=3.0, help="simulated time after the jump (s)")
    ap.add_argument("--no-error-estimate", action="store_true", help="skip the half-timestep rerun (3x faster)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    arm = load_robot("yumi_right")
    policy = default_policy()
    p0, R0 = arm.forward_kinematics(arm.q_home)
    if not (args.turns > 0 and args.after_jump > 0):
        ap.error("--turns and --after-jump: expected numbers > 0")
    t_jump = args.turns / FREQ
    duration = t_jump + args.after_jump

    def target(t):
        if t >= t_jump:
            return p0 + JUMP
        a = 2 * np.pi * FREQ * t
        return p0 + RADIUS * np.array([0.0, np.cos(a) - 1.0, np.sin(a)])

    # the wall: plane y = p0_y - 0.07 (normal +y), cutting the circle's far side (y down to p0_y - 0.1)
    wall = Wall(point=p0 + np.array([0.0, -0.07, 0.0]), normal=np.array([0.0, 1.0, 0.0]), stiffness=2000.0,
                damping=20.0)
    err = None if args.no_error_estimate else "halving"
    tank = es.EnergyTank(5.0, 4.0)
    with_tank = CartesianESController(arm, policy, tank=tank, max_goal_speed=0.25, feedforward=True)
    no_tank = CartesianESController(arm, policy, **NO_RATE_LIMITS)  # the goal jumps to every target
    runs = {}
    for name, ctrl in (("tank", with_tank), ("no tank", no_tank)):
        runs[name] = simulate_tracking(ctrl, arm.q_home, target, duration=duration, rate=args.rate,
                                       environment=[wall], error_estimate=err)

    tr, nt = runs["tank"], runs["no tank"]
    circle = tr.times < t_jump
    has_energy = circle & (tr.tank_energy > 0.01 * tank.capacity)
    e_tank = np.linalg.norm(tr.tool_position - tr.target_position, axis=1)
    e_none = np.linalg.norm(nt.tool_position - nt.target_position, axis=1)
    rms = lambda e, sel: float(np.sqrt(np.mean(e[sel] ** 2)))  # noqa: E731
    print(f"circle r = {RADIUS * 100:.0f} cm at {FREQ} Hz through a 2000 N/m wall, controller at {args.rate:g} Hz")
    print(f"  tracking error (RMS |p - target| while the tank holds energy, {has_energy.sum() / circle.sum() * 100:.0f}% of the "
          f"circle): with tank {rms(e_tank, has_energy) * 1000:.1f} mm, without tank {rms(e_none, has_energy) * 1000:.1f} mm")
    print(f"  over the whole circle: with tank {rms(e_tank, circle) * 1000:.1f} mm, without tank "
          f"{rms(e_none, circle) * 1000:.1f} mm")
    after = tr.times >= t_jump
    for name, r in runs.items():
        dt = r.times[1] - r.times[0]
        speed = np.linalg.norm(np.diff(r.tool_position, axis=0), axis=1) / dt
        gsel = after[1:]
        near = np.flatnonzero(np.linalg.norm(r.tool_position[after] - (p0 + JUMP), axis=1) < 0.01)
        reach = f"{r.times[after][near[0]] - t_jump:.2f} s" if near.size else "never"
        s = r.summary()
        print(f"  {name:8s}: 0.3 m jump -> peak tool speed {speed[gsel].max():.2f} m/s, peak goal speed "
              f"{r.max_goal_speed:.3g} m/s, within 1 cm after {reach}; ledger H(t) <= H(0) + err: "
              f"{'holds' if r.ledger_holds else 'BROKEN'} (max H - H(0) = {s['energy_gain_J']:.3g} J, "
              f"err {s['error_estimate_J']:.2g} J); tank min {s['min_tank_energy_J']:.3g} J")

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    ax[0].plot(tr.target_position[:, 1], tr.target_position[:, 2], "k--", lw=1, label="target")
    ax[0].plot(tr.goal_position[:, 1], tr.goal_position[:, 2], "C2", lw=1, label="goal (tank)")
    ax[0].plot(tr.tool_position[:, 1], tr.tool_position[:, 2], "C0", label="tool (tank)")
    ax[0].plot(nt.tool_position[:, 1], nt.tool_position[:, 2], "C3", alpha=0.7, label="tool (no tank)")
    ax[0].axvline(wall.point[1], color="0.5", lw=4, alpha=0.4, label="wall")
    ax[0].set_xlabel("y (m)"); ax[0].set_ylabel("z (m)"); ax[0].set_aspect("equal", "datalim"); ax[0].legend(fontsize=8)
    ax[0].set_title("tool path vs goal")
    ax[1].plot(tr.times, tr.tank_energy, "C2")
    ax[1].axvline(t_jump, color="0.5", ls=":")
    ax[1].set_xlabel("t (s)"); ax[1].set_ylabel("tank energy (J)"); ax[1].set_title("tank level")
    ax[2].plot(tr.times, tr.ledger, "C0", label="H(t), tank")
    ax[2].plot(nt.times, nt.ledger, "C3", label="H(t), no tank")
    ax[2].axhline(tr.ledger[0] + tr.error_estimate, color="C0", ls="--", lw=1, label="H(0) + err (tank)")
    ax[2].axvline(t_jump, color="0.5", ls=":")
    ax[2].set_xlabel("t (s)"); ax[2].set_ylabel("J"); ax[2].set_title("energy ledger"); ax[2].legend(fontsize=8)
    fig.tight_layout()
    path = os.path.join(args.out, "yumi_track.png")
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0 if tr.ledger_holds else 1


if __name__ == "__main__":
    sys.exit(main())
