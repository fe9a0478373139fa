"""Environments never lie: MuJoCo's instability warnings and impossible starts.

When a state blows up (a NaN, an infinite or a huge velocity or acceleration), MuJoCo
records a warning in ``data.warning`` (count and last info per kind), prints it to
stdout and silently *resets* the simulation to its initial state; the next observation is
then a teleported state with a perfectly finite reward. :func:`check_warnings` turns any
such warning into :class:`~es_impedance.exceptions.SimulationUnstableError`. Call it after
every step of an env and after a batched rollout (warning counts accumulate until
``mj_resetData``, which the envs call at every reset, so one check after a rollout covers
all of its steps); it costs a loop over eight counters.

:func:`check_start_clear` refuses a start whose bodies overlap (a block inside a wall, a
peg inside the board): MuJoCo would push them apart violently on the first step.
"""

from __future__ import annotations

import mujoco

from ..exceptions import InvalidInputError, SimulationUnstableError

__all__ = ["check_warnings", "check_start_clear", "check_action_energy", "warning_counts"]

_NAMES = [mujoco.mjtWarning(i).name.removeprefix("mjWARN_") for i in range(int(mujoco.mjtWarning.mjNWARNING))]


def warning_counts(data: mujoco.MjData) -> dict[str, int]:
    """{warning kind: count} of the warnings MuJoCo recorded since the last reset."""
    return {_NAMES[i]: int(w.number) for i, w in enumerate(data.warning[: len(_NAMES)]) if w.number}


def check_warnings(data: mujoco.MjData, where: str) -> None:
    """Raise SimulationUnstableError when MuJoCo recorded any warning since the last
    reset (``where`` names the caller, e.g. "step" or "rollout_population member 3")."""
    for w in data.warning[: len(_NAMES)]:
        if w.number:
            found = warning_counts(data)
            info = {k: int(data.warning[_NAMES.index(k)].lastinfo) for k in found}
            raise SimulationUnstableError(
                f"{where}: MuJoCo flagged the simulation as unstable ({found}; last info {info}) and reset it; "
                "the state after this step is not a consequence of the action (lower the action, the start "
                "velocity or the timestep)"
            )


def check_start_clear(model: mujoco.MjModel, data: mujoco.MjData, what: str, tolerance: float = 1e-6) -> None:
    """Raise InvalidInputError naming the bodies when the state in ``data`` (after
    mj_forward) has two geoms penetrating by more than ``tolerance`` (m)."""
    for k in range(data.ncon):
        c = data.contact[k]
        if c.dist < -tolerance:
            g1 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom1) or f"geom {c.geom1}"
            g2 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom2) or f"geom {c.geom2}"
            raise InvalidInputError(
                f"{what}: the start puts {g1!r} inside {g2!r} (penetration {-c.dist * 1e3:.2f} mm); choose a start "
                "clear of obstacles"
            )


def check_action_energy(u, name: str = "action") -> None:
    """Raise InvalidInputError when |u|^2 overflows float64 (|u| > ~1.3e154): the
    reward's action term would be -inf for a finite action."""
    import math

    import numpy as np

    with np.errstate(over="ignore", invalid="ignore"):
        sq = float(np.dot(u, u))
    if not math.isfinite(sq):
        raise InvalidInputError(
            f"{name}: |{name}|^2 overflows float64 (largest entry {float(np.max(np.abs(u))):.3g}); the reward "
            f"would be -inf: expected entries far below 1e154"
        )
