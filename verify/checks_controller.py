"""The built-in controller checks (see verify.controller for what each checks), registered
once with their budget fields and dependencies (verify.registry). Each sets its own
evidence: "proof" where the condition follows from the library's own law and the
controller's structural facts (passivity_facts), "search" (simulated / sampled) otherwise.
"""

from __future__ import annotations

import numpy as np

from es_impedance.control.controller import CartesianESController

from .controller_base import TOLERANCES
from .controller_closed_loop import (
    check_closed_loop_ledger,
    check_discrete_time,
    check_free_motion,
    check_torque_saturation,
)
from .controller_structure import (
    check_gravity_compensation,
    check_joint_damping,
    check_optional_terms,
    check_pointwise_passivity,
    check_rotation_continuity,
    check_skew_symmetry,
)
from .registry import ControllerContext, budget_field, register
from .results import CheckResult
from .structure import is_stock_policy

__all__: list[str] = []

budget_field("controller_examples", 40, 12, doc="pointwise_passivity: hypothesis examples of (q, qdot, tau_ext)")
budget_field("runs", 4, 2, doc="closed-loop ledger runs (and the tank checks' runs)")
budget_field("duration", 1.0, 0.6, unit="seconds", doc="closed-loop ledger and discrete_time run length (s)")
budget_field("convergence_duration", 3.0, 2.5, unit="seconds", doc="free_motion_convergence run length (s)")
budget_field("rate_starts", 3, 2, 8, unit="size", doc="discrete_time: perturbed starts per sample rate of the scan")


def _stock(controller) -> bool:
    """The library's own law (not a subclass that may change the torque)."""
    return type(controller) is CartesianESController


def _evidence(res: CheckResult, proof: bool) -> CheckResult:
    res.evidence = "proof" if (proof and res.passed) else "search"
    return res


@register("controller", "pointwise_passivity", budget=("controller_examples",), tolerance=TOLERANCES["power"],
          margin_meaning="min over samples of (qdot^T tau_ext - dV/dt) / scale + tol (dimensionless)", order=10)
def _run_pointwise(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    res = check_pointwise_passivity(c, ctx.seed_for("pointwise_passivity"), ctx.budget.controller_examples)
    f = c.passivity_facts()
    proof = (_stock(c) and is_stock_policy(c.policy) and bool(f.get("gravity_compensation"))
             and f.get("posture") is not False and f.get("joint_limits") is not False and c.torque_limits is None)
    return _evidence(res, proof)


@register("controller", "skew_symmetry", tolerance=TOLERANCES["skew"],
          margin_meaning="1 - max(|N + N^T|, |Mdot_fd - C - C^T|) / (tol |M| |qdot|), N = Mdot - 2C", order=20)
def _run_skew(ctx: ControllerContext) -> CheckResult:
    return check_skew_symmetry(ctx.controller.robot, ctx.seed_for("skew_symmetry"))


@register("controller", "rotation_continuity", tolerance=TOLERANCES["rotation_lipschitz"],
          margin_meaning="1 - |tau(pi - delta) - tau(pi + delta)| / (L k_rot ||J_w|| 2 delta)", order=30)
def _run_rotation(ctx: ControllerContext) -> CheckResult:
    return _evidence(check_rotation_continuity(ctx.controller, ctx.seed_for("rotation_continuity")),
                     _stock(ctx.controller))


@register("controller", "gravity_compensation", tolerance=TOLERANCES["gravity"],
          margin_meaning="1 - |tau(q, 0) - g(q)| / (tol (|g(q)| + 1 N m))", order=40)
def _run_gravity(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    return _evidence(check_gravity_compensation(c, ctx.seed_for("gravity_compensation")),
                     _stock(c) and bool(c.passivity_facts().get("gravity_compensation")))


@register("controller", "joint_damping", tolerance=TOLERANCES["null_damping"],
          margin_meaning="min null-space -qdot^T (tau(q, qdot) - tau(q, 0)) / |qdot|^2 - 1e-9 (N m s/rad)", order=50)
def _run_joint_damping(ctx: ControllerContext) -> CheckResult:
    c = ctx.controller
    return _evidence(check_joint_damping(c, ctx.seed_for("joint_damping")),
                     _stock(c) and bool(np.all(np.asarray(c.joint_damping) > 0)))


@register("controller", "optional_terms", margin_meaning="0 when every configured term keeps passivity, -1 otherwise",
          order=60)
def _run_optional(ctx: ControllerContext) -> CheckResult:
    return _evidence(check_optional_terms(ctx.controller), _stock(ctx.controller))


@register("controller", "closed_loop_ledger", budget=("runs", "duration"),
          margin_meaning="min over runs and t of H(0) + err(t) - H(t) (J)", order=70)
def _run_ledger(ctx: ControllerContext) -> CheckResult:
    b = ctx.budget
    return check_closed_loop_ledger(ctx.controller, ctx.rate, ctx.seed_for("closed_loop_ledger"), b.runs, b.duration)


@register("controller", "free_motion_convergence", budget=("convergence_duration",), kind="diagnostic",
          margin_meaning="storage never rises and has decreased (dimensionless)", order=80)
def _run_free_motion(ctx: ControllerContext) -> CheckResult:
    return check_free_motion(ctx.controller, ctx.rate, ctx.seed_for("free_motion_convergence"),
                             ctx.budget.convergence_duration)


@register("controller", "discrete_time", budget=("duration", "rate_starts"),
          margin_meaning="ledger margin at the given rate, stress run (J)", order=90)
def _run_discrete(ctx: ControllerContext) -> CheckResult:
    o = ctx.options
    return check_discrete_time(ctx.controller, ctx.rate, ctx.seed_for("discrete_time"), ctx.budget.duration,
                               o.get("scan", True), o.get("min_rate", 20.0), max(int(ctx.budget.rate_starts), 1))


@register("controller", "torque_saturation", depends=("pointwise_passivity", "closed_loop_ledger"),
          margin_meaning="0 when saturation never broke passivity, -1 otherwise",
          order=100)
def _run_saturation(ctx: ControllerContext) -> CheckResult:
    return check_torque_saturation(ctx.controller, ctx.results.get("pointwise_passivity"),
                                    ctx.results.get("closed_loop_ledger"))
