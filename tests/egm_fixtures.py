"""Fixtures shared by the EGM loopback tests (controller and loopback robot in one process)."""

import sys

import pytest

import es_impedance as es


@pytest.fixture(scope="module")
def arm():
    return es.load_robot("yumi_right")


@pytest.fixture(scope="module", autouse=True)
def short_gil_slices():
    # controller and robot share one interpreter here: hand the GIL over more often
    old = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    yield
    sys.setswitchinterval(old)


def stiff_policy():
    return es.ESPolicy(3, (16, 16), (8, 8), seed=0, eta_init=60.0, eta_bounds=(1e-3, 200.0), d_min=8.0)
