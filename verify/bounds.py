"""Certified bounds of an ESPolicy (sound for ALL x and v): the derivation and the code are
in :mod:`es_impedance.policy.bounds` (the controller checks its sampled-data condition with
them at construction); this module re-exports them and adds :func:`sampled_extremes`, the
extremes seen at random states that the tests compare the bounds with.
"""

from __future__ import annotations

import numpy as np

from es_impedance.policy.bounds import CertifiedBounds, certified_bounds, damping_bounds, potential_bounds

__all__ = ["CertifiedBounds", "certified_bounds", "damping_bounds", "potential_bounds", "sampled_extremes"]


def sampled_extremes(policy, n: int = 4096, seed: int = 0, scales=(1e-3, 1e-2, 1e-1, 1.0, 10.0)) -> dict:
    """Extremes seen at random states (to check soundness and report tightness)."""
    rng = np.random.default_rng(seed)
    dim = policy.dim
    x = np.concatenate([rng.normal(size=(n // len(scales), dim)) * s for s in scales])
    v = np.concatenate([rng.normal(size=(n // len(scales), dim)) * s * 100 for s in scales])
    H = policy.potential_hessian(x)
    eig = np.linalg.eigvalsh(H)
    psi_grad = policy.potential_grad(x) - policy.stiffness * x
    deig = np.linalg.eigvalsh(policy.damping(v))
    return {
        "stiffness_max": float(eig.max()),
        "stiffness_min": float(eig.min()),
        "potential_force_max": float(np.linalg.norm(psi_grad, axis=-1).max()),
        "damping_min": float(deig.min()),
        "damping_max": float(deig.max()),
    }
