"""A closed loop that blows up, reported as a blow-up.

When a closed-loop check's simulation diverges (the state turns non-finite, MuJoCo reports
a bad acceleration, or a joint ends up more than pi rad outside its limits so the
controller refuses the state), the check does not say "violated by 1.80e+308" or quote the
controller's input check: it says

    the closed loop diverged after N control steps at RATE Hz (t = N / RATE s)

with the numbers that explain it, the controller's sampled-data condition at that rate
(:func:`es_impedance.control.sampled_data.sampled_data_margin`): for one mode with inertia
m and damping c held over dt = 1 / RATE, the explicit loop diverges once b = c dt / m
exceeds 2; the report names the worst joint, its effective inertia m_eff (kg m^2), the
damping c it sees (N m s/rad), c dt / m and b + a / 2 against the controller's bound.

N is found by bisection on the run's duration (runs of N - 1 steps stay finite, N steps
do not; each run is at most N steps long, so a blow-up within a few hundred steps costs a
few short simulations). The margin of a diverged run is finite: the ledger margin (J) of
the longest finite run, at most ``-DIVERGED_MARGIN_J`` (the run broke its ledger), and
``details["diverged"]`` flags it (:func:`divergence_details`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from es_impedance.closedloop.simulate import simulate
from es_impedance.exceptions import ESImpedanceError, InvalidInputError, NonFiniteOutputError

__all__ = ["DIVERGED_MARGIN_J", "Divergence", "ClosedLoopDiverged", "is_divergence", "locate_divergence",
           "simulate_or_diverged", "sampled_data_numbers"]

#: J: the largest (least negative) margin a diverged run reports
DIVERGED_MARGIN_J = 1.0


@dataclass(frozen=True)
class Divergence:
    """Where and why a closed-loop run diverged.

    steps: control steps until the state left the arm (first failing run length);
    rate (Hz); seconds = steps / rate; cause: the one-line reason the run stopped (the
    simulator's or the controller's words); margin_J: ledger margin of the longest finite
    run (steps - 1), capped at -DIVERGED_MARGIN_J; energy_gain_J: that run's largest
    H(t) - H(0); sampled_data: :func:`sampled_data_numbers` at ``rate`` (empty when they
    cannot be computed)."""

    steps: int
    rate: float
    seconds: float
    cause: str
    margin_J: float
    energy_gain_J: float
    sampled_data: dict

    def describe(self) -> str:
        """One sentence: the blow-up and the numbers that explain it."""
        text = (f"the closed loop diverged after {self.steps} control steps at {self.rate:g} Hz "
                f"(t = {self.seconds:.4g} s; energy gain {self.energy_gain_J:.3g} J before: {self.cause})")
        sd = self.sampled_data
        if sd:
            text += (f"; sampled-data condition at {self.rate:g} Hz: joint {sd['joint']!r} (effective inertia "
                     f"{sd['joint_inertia']:.3g} kg m^2) sees damping {sd['joint_damping']:.3g} N m s/rad, "
                     f"c dt / m = {sd['c_dt_over_m']:.3g} (explicit sampling diverges above 2); b + a / 2 = "
                     f"{sd['value']:.3g} against the bound {sd['bound']:g}, needs rate >= "
                     f"{sd['required_rate_hz']:.0f} Hz (or armature, or lower gains)")
        return text

    def to_dict(self) -> dict:
        return asdict(self)


class ClosedLoopDiverged(Exception):
    """Raised by :func:`simulate_or_diverged` with the located :class:`Divergence`."""

    def __init__(self, divergence: Divergence):
        super().__init__(divergence.describe())
        self.divergence = divergence


def is_divergence(exc: BaseException) -> bool:
    """True when ``exc`` (raised by simulate from a valid start) means the loop left the
    arm: a non-finite state, torque or energy, or a joint more than pi rad outside its
    limits (the controller's state check)."""
    if isinstance(exc, NonFiniteOutputError):
        return True
    return isinstance(exc, InvalidInputError) and "outside its limits" in str(exc) and str(exc).startswith("q:")


def _cause(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, InvalidInputError) and "outside its limits" in text:
        # "q: joint J at X rad is more than pi rad outside its limits [lo, hi] rad: not a state ..."
        head = text.split(": not a state")[0]
        return head[3:] if head.startswith("q: ") else head
    return text.replace("simulate: ", "").split("; stopping the run")[0].split(". Stopping the run")[0]


def sampled_data_numbers(controller, rate: float) -> dict:
    """The controller's sampled-data condition at ``rate`` (Hz), its gains and policy
    bounds as certified at construction (optional terms left out): {"joint",
    "joint_inertia" (kg m^2), "joint_damping" (N m s/rad, the c_jj it sees),
    "c_dt_over_m", "damping_index" b, "stiffness_index" a, "value" b + a / 2, "bound",
    "required_rate_hz", "policy_source"}; {} when it cannot be computed (no RobotModel,
    a policy without bounds)."""
    from es_impedance.control.sampled_data import sampled_data_margin

    try:
        m = sampled_data_margin(controller.robot, controller.policy, rot_stiffness=float(controller.rot_stiffness),
                                rot_damping=np.asarray(controller.rot_damping, dtype=np.float64),
                                joint_damping=np.asarray(controller.joint_damping, dtype=np.float64),
                                rate=float(rate))
        c, mi = m.joint_damping_seen, m.joint_inertia
        out = {"joint": m.joint, "joint_inertia": mi, "joint_damping": c,
               "c_dt_over_m": c / (float(rate) * mi) if mi > 0 else math.inf, "damping_index": m.damping_index,
               "stiffness_index": m.stiffness_index, "value": m.value, "bound": m.bound,
               "required_rate_hz": m.required_rate(), "policy_source": m.policy_source}
    except Exception:  # noqa: BLE001 - the explanation is extra; its absence must not hide the blow-up
        return {}
    return out if all(math.isfinite(v) for v in out.values() if isinstance(v, float)) else {}


def locate_divergence(controller, q0, qdot0, rate: float, duration: float, exc: BaseException,
                      **simulate_kwargs) -> Divergence:
    """Bisect the number of control steps of the run simulate(controller, q0, qdot0,
    duration, rate, ...) that raised ``exc``: the smallest N whose run raises (N - 1 runs
    stay finite). simulate_kwargs: the run's other arguments (environment, goal, ...);
    the energy stop and the halving rerun are dropped for the probes."""
    kw = {k: v for k, v in simulate_kwargs.items() if k not in ("stop_on_energy_gain", "error_estimate", "duration",
                                                                 "rate")}
    hi = max(int(math.ceil(float(duration) * float(rate))), 1)  # raises at <= hi steps
    lo, lo_run = 0, None  # lo steps are finite (0: the start itself)
    last_exc = exc
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            tr = simulate(controller, q0, qdot0, duration=mid / float(rate), rate=rate, error_estimate=None, **kw)
        except ESImpedanceError as e:
            if not is_divergence(e):
                raise
            hi, last_exc = mid, e
        else:
            lo, lo_run = mid, tr
    margin = -DIVERGED_MARGIN_J
    gain = 0.0
    if lo_run is not None:
        margin = min(float(lo_run.worst_margin), -DIVERGED_MARGIN_J)
        gain = float(lo_run.energy_gain)
    if not math.isfinite(margin):
        margin = -DIVERGED_MARGIN_J
    return Divergence(steps=hi, rate=float(rate), seconds=hi / float(rate), cause=_cause(last_exc),
                      margin_J=margin, energy_gain_J=gain if math.isfinite(gain) else 0.0,
                      sampled_data=sampled_data_numbers(controller, rate))


def simulate_or_diverged(controller, q0, qdot0=None, *, duration: float, rate: float, **kwargs):
    """simulate(controller, q0, qdot0, duration=..., rate=..., **kwargs), raising
    :class:`ClosedLoopDiverged` (with the located :class:`Divergence`) instead of the
    simulator's or controller's error when the run diverged; other errors propagate."""
    try:
        return simulate(controller, q0, qdot0, duration=duration, rate=rate, **kwargs)
    except ESImpedanceError as exc:
        if not is_divergence(exc):
            raise
        raise ClosedLoopDiverged(locate_divergence(controller, q0, qdot0, rate, duration, exc, **kwargs)) from exc
