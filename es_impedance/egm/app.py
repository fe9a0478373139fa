"""``es-impedance yumi`` / ``examples/yumi/run_egm.py``: the Cartesian ES controller on a
YuMi arm over EGM (admittance mode), or against the loopback robot.

    es-impedance yumi --policy P.safetensors --arm right --robot-port 6512 --robot-ip 192.168.125.1
    es-impedance yumi --policy P.safetensors --arm right --robot-port 6512 --loopback

It builds its controller from a :class:`es_impedance.ControllerSpec` (arm, goal, rate) and
certifies exactly that spec first (``python -m verify CHECKPOINT --spec SPEC.json``: the
policy's checks and the Cartesian controller's on our arm model, at the virtual model's
integration rate); ``--certificate CERT.json`` reuses an existing certificate only when
``verify.read_certificate`` accepts it for this policy file and this spec (schema, every
check passed, the budget asked, every content digest, the structure re-derived from the
policy file); anything else is "certificate not used: <why>" and a fresh certification. It
refuses to start when the certificate fails, unless ``--force``, and warns when the pass is
only searched. Exit codes: 0 clean stop (duration or Ctrl-C), 2 bad input, 3 certificate
failed, 4 start refused, 5 safety stop.

Why one module of this length: it is the one command, its arguments, their checks and the
run, in the order the command performs them.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import subprocess
import sys

from .certificate_gate import certificate_gate

DEFAULT_PORTS = {"left": 6511, "right": 6512}
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


def add_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    ap.add_argument("--policy", required=True, help="policy checkpoint (.safetensors, dim 3)")
    ap.add_argument("--arm", choices=("right", "left"), default="right")
    ap.add_argument("--robot-port", type=int, default=None,
                    help="UDP port the robot sends EGM feedback to (default 6512 right, 6511 left; 0: any free port)")
    ap.add_argument("--bind", default=None,
                    help="interface to listen on (default: the PC's address on the route to --robot-ip; "
                         "--loopback uses 127.0.0.1); a non-loopback bind requires --robot-ip")
    ap.add_argument("--robot-ip", default=None,
                    help="the robot controller's address: feedback is accepted only from it (required unless "
                         "--loopback)")
    ap.add_argument("--busy-wait", action="store_true",
                    help="poll the socket instead of sleeping in select() (lower latency, one core at 100%%)")
    ap.add_argument("--loopback", action="store_true", help="run against a simulated robot on 127.0.0.1")
    ap.add_argument("--loopback-lag", type=float, default=0.012, help="simulated EGM lag (s)")
    ap.add_argument("--loopback-table", type=float, default=None, help="add a table with its top at this height (m)")
    ap.add_argument("--loopback-table-stiffness", type=float, default=None,
                    help="make the table a compliant surface of this contact stiffness (MuJoCo solref)")
    ap.add_argument("--loopback-force-sensor", action="store_true", help="simulate a wrist force/torque sensor")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="goal tool position (m, base frame)")
    group.add_argument("--goal-offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"), default=(0.0, 0.05, -0.05),
                       help="goal relative to the home tool position (m; default 0 0.05 -0.05)")
    ap.add_argument("--trajectory", default=None, metavar="CSV",
                    help="goal trajectory: CSV with columns t, x, y, z (s, m, base frame), streamed through an "
                         "energy tank (the first point is the first target; the last is held)")
    ap.add_argument("--tank-capacity", type=float, default=2.0, help="energy tank capacity with --trajectory (J)")
    ap.add_argument("--max-goal-speed", type=float, default=0.1, help="goal speed limit with --trajectory (m/s)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="run time (s; default: until Ctrl-C, or 8 s with --loopback)")
    ap.add_argument("--force", action="store_true", help="start even when the policy's certificate fails")
    ap.add_argument("--certify-budget", choices=("quick", "default", "thorough"), default="default")
    ap.add_argument("--certificate", default=None, metavar="CERT.json",
                    help="reuse this certificate when it passed for this policy file (SHA-256) and this controller "
                         "spec; otherwise certify the spec that will run (and write CERT.json if it does not exist)")
    ap.add_argument("--layout", choices=("yumi", "yumi_joints7"), default="yumi",
                    help="joint layout on the wire (default: j7 as externalJoints[0])")
    ap.add_argument("--start-tolerance-deg", type=float, default=2.0,
                    help="the robot must start within this of the home posture (deg)")
    ap.add_argument("--max-speed-fraction", type=float, default=0.5, help="reference speed limit / joint speed limits")
    ap.add_argument("--max-acceleration", type=float, default=10.0, help="reference acceleration limit (rad/s^2)")
    ap.add_argument("--tracking-limit-deg", type=float, default=5.7, help="reference kept this close to the robot (deg)")
    ap.add_argument("--hold-after-ms", type=float, default=8.0, help="feedback this late -> hold (ms)")
    ap.add_argument("--stop-after-s", type=float, default=1.0, help="feedback this late -> stop streaming (s)")
    ap.add_argument("--virtual-damping", type=float, default=None,
                    help="joint damping of the virtual model (N m s/rad; default the arm model's own)")
    ap.add_argument("--added-inertia", type=float, default=0.0,
                    help="inertia added to each joint of the virtual model (kg m^2): calmer contact")
    ap.add_argument("--wrench-frame", choices=("base", "tool"), default="base", help="frame of EGM measuredForce")
    ap.add_argument("--no-wrench", action="store_true", help="ignore measuredForce even when the robot sends it")
    ap.add_argument("--force-range", type=float, default=500.0,
                    help="the force sensor's rated range (N per force component): a measuredForce beyond it is "
                         "implausible (held, stopped if repeated) and never reaches the admittance")
    ap.add_argument("--torque-range", type=float, default=50.0,
                    help="the force sensor's rated moment range (N m per component), likewise")
    ap.add_argument("--realtime", type=int, default=None, metavar="PRIORITY",
                    help="run the control loop with the SCHED_FIFO real-time policy at this priority (Linux)")
    ap.add_argument("--events-json", default=None, help="write the safety events and timing summary here")
    ap.add_argument("--log-level", default="INFO",
                    help="level of the es_impedance loggers (other libraries keep theirs): " + ", ".join(LOG_LEVELS))
    return ap


def build_parser() -> argparse.ArgumentParser:
    return add_arguments(argparse.ArgumentParser(allow_abbrev=False, prog="run_egm.py", description=__doc__.split("\n\n")[0]))


RT_RUNTIME = "/proc/sys/kernel/sched_rt_runtime_us"


def rt_throttling(path: str = RT_RUNTIME) -> int | None:
    """Linux real-time throttling: the microseconds per second a SCHED_FIFO task may run
    (default 950000), -1 when off, None when unknown (not Linux)."""
    try:
        with open(path) as fh:
            return int(fh.read().strip())
    except (OSError, ValueError):
        return None


def _check_seconds(seconds) -> str | None:
    """None when --seconds is usable (absent, or finite and > 0), else the error text."""
    if seconds is None:
        return None
    if not math.isfinite(seconds) or seconds <= 0:
        return f"--seconds: expected a finite run time > 0 (s), got {seconds!r}"
    return None


def _end_child(proc) -> None:
    """Terminate the loopback robot process (kill it if it does not end in 5 s); report
    its stderr when it had died on its own."""
    early = proc.poll() is not None
    proc.terminate()
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
    if early:  # the loopback robot died on its own: show why
        proc.stderr_file.seek(0)
        print("loopback robot exited early:\n" + proc.stderr_file.read()[-2000:], file=sys.stderr)
    proc.stderr_file.close()


def _load_trajectory(args, robot, controller_cls, policy):
    """(GoalTrajectory, None) or (None, why): read and check --trajectory (every point
    within the arm's reach) and the tank / speed arguments, before any process or socket."""
    import math

    from ..exceptions import InvalidInputError
    from .trajectory import GoalTrajectory

    for name in ("tank_capacity", "max_goal_speed"):
        v = getattr(args, name)
        if not (isinstance(v, float) and math.isfinite(v) and v > 0):
            return None, f"--{name.replace('_', '-')}: expected a finite number > 0, got {v!r}"
    try:
        traj = GoalTrajectory.from_csv(args.trajectory)
        probe = controller_cls(robot, policy)
        for i, p in enumerate(traj.positions):
            try:
                probe.check_goal(p)
            except InvalidInputError as exc:
                return None, f"--trajectory: point {i} (t = {traj.times[i]:g} s): {exc}"
    except InvalidInputError as exc:
        return None, f"--trajectory: {exc}"
    return traj, None


def _check_output_path(path, option: str) -> str | None:
    """None when ``path`` can be written (its folder exists and is writable, it is not a
    folder, an existing file is writable), else the error text; nothing is created."""
    import os

    if path is None:
        return None
    if str(path) == "":
        return f"{option}: expected a file path, got ''"
    if os.path.isdir(path):
        return f"{option}: {path!r} is a folder, expected a file path"
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        return f"{option}: the folder {folder!r} does not exist (it is not created)"
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        return f"{option}: {path!r} is not writable"
    return None


LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class StderrHandler(logging.StreamHandler):
    """A StreamHandler that writes to the ``sys.stderr`` of the moment it emits (not the one
    of the moment it was made): a replaced or closed stderr (a test's capture, a redirected
    console) never turns a log record into a "Logging error" traceback."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ / setStream assign it: always sys.stderr
        pass


def configure_logging(level: str, stream=None) -> logging.Handler:
    """Send the ``es_impedance`` loggers' records at ``level`` (one of LOG_LEVELS) and above
    to ``stream`` (default: sys.stderr as it is when each record is written) with LOG_FORMAT. Only the
    ``es_impedance`` logger is configured: the root logger and other libraries' loggers
    (OpenGL, MuJoCo, numba, ...) keep their own settings, so their INFO records are not
    printed. Calling it again replaces the handler it installed; returns that handler."""
    if str(level).upper() not in LOG_LEVELS:
        raise ValueError(f"log level: expected one of {', '.join(LOG_LEVELS)}, got {level!r}")
    logger = logging.getLogger("es_impedance")
    for h in list(logger.handlers):
        if getattr(h, "es_impedance_cli", False):
            logger.removeHandler(h)
    handler = StderrHandler() if stream is None else logging.StreamHandler(stream)
    handler.es_impedance_cli = True
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logger.addHandler(handler)
    logger.setLevel(getattr(logging, str(level).upper()))
    return handler


def check_arguments(args) -> str | None:
    """Every check of the ``yumi`` arguments that needs no model, policy or socket, before
    anything starts or is written: the run time, --realtime's priority range, --log-level,
    --loopback-lag, --force-range and the output paths (--events-json; --certificate when it
    will be written). None when they are usable, else the one-line error text."""
    why = _check_seconds(args.seconds)
    if why:
        return why
    if args.realtime is not None:
        import os

        lo, hi = 1, 99  # SCHED_FIFO on Linux
        if hasattr(os, "sched_get_priority_min") and hasattr(os, "SCHED_FIFO"):
            lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= args.realtime <= hi:
            return f"--realtime: expected a SCHED_FIFO priority in {lo}..{hi}, got {args.realtime}"
    if str(args.log_level).upper() not in LOG_LEVELS:
        return f"--log-level: expected one of {', '.join(LOG_LEVELS)}, got {args.log_level!r}"
    lag = args.loopback_lag
    if not (math.isfinite(lag) and 0.0 <= lag <= 1.0):
        return f"--loopback-lag: expected a simulated EGM lag in [0, 1] s, got {lag!r}"
    for name in ("force_range", "torque_range"):
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v > 0):
            return f"--{name.replace('_', '-')}: expected a finite rated range > 0, got {v!r}"
    why = _check_output_path(args.events_json, "--events-json")
    if why:
        return why
    cert = getattr(args, "certificate", None)
    if cert is not None:
        import os

        if not os.path.exists(cert):  # certified and written there
            why = _check_output_path(cert, "--certificate")
            if why:
                return why
    return None


def run(args) -> int:
    why = check_arguments(args)
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    if not args.loopback and args.robot_ip is None:
        print("error: --robot-ip: required for a real robot (EGM is unauthenticated UDP: without it the first "
              "sender on the network would own the session); or use --loopback", file=sys.stderr)
        return 2
    if args.realtime is not None and args.busy_wait:
        budget = rt_throttling()
        if budget is not None and budget >= 0:
            print(f"error: --realtime with --busy-wait: a real-time task that never sleeps is stopped by the kernel "
                  f"for {(1_000_000 - budget) / 1000:.0f} ms of every second ({RT_RUNTIME} = {budget}), which "
                  f"misses EGM cycles; use one of the two (or disable RT throttling on a dedicated machine)",
                  file=sys.stderr)
            return 2
    import numpy as np

    from ..control.controller import CartesianESController
    from ..control.spec import ControllerSpec
    from ..exceptions import ESImpedanceError
    from ..policy.files import load_policy
    from ..robots import load_robot

    from .admittance import VirtualModelConfig
    from .control import ImpedanceLoop, try_realtime
    from .errors import StartRefused
    from .safety import SafetyConfig
    from .session import EGMSession
    from .conversions import layout_from_name
    from .trajectory import TrackingError

    configure_logging(args.log_level)
    policy = load_policy(args.policy)
    if getattr(policy, "dim", None) != 3:
        print(f"error: the policy must be translational (dim 3), got dim {policy.dim}", file=sys.stderr)
        return 2
    virtual = VirtualModelConfig(damping=args.virtual_damping, added_inertia=args.added_inertia,
                                 wrench_frame=args.wrench_frame, use_wrench=not args.no_wrench)
    rate = virtual.substeps / SafetyConfig().period  # the controller runs at every substep
    robot = load_robot(f"yumi_{args.arm}")
    safety = SafetyConfig(
        hold_after=args.hold_after_ms / 1000.0,
        stop_after=args.stop_after_s,
        max_speed=args.max_speed_fraction * np.asarray(robot.velocity_limit),
        max_acceleration=args.max_acceleration,
        tracking_limit=np.radians(args.tracking_limit_deg),
        start_tolerance=np.radians(args.start_tolerance_deg),
        force_range=args.force_range,
        torque_range=args.torque_range,
    )
    safety.resolved(robot)  # bad safety arguments fail here, before certifying, any process or socket
    trajectory = None
    if args.trajectory is not None:  # likewise a bad trajectory
        if args.goal is not None:
            print("error: --trajectory: give either --goal or --trajectory", file=sys.stderr)
            return 2
        trajectory, why = _load_trajectory(args, robot, CartesianESController, policy)
        if why:
            print(f"error: {why}", file=sys.stderr)
            return 2
    p_home, R_home = robot.forward_kinematics(robot.q_home)
    goal = np.asarray(args.goal, dtype=np.float64) if args.goal else p_home + np.asarray(args.goal_offset)
    # the controller is built from the spec that is certified (joint limits are the
    # virtual model's inelastic stop, see SafetyConfig.joint_margin)
    options = {}
    if trajectory is not None:
        # start with the goal where the arm is; the trajectory is streamed through the tank
        goal = p_home
        options = {"tank": {"capacity": args.tank_capacity, "initial": 0.5 * args.tank_capacity},
                   "max_goal_speed": args.max_goal_speed, "feedforward": True}
    spec = ControllerSpec(robot=f"yumi_{args.arm}", goal_position=goal, goal_rotation=R_home, rate=rate,
                             options=options)
    try:
        controller = spec.build(policy, robot=robot)
    except ESImpedanceError as exc:
        print(f"error: the controller cannot be built: {exc}", file=sys.stderr)
        return 2
    if not certificate_gate(args.policy, spec, args.certify_budget, args.force, getattr(args, "certificate", None)):
        print("refusing to start: the policy is not certified (use --force to override)", file=sys.stderr)
        return 3
    if trajectory is not None:
        goal = trajectory.positions[-1]
    port = DEFAULT_PORTS[args.arm] if args.robot_port is None else args.robot_port
    if args.loopback:
        host = "127.0.0.1"
    else:
        from .session import interface_towards

        host = args.bind if args.bind is not None else interface_towards(args.robot_ip, port)
    seconds = args.seconds if args.seconds is not None else (8.0 if args.loopback else None)
    proc = None
    with EGMSession(port, host=host, layout=layout_from_name(args.layout), robot_ip=args.robot_ip,
                    busy_wait=getattr(args, "busy_wait", False)) as session:
        if trajectory is None:
            aim = f"goal {np.round(goal, 4).tolist()} m"
        else:
            aim = (f"trajectory of {trajectory.times.size} points over {trajectory.duration:g} s, first target "
                   f"{np.round(trajectory.positions[0], 4).tolist()} m, last {np.round(goal, 4).tolist()} m")
        print(f"EGM session on {session.host}:{session.port} ({args.arm} arm, layout {args.layout}); {aim}")
        if args.loopback:
            from .loopback import spawn_loopback_process

            proc = spawn_loopback_process(
                session.port, (seconds or 600.0) + 5.0, arm=args.arm, lag=args.loopback_lag,
                table_top=args.loopback_table, table_stiffness=args.loopback_table_stiffness,
                force_sensor=args.loopback_force_sensor,
            )
        try:  # from here on every exit path (errors included) ends the loopback robot
            loop = ImpedanceLoop(controller, session, mode="admittance", safety=safety, virtual=virtual)
            try:
                loop.start(q_expected=robot.q_home)
            except StartRefused as exc:
                print(f"start refused ({exc.reason}): {exc}", file=sys.stderr)
                return 4
            except KeyboardInterrupt:
                print("interrupted before streaming started", file=sys.stderr)
                return 0
            if args.realtime is not None:
                why = try_realtime(args.realtime)
                print("real-time priority " + ("set" if why is None else f"not set ({why})"))
            print("streaming (Ctrl-C stops cleanly)", flush=True)
            on_cycle = None
            tracking = None
            if trajectory is not None:
                period = SafetyConfig().period
                t_first = float(trajectory.times[0])
                controller.set_goal(trajectory.position(t_first))
                tracking = TrackingError(trajectory)

                def on_cycle(lp):
                    # the measured tool against this cycle's target, then the next cycle's target
                    fb = lp.last_feedback
                    if fb is not None:
                        tracking.add(t_first + (lp.cycles - 1) * period, robot.forward_kinematics(fb.q)[0])
                    lp.controller.set_goal(trajectory.position(t_first + lp.cycles * period))
            result = loop.run(duration=seconds, on_cycle=on_cycle)
        finally:
            if proc is not None:
                _end_child(proc)
    kinds: dict[str, int] = {}
    for ev in result.events:
        kinds[ev["kind"]] = kinds.get(ev["kind"], 0) + 1
    st = result.stats
    print(f"stopped: {result.reason} after {result.cycles} cycles ({result.duration:.2f} s)")
    if st.get("cycles"):
        print(f"compute per cycle: median {st['median'] * 1e3:.3f} ms, p99 {st['p99'] * 1e3:.3f} ms, "
              f"max {st['max'] * 1e3:.3f} ms; compute > period in {100 * st['missed_fraction']:.2f} % of cycles; "
              f"feedback packets superseded unread {100 * st['skipped_fraction']:.2f} %")
    print(f"safety events: {kinds}")
    if trajectory is not None:
        print(f"trajectory: the controller's goal at {np.round(controller.goal_position, 4).tolist()} m (last "
              f"target {np.round(trajectory.positions[-1], 4).tolist()} m); tank {controller.tank.energy:.3g} J of "
              f"{controller.tank.capacity:g} J")
        if tracking.count:
            print(f"tracking error |tool - target(t)| (measured joints, {tracking.count} cycles): "
                  f"RMS {1e3 * tracking.rms:.2f} mm, max {1e3 * tracking.max:.2f} mm")
    fb = loop.last_feedback
    if fb is not None:
        p, _ = robot.forward_kinematics(fb.q)
        what = "goal" if trajectory is None else "the last target"
        print(f"tool distance to {what} (measured joints): {1e3 * np.linalg.norm(p - goal):.2f} mm")
    if args.events_json:
        with open(args.events_json, "w") as fh:
            json.dump({"reason": result.reason, "cycles": result.cycles, "stats": st, "events": result.events}, fh,
                      indent=1)
    return 0 if result.clean else 5


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from ..exceptions import ESImpedanceError

    try:
        return run(args)
    except (ESImpedanceError, ValueError, OSError) as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
