"""The pause probe: it sees a pause that is known to happen, its arithmetic, validation."""

import sys
import threading

import numpy as np
import pytest

from es_impedance.egm.pauses import PauseReport, measure_pauses
from es_impedance.exceptions import InvalidInputError


def _with_gil_hog(fn, interval=0.02):
    old = sys.getswitchinterval()
    sys.setswitchinterval(interval)
    stop = threading.Event()

    def hog():
        x = 0
        while not stop.is_set():
            x += 1

    th = threading.Thread(target=hog, daemon=True)
    th.start()
    try:
        return fn()
    finally:
        stop.set()
        th.join()
        sys.setswitchinterval(old)


def test_a_gil_hogging_thread_shows_up_as_pauses():
    """A second thread running pure Python holds the GIL for the switch interval (20 ms
    here): the spinning reader must report gaps of about that length."""
    report = _with_gil_hog(lambda: measure_pauses(0.5, threshold=1e-3))
    assert report.count(0.01) >= 3
    assert report.longest >= 0.015
    assert report.paused_fraction > 0.2


def test_report_arithmetic():
    r = PauseReport(10.0, 5e-4, None, np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.001, 0.005, 0.02, 0.0006]))
    assert r.count(0.004) == 2 and r.rate(0.004) == pytest.approx(0.2)
    assert r.longest == pytest.approx(0.02)
    assert r.paused_fraction == pytest.approx(0.0266 / 10.0)
    # pauses longer than 4 ms - 0.2 ms: 2 in 10 s -> 0.2/s x 0.2 ms
    assert r.expected_miss_fraction(2e-4) == pytest.approx(0.2 * 2e-4)
    other = PauseReport(10.0, 5e-4, 1, np.array([2.004, 3.5]), np.array([0.01, 0.001]))
    assert r.overlapping(other) == 1  # only the pause at 2.000-2.005 overlaps 2.004-2.014
    assert "2 > 4 ms" in r.summary()
    assert r.to_dict()["gaps"] == [0.001, 0.005, 0.02, 0.0006]


def test_pinned_children_report_per_cpu():
    reports = measure_pauses(0.2, cpus=[0])
    assert len(reports) == 1 and reports[0].cpu == 0 and reports[0].seconds == 0.2


@pytest.mark.parametrize("kwargs, match", [
    ({"seconds": 0.0}, "seconds"),
    ({"seconds": float("nan")}, "seconds"),
    ({"threshold": -1.0}, "threshold"),
    ({"seconds": 0.1, "cpus": [9999]}, "cpus"),
    ({"seconds": 0.1, "cpus": []}, "cpus"),
])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        measure_pauses(**kwargs)


def test_expected_miss_fraction_rejects_bad_compute():
    r = PauseReport(1.0, 5e-4, None, np.array([]), np.array([]))
    with pytest.raises(InvalidInputError, match="compute"):
        r.expected_miss_fraction(-1.0)
    assert r.expected_miss_fraction(1e-4) == 0.0



def test_command_line_exit_code_follows_the_longest_pause(capsys):
    from es_impedance.egm.pauses import main

    # a GIL-holding thread makes 20 ms pauses: a 4 ms deadline fails
    assert _with_gil_hog(lambda: main(["--seconds", "0.4", "--period", "0.004"])) == 1
    assert "NOT every" in capsys.readouterr().out
    # no pause of a 0.3 s run can exceed 10 s
    assert main(["--seconds", "0.3", "--period", "10"]) == 0
    assert "every 10000 ms deadline" in capsys.readouterr().out
