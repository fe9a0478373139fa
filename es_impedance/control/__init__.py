"""The Cartesian ES controller of an arm (Jacobian transpose, joint damping, gravity
compensation) and what moves its goal and stiffness online.

    spec            ControllerSpec: what runs, as data; DEFAULTS, the one place the defaults live
    model           ControllerModel (immutable: robot, policy, gains, terms, limits)
    state           ControllerState (copyable: goal, target, stiffness scale, tank, last update)
    step            torque(model, state, q, qdot), terms_at(...): the law step, compiled or numpy
    goal_motion     update(model, state, q, qdot, dt) -> (tau, state): the goal step
    controller      CartesianESController, the object over one model and one state
    law             the law's functions and their numpy twins; law_kernel their compiled form
    terms           optional terms (posture, joint limits, torque saturation)
    tank            EnergyTank; goal_step_kernel the compiled goal step that moves goals through it
    exclusive       one thread at a time inside a controller
    impedance       an arm's Cartesian inertia; the damping of a given damping ratio

Importing this package loads no Pinocchio or MuJoCo: the names below load on first use.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "ControllerSpec": "spec",
    "DEFAULTS": "spec",
    "NO_RATE_LIMITS": "spec",
    "ControllerModel": "model",
    "ControllerState": "state",
    "torque": "step",
    "terms_at": "step",
    "update": "goal_motion",
    "CartesianESController": "controller",
    "EnergyTank": "tank",
    "TankState": "tank",
    "UpdateInfo": "tank",
    "cartesian_inertia": "impedance",
    "translational_inertia": "impedance",
    "damping_for_ratio": "impedance",
    "joint_damping_at_tool": "impedance",
    "rotational_stiffness_for": "impedance",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_LAZY)
