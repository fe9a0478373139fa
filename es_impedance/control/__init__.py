"""The Cartesian ES controller of an arm (Jacobian transpose, joint damping, gravity
compensation) and what moves its goal and stiffness online.

    spec            ControllerSpec: what runs, as data (the one place the defaults live)
    controller      CartesianESController
    law             the law's terms and its numpy reference; law_kernel its compiled form
    terms           optional terms (posture, joint limits, torque saturation)
    tank            EnergyTank; goal_motion and goal_step_kernel move goals through it
    exclusive       one thread at a time inside a controller

Importing this package loads no Pinocchio or MuJoCo: the names below load on first use.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "ControllerSpec": "spec",
    "CartesianESController": "controller",
    "EnergyTank": "tank",
    "TankState": "tank",
    "UpdateInfo": "tank",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_LAZY)
