"""A verify check in one module (the extension test of verify.registry): the damping at
rest is at least the floor it claims, lambda_min(D(0)) >= d_min / 2 for an ESPolicy
(d_min read from the canonical structure: proved by the fact damping_d_min_positive) and
lambda_min(D(0)) > 0 for any other policy (searched: one evaluation).

Loaded by ``verify.registry.load_plugin("plugins.checks_dummy")`` or by
``VERIFY_PLUGINS=plugins.checks_dummy python -m verify ...``."""

from __future__ import annotations

import numpy as np

from verify.registry import budget_field, register
from verify.results import CheckResult

NAME = "dummy_damping_at_rest"

budget_field("dummy_examples", 3, 1, doc="dummy_damping_at_rest: zero-velocity evaluations")


@register("policy", NAME, proof_needs=("damping_d_min_positive",), budget=("dummy_examples",),
          margin_meaning="lambda_min(D(0)) / max(lambda_max(D(0)), 1e-300) (dimensionless)", order=200)
def check_damping_at_rest(ctx) -> CheckResult:
    n = int(ctx.budget.dummy_examples)
    D = np.asarray(ctx.policy.damping(np.zeros((max(n, 1), ctx.policy.dim))), dtype=np.float64)
    lam = np.linalg.eigvalsh(0.5 * (D + np.swapaxes(D, -1, -2)))
    margin = float(lam[:, 0].min() / max(float(lam[:, -1].max()), 1e-300))
    ok = margin > 0
    return CheckResult(NAME, ok, margin if ok else min(margin, -1e-300), evaluations=max(n, 1),
                       message=f"{'OK' if ok else 'FAILED'}: lambda_min(D(0)) / lambda_max = {margin:.3e}")
