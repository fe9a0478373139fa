"""The block ablation of the energy-shaping paper: which part of the potential matters.

    V_d(x) = 1/2 x^T S x + Psi(x)

* "both": the full ES policy (quadratic S and ICNN Psi, both learned): the paper's policy
  and the one the stability proof needs (S > 0 gives radial unboundedness).
* "icnn_only": the quadratic term removed: eta initialised at the clamp's floor 1e-3 and
  frozen (not learned), so S = 1e-3 I (the smallest the policy allows; exactly 0 is not
  representable). Psi and the damping are learned.
* "quadratic_only": no ICNN: all ICNN parameters set to 0 and frozen, which makes
  Psi = 0 exactly (zero weights, g(0) = 0). S and the damping are learned.

Frozen parameters keep their value in every CEM sample (CEM std 0 on those entries,
:func:`~es_impedance.learn.baselines.runner.run_cem`). Every configuration is an
ordinary ESPolicy, so its saved policy can be checked with ``python -m verify``.
"""

from __future__ import annotations

import numpy as np

from ...exceptions import InvalidInputError
from ...policy.es_policy import ESPolicy
from ..tasks import make_policy

__all__ = ["ABLATIONS", "ablation_setup"]

ABLATIONS = ("both", "icnn_only", "quadratic_only")
ETA_FLOOR = 1e-3


def ablation_setup(name: str, seed: int = 0, task: str = "block2d") -> tuple[ESPolicy, np.ndarray, np.ndarray]:
    """(policy with the initial parameters set, initial mean (n,), frozen mask (n,)) of
    ablation ``name`` (one of :data:`ABLATIONS`) with the task's paper sizes."""
    if name not in ABLATIONS:
        raise InvalidInputError(f"name: expected one of {ABLATIONS}, got {name!r}")
    policy = make_policy(task, seed)
    theta = policy.get_params()
    frozen = np.zeros(policy.num_params, dtype=bool)
    pot, eta = policy.layout["potential"], policy.layout["eta"]
    if name == "icnn_only":
        theta[eta.offset:eta.stop] = ETA_FLOOR
        frozen[eta.offset:eta.stop] = True
    elif name == "quadratic_only":
        theta[pot.offset:pot.stop] = 0.0
        frozen[pot.offset:pot.stop] = True
    policy.set_params(theta)
    return policy, theta, frozen
