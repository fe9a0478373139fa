"""Cartesian ES impedance on a simulated arm (YuMi, Panda or your own), with a passive contact.

    python examples/sim_reach.py [--robot yumi_right | yumi_left | panda | panda_hand | arm.urdf]
                                 [--tool-frame FRAME] [--home Q1 .. Qn] [--armature A [..]]
                                 [--out out/ROBOT_reach] [--policy CHECKPOINT] [--rate 1000]

The tool moves from its home pose to a goal 12 cm to the side and 8 cm lower. On the way
it meets a compliant wall (a one-sided spring-damper plane, 2000 N/m) that it has to slide
along, and it carries a 0.3 kg payload its gravity compensation does not know about.
MuJoCo runs the physics with gravity on; the controller is sampled at ``--rate`` Hz.

``--robot`` takes a built-in name or the path of a URDF / MJCF file (``--tool-frame`` then
names its tool frame, default the leaf of its chain; ``--home`` and ``--armature`` are
``load_robot``'s overrides: a vendor's URDF carries no rotor armature). Writes OUT/ROBOT_reach.png (tool path, storage function, energy ledger) and prints the
policy certificate and the controller certificate (``verify``). Without ``--policy`` a
fresh ESPolicy(3, (24, 24), (12, 12)) with S = 80 N/m and d_min = 8 N s/m is used (an
untrained default policy with S = 0.1 N/m is too soft to hold the arm's pose).
Exits 1 when a certificate fails.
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
from es_impedance.closedloop.passive import Payload, Wall  # noqa: E402
from es_impedance.robots import load_robot, robot_names  # noqa: E402
from es_impedance.closedloop.simulate import simulate  # noqa: E402
from es_impedance.exceptions import command_line_warnings  # noqa: E402
from verify.__main__ import robot_overrides  # noqa: E402
from verify.controller import certify_controller  # noqa: E402


def default_policy() -> es.ESPolicy:
    return es.ESPolicy(3, (24, 24), (12, 12), seed=0, eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)


def reachable_goal(arm, p0, R0, offset, tries: int = 12) -> np.ndarray:
    """p0 + offset when the arm reaches it with the tool at R0 (inverse kinematics within
    the joint limits), else the offset shrunk by 0.7 per try (said on stdout): the example
    and its certificate only ever use a goal the arm reaches."""
    for k in range(tries):
        goal = p0 + offset * 0.7**k
        try:
            arm.ik(goal, R0, q0=arm.q_home)
        except es.InvalidInputError:
            continue
        if k:
            print(f"{arm.name}: the goal {np.round(offset * 100, 1).tolist()} cm from the tool is out of reach; "
                  f"using {np.round(offset * 0.7**k * 100, 1).tolist()} cm")
        return goal
    raise SystemExit(f"{arm.name}: no goal towards {offset.tolist()} m from the home tool pose is reachable; "
                     "pass another --home")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="yumi_right", help="built-in robot name or URDF / MJCF path")
    ap.add_argument("--tool-frame", default=None, help="tool frame of a model file given as --robot "
                                                        "(default: the leaf of its chain)")
    ap.add_argument("--home", type=float, nargs="+", default=None, metavar="Q",
                    help="home posture, one value per arm joint (rad or m; default: the loader's non-singular one)")
    ap.add_argument("--armature", type=float, nargs="+", default=None, metavar="A",
                    help="rotor inertia added to diag(M), one value or one per joint (kg m^2; URDFs carry none)")
    ap.add_argument("--out", default=None, help="output folder (default out/ROBOT_reach)")
    ap.add_argument("--policy", help="ESPolicy checkpoint (dim 3); default: a built-in policy")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller rate (Hz)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated time (s)")
    args = ap.parse_args(argv)
    overrides = robot_overrides(args)
    arm = load_robot(args.robot, **overrides)
    if overrides or args.robot not in robot_names():
        print(f"{arm.name}: tool frame {arm.tool_frame!r}, home {np.round(arm.q_home, 4).tolist()} ({arm.home_source})")
    out = args.out or os.path.join("out", f"{arm.name}_reach")
    os.makedirs(out, exist_ok=True)
    policy = es.load_policy(args.policy) if args.policy else default_policy()
    p0, R0 = arm.forward_kinematics(arm.q_home)
    goal = reachable_goal(arm, p0, R0, np.array([0.0, 0.12, -0.08]))
    # what runs is what is certified: one ControllerSpec builds the controller and is certified
    spec = es.ControllerSpec(robot=arm.spec or arm.name, goal_position=goal, goal_rotation=R0, rate=args.rate)
    ctrl = spec.build(policy, robot=arm)
    # a compliant wall 4 cm below the start, cutting through the straight path to the goal
    wall = Wall(point=p0 + np.array([0.0, 0.0, -0.04]), normal=np.array([0.0, 0.0, 1.0]), stiffness=2000.0, damping=20.0)
    payload = Payload(0.3)

    traj = simulate(ctrl, arm.q_home, duration=args.duration, rate=args.rate, environment=[wall], payload=payload)
    t = traj.times
    print(f"{arm.name} ({arm.nq} joints): closed loop {args.duration:.1f} s at {args.rate:.0f} Hz (physics dt {traj.timestep * 1e3:.2f} ms): "
          f"final position error {traj.position_error[-1] * 1e3:.1f} mm (held by the wall: the goal is beyond it), "
          f"orientation error {np.degrees(traj.orientation_error[-1]):.2f} deg")
    print(f"energy ledger: H(0) = {traj.ledger[0]:.3f} J, max H - H(0) = {traj.ledger.max() - traj.ledger[0]:.2e} J, "
          f"integration error estimate {traj.error_estimate:.2e} J, margin {traj.worst_margin:.2e} J "
          f"({'holds' if traj.ledger_holds else 'BROKEN'})")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    P = traj.tool_position
    ax.plot(P[:, 1], P[:, 2], lw=1.8, label="tool path")
    ax.plot(p0[1], p0[2], "go", label="start")
    ax.plot(goal[1], goal[2], "r*", ms=12, label="goal")
    ax.axhline(wall.point[2], color="k", lw=3, alpha=0.4, label="wall (z)")
    ax.set(xlabel="y [m]", ylabel="z [m]", title="Tool path (side view)")
    ax.axis("equal")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.plot(t, traj.storage, label="controller storage V")
    ax.plot(t, traj.ledger, label="H = V_ctrl + KE + U_payload + U_wall")
    ax.set(xlabel="time [s]", ylabel="energy [J]", title="Storage function")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[2]
    ax.plot(t, traj.ledger - traj.ledger[0], label="H(t) - H(0)")
    ax.plot(t, -traj.dissipated, "--", label="- dissipated(t)")
    ax.plot(t, traj.residual, label="residual H - H(0) + dissipated")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xlabel="time [s]", ylabel="energy [J]", title="Energy ledger (passivity: H(t) <= H(0))")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(f"{arm.name}: Cartesian ES impedance reach")
    fig.tight_layout()
    png = os.path.join(out, f"{arm.name}_reach.png")
    fig.savefig(png, dpi=110)
    plt.close(fig)
    print(f"wrote {png}")

    cert = verify.certify(policy, seed=0)
    print(cert)
    ccert = certify_controller(policy, spec=spec, seed=0)
    print(ccert)
    return 0 if (cert.ok and ccert.ok and traj.ledger_holds) else 1


if __name__ == "__main__":
    with command_line_warnings():  # each warning once, one line on stderr
        sys.exit(main())
