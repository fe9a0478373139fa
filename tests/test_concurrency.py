"""The controller owns one Pinocchio workspace: one thread at a time (issue 6: two
threads calling torque() gave 21 of 16,000 results wrong by up to 6.1 N m, silently)."""

import sys
import threading

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController


@pytest.fixture(scope="module")
def ctrl():
    robot = es.load_robot("yumi_right")
    pi = es.ESPolicy(3, (8, 8), (6, 6), seed=0)
    p, R = robot.forward_kinematics(robot.q_home)
    return CartesianESController(robot, pi, goal=(p + np.array([0.02, 0.0, -0.03]), R))


def test_a_second_thread_inside_the_controller_gets_a_clear_error(ctrl):
    """Deterministic: while one thread is inside (holds the guard), another thread's
    call raises ConcurrentUseError naming the rule. Fails when the guard is removed."""
    q, qd = ctrl.robot.q_home, np.zeros(7)
    caught = []

    def other():
        for call in (lambda: ctrl.torque(q, qd), lambda: ctrl.terms(q, qd), lambda: ctrl.set_goal(ctrl.goal_position),
                     lambda: ctrl._torque(q, qd), lambda: ctrl.update(q, qd, 1e-3),
                     lambda: ctrl._update(q, qd, 1e-3), lambda: ctrl.set_stiffness_scale(1.0)):
            try:
                call()
            except es.ConcurrentUseError as exc:
                caught.append(str(exc))

    with ctrl._use_lock:  # this thread is "inside"
        t = threading.Thread(target=other)
        t.start()
        t.join(10)
        ctrl.torque(q, qd)  # re-entrant for the thread that is inside
    assert len(caught) == 7 and "one CartesianESController" in caught[0] and "per thread" in caught[0]
    ctrl.torque(q, qd)  # free again


def test_two_threads_never_get_a_wrong_torque(ctrl):
    """Two threads hammer one controller with frequent GIL switches: every torque that
    is returned equals the single-threaded value exactly; the others raise."""
    rng = np.random.default_rng(0)
    qs = ctrl.robot.q_home + rng.normal(0, 0.3, (400, 7))
    qds = rng.normal(0, 0.5, (400, 7))
    expected = np.array([ctrl.torque(q, qd) for q, qd in zip(qs, qds)])
    results = {0: [], 1: []}
    errors = [0, 0]

    def work(k):
        for i in range(len(qs)):
            try:
                results[k].append((i, ctrl.torque(qs[i], qds[i])))
            except es.ConcurrentUseError:
                errors[k] += 1

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
    finally:
        sys.setswitchinterval(old)
    got = results[0] + results[1]
    assert len(got) + sum(errors) == 2 * len(qs)
    assert all(np.array_equal(tau, expected[i]) for i, tau in got)
