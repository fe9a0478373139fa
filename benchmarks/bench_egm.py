"""Per-cycle compute of the EGM admittance controller at 250 Hz against the loopback robot:

    python benchmarks/bench_egm.py [--seconds 60] [--lag 0.012]

The loopback robot (MuJoCo + ABB-like inner loop) runs in its own process, as a real
robot controller would, and sends EgmRobot feedback every 4 ms to 127.0.0.1; the
controller (EGMSession + ImpedanceLoop, admittance mode, 2 substeps) answers each packet.
Compute per cycle = from the feedback packet being readable to the correction being sent
(receive + parse, checks, model update, policy, integration, send). The goal moves every
3 s so the arm keeps moving. Reported: median, p99, max; deadlines missed = cycles whose
compute exceeded the 4 ms period, and, separately, feedback packets superseded unread
(the controller read two at once: scheduling of either process on a shared machine);
robot-side overruns; then an offline breakdown of one cycle's stages with the compiled
path (numba policy and integrator) vs the numpy reference path, as ratios. Targets
(issue 5): 0 misses at 4 ms, p99 compute <= 0.5 ms. Figures are printed, never asserted.

The feedback gate (issue 22: every packet judged against the band of all accepted packets
over elapsed time, a rate budget, the force range and rate) is timed next to the gate it
replaced (the per-packet check, kept here as :class:`OldFeedbackGate` for the comparison
only), in the same run: offline per packet, and in the warm whole-cycle loop, alternating
blocks of cycles with either gate (target: p99 of the whole cycle unchanged within noise).
The warm loop feeds packets back to back, faster than a robot's EGM rate, so its rate
budget is opened (``feedback_rate_margin`` 1e3): the gate does the same work per packet.

Before the loop, the machine's own floor is measured in the same run
(:func:`es_impedance.egm.pauses.measure_pauses`): a bare clock-reading loop on every CPU
at once. Its rate of pauses longer than 4 ms times the loop's mean compute is the miss
fraction to expect from the machine alone, printed next to the observed one; pauses
seen on both CPUs at once are pauses of the whole (virtual) machine.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import time_call, us  # noqa: E402

import es_impedance as es  # noqa: E402
from es_impedance.control.controller import CartesianESController  # noqa: E402
from es_impedance.egm.admittance import VirtualArm  # noqa: E402
from es_impedance.egm.control import ImpedanceLoop, try_realtime  # noqa: E402
from es_impedance.egm.loopback import spawn_loopback_process  # noqa: E402
from es_impedance.egm.pauses import measure_pauses  # noqa: E402
from es_impedance.egm.plausibility import FeedbackGate  # noqa: E402
from es_impedance.egm.safety import SafetyConfig  # noqa: E402
from es_impedance.egm.session import EGMSession  # noqa: E402
from es_impedance.egm.wire import decode_robot_message, encode_robot_message  # noqa: E402

GOALS = np.array([[0.03, 0.04, -0.05], [-0.03, 0.06, 0.0], [0.04, -0.03, -0.04], [0.0, 0.0, 0.0]])


class OldFeedbackGate(FeedbackGate):
    """The plausibility check before issue 22, for timing only: each packet against the
    last accepted one with one period of slack granted per packet (a volley passes it),
    the tracking window; no rate budget, no force check."""

    def check(self, fb):
        q = fb.q
        if self.last_q is not None:
            dt = max(0.0, float(fb.received) - self.last_t)
            allowed = self.speed * (dt + self.period) + self.margin
            jump = np.abs(q - self.last_q)
            if not (jump <= allowed).all():
                i = int(np.argmax(np.where(np.isfinite(jump), jump - allowed, np.inf)))
                return ("implausible_motion", f"joint {i} moved {jump[i]:.4f} rad in {1e3 * dt:.1f} ms")
        if self.tracking is not None and self.reference is not None and self._disagree_since is not None:
            err = np.abs(q - self.reference)
            if not (err <= self.tracking + self.margin).all() and fb.received - self._disagree_since > self.window:
                return ("implausible_tracking", "away from the reference")
        return None

    def commit(self, fb):
        self.last_q = np.array(fb.q, dtype=np.float64)
        self.last_t = float(fb.received)
        self.since_accept = 0
        self.streak += 1
        if self.tracking is not None and self.reference is not None:
            if (np.abs(fb.q - self.reference) <= self.tracking + self.margin).all():
                self._disagree_since = None
            elif self._disagree_since is None:
                self._disagree_since = float(fb.received)


def gate_cost(arm, repeats: int) -> dict:
    """check + commit of one plausible packet (joints, pose, force), new gate and old."""
    from es_impedance.egm.wire import Feedback

    safety = SafetyConfig(feedback_rate_margin=1e3).resolved(arm)
    out = {}
    for label, cls in (("gate check + commit (issue 22)", FeedbackGate), ("gate check + commit (old)", OldFeedbackGate)):
        g = cls(safety, arm.velocity_limit)
        g.check_force = True
        g.reference = arm.q_home.copy()
        t = [0.0]
        force = np.array([0.0, 0.0, 5.0, 0.0, 0.1, 0.0])

        def one():
            t[0] += 0.004
            fb = Feedback(q=arm.q_home, received=t[0], force=force)
            if g.check(fb) is None:
                g.commit(fb)

        out[label] = time_call(one, repeats)
    return out


def policy(path):
    if path:
        return es.load_policy(path)
    return es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0)


def live_run(ctrl, seconds: float, lag: float, realtime: int | None = None, busy_wait: bool = False,
             pin: bool = False, robot_spin: float = 0.0) -> dict:
    arm = ctrl.robot
    p0, R0 = arm.forward_kinematics(arm.q_home)
    with EGMSession(0, host="127.0.0.1", busy_wait=busy_wait) as session:
        proc = spawn_loopback_process(session.port, seconds + 10.0, lag=lag, spin=robot_spin or None)
        if pin:  # controller on the first allowed CPU, the robot on the last
            cpus = sorted(os.sched_getaffinity(0))
            os.sched_setaffinity(proc.pid, {cpus[-1]})
            os.sched_setaffinity(0, {cpus[0]})
        rt = None
        if realtime is not None:
            rt = try_realtime(realtime)
            if rt is None:
                rt = try_realtime(realtime, proc.pid)
        try:
            loop = ImpedanceLoop(ctrl, session, safety=SafetyConfig(start_timeout=10.0))
            loop.start(q_expected=arm.q_home)
            t0 = time.monotonic()
            state = {"goal": -1}

            def move_goal(lp):
                k = int((time.monotonic() - t0) // 3.0) % len(GOALS)
                if k != state["goal"]:
                    lp.controller.set_goal(p0 + GOALS[k], R0)
                    state["goal"] = k

            res = loop.run(duration=seconds, on_cycle=move_goal)
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=10)
            proc.stderr_file.close()
    robot = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    summary = loop.stats.summary(loop.period)
    summary.update(
        reason=res.reason,
        holds=len(loop.log.of_kind("hold")),
        rejected=dict(session.rejected),
        robot_overruns=robot.get("overruns"),
        robot_cycles=robot.get("cycles"),
        robot_tick_lateness_p99=robot.get("tick_lateness_p99"),
        realtime="off" if realtime is None else ("on" if rt is None else f"failed ({rt})"),
        pinned=pin,
    )
    return summary


def breakdown(ctrl, repeats: int) -> dict:
    """Offline per-stage timing of one cycle, compiled vs numpy reference virtual step."""
    arm = ctrl.robot
    p, R = arm.forward_kinematics(arm.q_home)
    buf = encode_robot_message(seqno=1, tm=4, q=arm.q_home, pose=(p, R), planned_q=arm.q_home, clock=time.time())
    safety = SafetyConfig().resolved(arm)
    va = VirtualArm(ctrl, safety)
    va.reset(arm.q_home + 0.05)
    ref = VirtualArm(ctrl, safety, compiled=False)
    ref.reset(arm.q_home + 0.05)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    with EGMSession(0, host="127.0.0.1") as s:
        s._robot_addr = rx.getsockname()
        q = arm.q_home
        out = {
            "decode EgmRobot (parse + SI)": time_call(lambda: decode_robot_message(buf), repeats),
            "virtual step (compiled)": time_call(lambda: (va.reset(arm.q_home + 0.05), va.step(None)), repeats),
            "virtual step (numpy reference)": time_call(lambda: (ref.reset(arm.q_home + 0.05), ref.step(None)), repeats),
            "send EgmSensor (library)": time_call(lambda: s.send_reference(q, q), repeats),
        }
    rx.close()
    return out


def warm_cycle(ctrl, n: int, gates=("new",), blocks: int = 1) -> dict:
    """The whole cycle (receive, parse, checks, virtual model, send) in a tight loop: a
    local socket feeds the next packet right after each answer, so nothing waits and the
    caches stay warm. The difference to the live median is the price of sleeping between
    packets on this machine (caches, other processes), not code. ``gates``: run the loop
    with each of these gates ("new": FeedbackGate, "old": OldFeedbackGate), alternating in
    ``blocks`` blocks of n / blocks cycles each; returns {gate: summary}."""
    import threading

    arm = ctrl.robot
    p, R = arm.forward_kinematics(arm.q_home)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    seq = [0]
    with EGMSession(0, host="127.0.0.1") as s:
        def send():
            seq[0] += 1
            tx.sendto(encode_robot_message(seqno=seq[0], tm=4 * seq[0], q=arm.q_home, pose=(p, R),
                                           clock=time.time()), ("127.0.0.1", s.port))

        def feeder():
            for _ in range(12):
                send()
                time.sleep(0.004)

        loop = ImpedanceLoop(ctrl, s, safety=SafetyConfig(feedback_rate_margin=1e3))
        made = {"new": loop.gate}
        if "old" in gates:
            old = OldFeedbackGate(loop.safety, arm.velocity_limit)
            old.check_force = loop.gate.check_force
            made["old"] = old
        th = threading.Thread(target=feeder)
        th.start()
        loop.start()
        th.join()
        while s.receive(0.01) is not None:
            pass
        samples = {g: [] for g in gates}
        for b in range(blocks * len(gates)):
            name = gates[b % len(gates)]
            gate = made[name]
            gate.reset(loop.last_feedback)
            gate.reference = loop.gate.reference
            loop.gate = s.gate = gate
            loop.stats.compute.clear()
            loop.stats.receive.clear()
            for _ in range(max(1, n // blocks)):
                send()
                reason = loop.step()
                if reason is not None:
                    raise RuntimeError(f"warm loop stopped: {reason}")
                tx.recvfrom(65536)
            samples[name].append((list(loop.stats.compute), list(loop.stats.receive)))
        out = {}
        for name, parts in samples.items():
            loop.stats.compute[:] = [x for c, _ in parts for x in c]
            loop.stats.receive[:] = [x for _, r in parts for x in r]
            out[name] = loop.stats.summary(loop.period)
        loop.gate = s.gate = made["new"]
    tx.close()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--lag", type=float, default=0.012, help="loopback EGM lag (s)")
    ap.add_argument("--policy", default=None, help="checkpoint (default: a fixed-seed ESPolicy)")
    ap.add_argument("--repeats", type=int, default=3000)
    ap.add_argument("--realtime", type=int, default=None, metavar="PRIORITY",
                    help="SCHED_FIFO priority for the controller and the loopback robot (needs privileges)")
    ap.add_argument("--busy-wait", action="store_true", help="EGMSession(busy_wait=True): poll instead of select()")
    ap.add_argument("--pin", action="store_true", help="pin the controller and the loopback robot to different CPUs")
    ap.add_argument("--robot-spin", type=float, default=1e-3,
                    help="the loopback robot polls its clock this long (s) before each tick (0: sleeps)")
    ap.add_argument("--pause-seconds", type=float, default=15.0, help="length of the machine pause probe (s)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    arm = es.load_robot("yumi_right")
    ctrl = CartesianESController(arm, policy(args.policy))
    ctrl.torque(arm.q_home, np.zeros(7))
    period = 0.004
    print(f"EGM admittance loop, {args.seconds:.0f} s at 250 Hz against the loopback robot (separate process), "
          f"lag {1e3 * args.lag:.0f} ms; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    probes = measure_pauses(args.pause_seconds, cpus="all")
    print("machine floor (a bare clock-reading loop on every CPU at once, before the run):")
    for r in probes:
        print(f"  {r.summary(period)}")
    if len(probes) > 1:
        print(f"  gaps > {1e3 * probes[0].threshold:g} ms on CPU {probes[0].cpu} that overlap one on CPU "
              f"{probes[1].cpu}: {probes[0].overlapping(probes[1])} of {probes[0].count(0.0)} (the whole VM paused)")
    rate4 = float(np.mean([r.rate(period) for r in probes]))
    live = live_run(ctrl, args.seconds, args.lag, args.realtime, args.busy_wait, args.pin, args.robot_spin)
    print(f"real-time priority: {live['realtime']}; waiting: {'busy (poll)' if args.busy_wait else 'select()'}; "
          f"pinned to CPUs: {'yes' if args.pin else 'no'}")
    late = live["robot_tick_lateness_p99"]
    print(f"cycles {live['cycles']}  (robot sent {live['robot_cycles']} cycles, robot overruns {live['robot_overruns']}, "
          f"robot tick lateness p99 {us(late) if late is not None else 'n/a'}, robot spin {us(args.robot_spin)})")
    print(f"compute per cycle: median {us(live['median'])}   p99 {us(live['p99'])}   max {us(live['max'])}")
    print(f"  of which receive + parse: median {us(live['receive_median'])}   p99 {us(live['receive_p99'])}")
    print(f"  p99 / period = {live['p99'] / period:.3f}   median / period = {live['median'] / period:.3f}   "
          f"(target p99 <= 0.5 ms: {'met' if live['p99'] <= 5e-4 else 'NOT met'})")
    print(f"deadlines missed (compute > 4 ms): {live['over_period']} of {live['cycles']} "
          f"= {100 * live['over_period'] / max(1, live['cycles']):.3f} %  (target 0: "
          f"{'met' if live['over_period'] == 0 else 'NOT met'})")
    expected = rate4 * live["mean"]
    print(f"  expected from the machine's pauses alone: {rate4:.2f} pauses > 4 ms per s x mean compute "
          f"{us(live['mean'])} = {100 * expected:.3f} %  (observed / expected = "
          f"{live['over_period'] / max(1, live['cycles']) / expected if expected else float('nan'):.1f}x)")
    if "latency_median" in live:
        print(f"kernel arrival -> command sent: median {us(live['latency_median'])}   p99 {us(live['latency_p99'])}"
              f"   over 4 ms: {live['latency_over_period']} "
              f"({100 * live['latency_over_period'] / max(1, live['cycles']):.3f} %)")
    print(f"feedback packets superseded unread: {live['skipped_packets']} ({100 * live['skipped_fraction']:.2f} %); "
          f"watchdog holds {live['holds']}; rejected {live['rejected']}")
    stages = breakdown(ctrl, args.repeats)
    print("one cycle, offline (median / p99):")
    for name, t in stages.items():
        print(f"  {name:<34} {us(t['median'])}  {us(t['p99'])}")
    c, r = stages["virtual step (compiled)"], stages["virtual step (numpy reference)"]
    print(f"  reference / compiled virtual step: {r['median'] / c['median']:.2f}x")
    gates = gate_cost(arm, args.repeats)
    for name, t in gates.items():
        print(f"  {name:<34} {us(t['median'])}  {us(t['p99'])}")
        stages[name] = t
    g_new, g_old = gates["gate check + commit (issue 22)"], gates["gate check + commit (old)"]
    extra = g_new["median"] - g_old["median"]
    print(f"  new / old gate: median {g_new['median'] / g_old['median']:.2f}x, p99 {g_new['p99'] / g_old['p99']:.2f}x; "
          f"the new gate costs {us(abs(extra)).strip()} {'more' if extra > 0 else 'less'} per cycle "
          f"({abs(extra) / period * 100:.2f} % of the period)")
    total = sum(t["median"] for k, t in stages.items() if "reference" not in k and "(old)" not in k)
    print(f"  stage sum {us(total)} = {total / period:.3f} of the 4 ms period")
    both = warm_cycle(ctrl, 2 * args.repeats, gates=("new", "old"), blocks=6)
    warm, warm_old = both["new"], both["old"]
    print(f"whole cycle, warm tight loop, new gate: median {us(warm['median'])}   p99 {us(warm['p99'])}   "
          f"(live median / warm median = {live['median'] / warm['median']:.2f}x)")
    print(f"whole cycle, warm tight loop, old gate: median {us(warm_old['median'])}   p99 {us(warm_old['p99'])}   "
          f"(same run, alternating blocks)")
    print(f"  new / old whole cycle: median {warm['median'] / warm_old['median']:.3f}x, "
          f"p99 {warm['p99'] / warm_old['p99']:.3f}x")
    result = {"live": live, "stages": stages, "warm_cycle": warm, "warm_cycle_old_gate": warm_old,
              "pauses": [r.to_dict() for r in probes]}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    return result


if __name__ == "__main__":
    main()
