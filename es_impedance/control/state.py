"""What the Cartesian ES controller knows now: :class:`ControllerState`, the copyable
companion of the immutable :class:`~es_impedance.control.model.ControllerModel` (the
functions of :mod:`es_impedance.control.step` and :mod:`es_impedance.control.goal_motion`
take and return it)."""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import InvalidInputError
from .goal_step_kernel import (
    M_COST_F,
    M_COST_G,
    M_COST_S,
    M_CREDIT,
    M_DT_PREV,
    M_FF_ON,
    M_FRAC,
    M_KS,
    M_KT,
    M_P_PREV,
    M_ROT_MOVING,
    M_SETTLED,
    M_SIZE,
)
from .model import ControllerModel, as_tank, check_goal
from .tank import EnergyTank, UpdateInfo

__all__ = ["ControllerState"]

#: the tank array the compiled goal step gets without a tank (empty: "no tank")
_NO_TANK = np.zeros(0)


def _slot(i: int, kind=float, doc: str = "") -> property:
    """A property over slot ``i`` of the state's motion array."""
    def get(self):
        return kind(self.motion[i])

    def put(self, value) -> None:
        self.motion[i] = value
    return property(get, put, doc=doc)


class ControllerState:
    """What the controller knows now (copy it with :meth:`copy`; the functions of
    :mod:`es_impedance.control.step` take and return it).

    goal_position (3,) m, goal_rotation (3, 3): the goal p*, R* the law uses;
    target_position, target_rotation: where ``update`` moves it (equal to the goal once
    it has arrived, or at once when the goal jumps); motion (float64, slots
    ``goal_step_kernel.M_*``: stiffness scale and target scale, goal-settled and
    rotation-moving flags, the period of the last update, the previous dissipated power
    and period, the last update's record), read by the properties below and written in
    place by the compiled goal step; v_ref (6,) the goal's velocity [pdot*; w*] from the
    last goal step (m/s, rad/s; the feed-forward); aux (4,) the energy bookkeeping of the
    last law evaluation ([V_d (J), P_diss (W), P_ff (W), |R - R*|^2 / 4]); tank: the
    :class:`~es_impedance.control.tank.EnergyTank` that pays goal motion and stiffness
    changes (None: none), ``tank_array`` its state array (empty without a tank).
    """

    __slots__ = ("goal_position", "goal_rotation", "target_position", "target_rotation", "motion", "v_ref", "aux",
                 "_tank", "tank_array")

    def __init__(self, goal_position, goal_rotation, target_position=None, target_rotation=None, motion=None,
                 v_ref=None, aux=None, tank: EnergyTank | None = None) -> None:
        self.goal_position = np.array(goal_position, dtype=np.float64)
        self.goal_rotation = np.array(goal_rotation, dtype=np.float64)
        self.target_position = (self.goal_position.copy() if target_position is None
                                else np.array(target_position, dtype=np.float64))
        self.target_rotation = (self.goal_rotation.copy() if target_rotation is None
                                else np.array(target_rotation, dtype=np.float64))
        if motion is None:
            motion = np.zeros(M_SIZE)
            motion[[M_KS, M_KT, M_SETTLED, M_P_PREV, M_FRAC]] = (1.0, 1.0, 1.0, -1.0, 1.0)
        self.motion = np.array(motion, dtype=np.float64)
        self.v_ref = np.zeros(6) if v_ref is None else np.array(v_ref, dtype=np.float64)
        self.aux = np.zeros(4) if aux is None else np.array(aux, dtype=np.float64)
        self.tank = tank

    @classmethod
    def initial(cls, model: ControllerModel, goal=None, tank=None) -> "ControllerState":
        """The state at start: goal (position, rotation) checked (default: the tool pose at
        home), target = goal, scale 1, no update yet; ``tank`` as :func:`as_tank`."""
        tank = as_tank(tank)
        if goal is None:
            goal = model.robot.forward_kinematics(model.robot.q_home)
        p, R = check_goal(model, *goal)
        return cls(p, R, tank=tank)

    @property
    def tank(self) -> EnergyTank | None:
        return self._tank

    @tank.setter
    def tank(self, tank) -> None:
        if tank is not None and not isinstance(tank, EnergyTank):
            raise InvalidInputError(f"tank: expected an EnergyTank or None, got {type(tank).__name__}")
        self._tank = tank
        self.tank_array = _NO_TANK if tank is None else tank.array

    def copy(self, share_tank: bool = False) -> "ControllerState":
        """An independent copy (its own arrays and a copy of the tank; ``share_tank``: the
        same tank object)."""
        tank = self._tank
        if tank is not None and not share_tank:
            tank = tank.__copy__()
        return ControllerState(self.goal_position, self.goal_rotation, self.target_position, self.target_rotation,
                               self.motion, self.v_ref, self.aux, tank)

    def assign(self, other: "ControllerState") -> None:
        """Take ``other``'s values in place (arrays copied; the tank's level and counters
        copied into this state's tank, which stays the same object)."""
        self.goal_position, self.goal_rotation = other.goal_position.copy(), other.goal_rotation.copy()
        self.target_position, self.target_rotation = other.target_position.copy(), other.target_rotation.copy()
        self.motion[:] = other.motion
        self.v_ref[:] = other.v_ref
        self.aux[:] = other.aux
        if self._tank is not None and other.tank is not None:
            self.tank_array[:] = other.tank_array

    stiffness_scale = _slot(M_KS, doc="stiffness scale k the law uses now (1: as learned)")
    target_stiffness_scale = _slot(M_KT, doc="the scale set_stiffness_scale asked for")
    goal_settled = _slot(M_SETTLED, bool, doc="goal == target: no goal step to take")
    rot_moving = _slot(M_ROT_MOVING, bool, doc="the goal rotation still moves towards the target's")
    previous_dissipation = _slot(M_P_PREV, doc="dissipated power at the previous update (W); < 0: none yet")
    previous_period = _slot(M_DT_PREV, doc="the previous update's period (s)")

    @property
    def has_pending_target(self) -> bool:
        """A goal or stiffness target that ``update`` has not reached yet."""
        ms = self.motion
        return ms[M_SETTLED] == 0.0 or ms[M_KS] != ms[M_KT]

    def set_goal_now(self, p, R) -> None:
        """Goal and target = (p, R) (copies): the goal jumps, nothing left to move."""
        self.goal_position = p.copy()
        self.goal_rotation = R.copy()
        self.target_position = p.copy()
        self.target_rotation = R.copy()
        self.motion[M_SETTLED] = 1.0
        self.motion[M_ROT_MOVING] = 0.0

    def record(self, frac, cost_g, cost_s, cost_f, ff, credited) -> None:
        """Write the last update's record (see :class:`~es_impedance.control.tank.UpdateInfo`)."""
        self.motion[[M_FRAC, M_COST_G, M_COST_S, M_COST_F, M_FF_ON, M_CREDIT]] = (frac, cost_g, cost_s, cost_f,
                                                                                  float(ff), credited)

    @property
    def last_update(self) -> UpdateInfo:
        """:class:`UpdateInfo` of the latest update."""
        ms = self.motion
        return UpdateInfo(float(ms[M_FRAC]), float(ms[M_COST_G]), float(ms[M_COST_S]), float(ms[M_COST_F]),
                          bool(ms[M_FF_ON]), float(ms[M_CREDIT]), math.nan if self._tank is None else self._tank.energy)

    def __repr__(self) -> str:
        return (f"ControllerState(goal_position={self.goal_position.tolist()}, target_position="
                f"{self.target_position.tolist()}, stiffness_scale={self.stiffness_scale}, "
                f"tank={self._tank!r})")
