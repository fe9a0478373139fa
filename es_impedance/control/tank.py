"""Energy tank: moving goals, changing stiffness and velocity feed-forward that stay passive.

The fixed-goal guarantee (:mod:`es_impedance.control.controller`) is for the storage

    V(q, qdot; g, k) = k V_d(p - p*) + k k_rot V_rot(R; R*) [+ V_joint(q)] + 1/2 qdot^T M qdot

with a constant goal g = (p*, R*) and stiffness scale k: dV/dt = -P_diss + qdot^T tau_ext,
P_diss = e_v^T D e_v + e_w^T D_rot e_w + qdot^T D_q qdot >= 0 (W). Moving the goal, changing
k or damping towards a moving reference adds power that this argument does not account for:

    P_goal  = -k grad V_d(x) . pdot*  -  k k_rot a(R R*^T) . w*       (goal motion)
    P_stiff =  kdot (V_d(x) + k_rot V_rot(R))                          (stiffness change)
    P_ff    = -(xdot*^T D e_v + w*^T D_rot e_w)                        (feed-forward)

(pdot*, w* the goal's linear and angular velocity; e_v = xdot - xdot*, e_w = w - w*; a the
rotation error vector of :func:`~es_impedance.control.law.rotation_error`). The tank is an
energy store T >= 0 (J) that pays every one of them and is filled by a fraction
``fill_fraction`` (0 < f <= 1) of the dissipated power:

    dT/dt = f P_diss - P_goal - P_stiff - P_ff,   0 <= T <= capacity

With H = V + T (robot storage relative to the current goal, plus the tank),

    dH/dt = -(1 - f) P_diss + qdot^T tau_ext <= qdot^T tau_ext     (continuous time)

whenever the tank can pay: when T would go below zero the controller does not inject
(the goal stops advancing, a stiffness increase waits, the feed-forward is dropped) until
the tank refills, and at T = capacity the surplus is discarded (dH/dt only lower). So the
closed loop is passive from tau_ext to qdot with the storage H, whatever the goal and
stiffness schedule.

How a controller spends the tank at its control period (the discrete-time steps: goal
step, stiffness step, feed-forward, refill, and what they guarantee) is
:mod:`es_impedance.control.goal_motion`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .goal_step_kernel import (
    ROUNDING,
    T_CAPACITY,
    T_DEPOSITED,
    T_ENERGY,
    T_FILL,
    T_REFUSED,
    T_RETURNED,
    T_SIZE,
    T_SPILLED,
    T_WITHDRAWN,
)
from .._validation import finite_real, is_real_number, positive_float
from ..exceptions import InvalidInputError
from .spec import DEFAULTS

__all__ = ["EnergyTank", "TankState", "UpdateInfo"]


def _energy_arg(value, name: str, unit: str = "J") -> float:
    """A finite real number >= 0 (an amount the tank receives), else InvalidInputError."""
    return finite_real(value, name, unit=unit, minimum=0.0)


class _Slot:
    """An attribute stored in slot ``i`` of the owner's float64 state array ``array``
    (read by the compiled update step without Python attribute look-ups)."""

    def __init__(self, array: str, i: int, kind=float, doc: str = "") -> None:
        self.array, self.i, self.kind, self.__doc__ = array, i, kind, doc

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        return self.kind(getattr(obj, self.array)[self.i])

    def __set__(self, obj, value) -> None:
        getattr(obj, self.array)[self.i] = value


@dataclass(frozen=True)
class TankState:
    """A snapshot of an :class:`EnergyTank` (J), JSON round trip via to_dict/from_dict."""

    capacity: float
    energy: float
    fill_fraction: float
    deposited: float  # total credited (J), after the fill fraction, before spilling
    withdrawn: float  # total paid out (J)
    returned: float  # total given back by goal/stiffness steps that lowered V (J)
    spilled: float  # total discarded at capacity (J)
    refused: int  # payments the tank could not make in full

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TankState":
        return cls(**{k: (int(d[k]) if k == "refused" else float(d[k])) for k in cls.__dataclass_fields__})


class EnergyTank:
    """Energy store (J) that pays a controller's non-passive power flows.

    Args:
        capacity: the most it holds (J), > 0. Bounds the energy a goal change can inject
            at once: the robot storage can rise by at most ``capacity`` above what it
            lost to damping.
        initial: energy at start (J), 0 <= initial <= capacity (default: capacity / 2).
        fill_fraction: f in (0, 1], the fraction of the dissipated power credited.

    The controller calls :meth:`deposit` / :meth:`withdraw`; users read :attr:`energy`.
    See the module docstring for the math.
    """

    capacity = _Slot("_s", T_CAPACITY, doc="the most the tank holds (J)")
    fill_fraction = _Slot("_s", T_FILL, doc="fraction of the dissipated power credited")
    deposited = _Slot("_s", T_DEPOSITED, doc="total credited (J), after the fill fraction, before spilling")
    withdrawn = _Slot("_s", T_WITHDRAWN, doc="total paid out (J)")
    returned = _Slot("_s", T_RETURNED, doc="total given back by steps that lowered the potential (J)")
    spilled = _Slot("_s", T_SPILLED, doc="total discarded at capacity (J)")
    refused = _Slot("_s", T_REFUSED, int, doc="payments the tank could not make in full")

    def __init__(self, capacity: float, initial: float | None = None,
                 fill_fraction: float = DEFAULTS.tank_fill_fraction) -> None:
        cap = positive_float(capacity, "capacity", unit="J")
        if initial is None:
            initial = 0.5 * cap
        if not is_real_number(initial) or not math.isfinite(initial) or not 0.0 <= initial <= cap:
            raise InvalidInputError(f"initial: expected an energy in [0, capacity = {cap}] J, got {initial!r}")
        f = positive_float(fill_fraction, "fill_fraction")
        if f > 1.0:
            raise InvalidInputError(f"fill_fraction: expected a fraction in (0, 1], got {fill_fraction!r}")
        # the whole state in one float64 array (slots goal_step_kernel.T_*), which the
        # compiled update step (goal_step_kernel.update_step) reads and writes in place
        self._s = np.zeros(T_SIZE)
        self._s[T_CAPACITY] = cap
        self._s[T_FILL] = f
        self._initial = float(initial)
        self.reset(initial)

    def reset(self, energy: float | None = None) -> None:
        """Set the level (J; default: the initial level) and zero the counters."""
        e = self._initial if energy is None else (float(energy) if is_real_number(energy) else math.nan)
        if not (math.isfinite(e) and 0.0 <= e <= self.capacity):
            raise InvalidInputError(f"energy: expected an energy in [0, capacity = {self.capacity}] J, got {energy!r}")
        self._s[[T_ENERGY, T_DEPOSITED, T_WITHDRAWN, T_RETURNED, T_SPILLED, T_REFUSED]] = (e, 0.0, 0.0, 0.0, 0.0, 0.0)

    energy = property(lambda self: float(self._s[T_ENERGY]), doc="stored energy T (J), 0 <= T <= capacity")
    _energy = _Slot("_s", T_ENERGY)
    array = property(lambda self: self._s, doc="the tank's whole state as one float64 array (slots "
                     "goal_step_kernel.T_*: energy, capacity, fill fraction, counters), which the compiled "
                     "update step reads and writes in place")

    @property
    def level(self) -> float:
        """T / capacity in [0, 1]."""
        return self.energy / self.capacity

    def deposit(self, joules: float) -> float:
        """Add ``joules`` (a finite number >= 0, already multiplied by the fill fraction
        where that applies); what exceeds the capacity is discarded. Returns the amount
        discarded (J). A negative, NaN or infinite amount is refused (InvalidInputError):
        the level stays in [0, capacity] whatever is passed."""
        joules = _energy_arg(joules, "joules")
        e = self._energy + joules
        if e > self.capacity:
            spill = e - self.capacity
            self.spilled += spill
            self._energy = self.capacity
            return spill
        self._energy = e
        return 0.0

    def credit(self, power: float, dt: float) -> tuple[float, float]:
        """The dissipation credit: deposit j = fill_fraction * power * dt (power in W, finite
        and >= 0; dt in s, finite and > 0) and count it in ``deposited``. Returns (j, the
        part of j discarded at capacity) in J. Refuses (InvalidInputError) a negative or
        non-finite power, a dt <= 0 or a product that overflows. (Its compiled twin is
        the credit step of :func:`es_impedance.control.goal_step_kernel.update_step`.)"""
        power = _energy_arg(power, "power", unit="W")
        dt = positive_float(dt, "dt", unit="s")
        j = self.fill_fraction * power * dt
        if not math.isfinite(j):
            raise InvalidInputError(f"power, dt: the credit fill_fraction * power * dt = {j} J is not finite "
                                    f"(power {power!r} W, dt {dt!r} s)")
        self.deposited += j
        return j, self.deposit(j)

    def credit_dissipation(self, power: float, dt: float) -> float:
        """:meth:`credit`, returning only the spill (J)."""
        return self.credit(power, dt)[1]

    def can_pay(self, joules: float) -> bool:
        """Whether the tank holds ``joules`` (a finite real number, J; to rounding)."""
        return finite_real(joules, "joules", unit="J") <= self._energy + ROUNDING

    def withdraw(self, joules: float) -> bool:
        """Pay ``joules`` (a finite real number, J): a negative amount is returned to the
        tank (clamped at capacity). False (and nothing paid) when the tank holds less. The
        level stays in [0, capacity]; NaN and infinite amounts are refused."""
        joules = finite_real(joules, "joules", unit="J")
        if joules <= 0.0:
            self.returned -= joules
            self.deposit(-joules)
            return True
        if joules > self._energy + ROUNDING:
            self.refused += 1
            return False
        self.withdrawn += joules
        self._energy = max(0.0, self._energy - joules)
        return True

    def state(self) -> TankState:
        return TankState(self.capacity, self._energy, self.fill_fraction, self.deposited, self.withdrawn,
                         self.returned, self.spilled, self.refused)

    def __repr__(self) -> str:
        return f"EnergyTank(capacity={self.capacity}, energy={self._energy:.6g}, fill_fraction={self.fill_fraction})"

    def __copy__(self) -> "EnergyTank":
        t = object.__new__(EnergyTank)
        t.__dict__.update(self.__dict__)
        t._s = self._s.copy()
        return t


@dataclass(frozen=True)
class UpdateInfo:
    """What one :meth:`~es_impedance.control.controller.CartesianESController.update` did (J; fractions in [0, 1])."""

    goal_fraction: float  # fraction of the speed-limited goal step taken (1: all of it)
    goal_cost: float  # exact potential change the goal step caused (J), paid by the tank
    stiffness_cost: float  # the same for the stiffness step (J)
    feedforward_cost: float  # sampled energy the feed-forward injects this period (J)
    feedforward: bool  # whether the feed-forward ran
    credited: float  # dissipation credit deposited (J, after the fill fraction)
    tank_energy: float  # tank level after the step (J); nan without a tank

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "UpdateInfo":
        return cls(**{k: (bool(d[k]) if k == "feedforward" else float(d[k])) for k in cls.__dataclass_fields__})
