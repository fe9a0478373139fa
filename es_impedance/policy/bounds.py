"""Certified bounds of an ESPolicy from its weights alone (sound for ALL x and v).

The controller reads them at construction (its sampled-data check,
:mod:`es_impedance.control.sampled_data`) and ``verify`` records them in a certificate
(``verify.bounds`` re-exports these names).

Potential (Psi an ICNN with activation slope g' in [0, s] and curvature g'' in [0, c]):

* adjoint bound: lambda_L = 1, delta_k = lambda_k * g'(a_k) <= s * lambda_bar_k =: delta_bar_k,
  lambda_{k-1} = W_zk^T delta_k <= W_zk^T delta_bar_k =: lambda_bar_{k-1}  (all terms >= 0)
* potential force:  |grad Psi(x)| <= || sum_k |W_xk|^T delta_bar_k ||_2                 (N)
* Jacobian bound:   |d a_k / dx| <= A_bar_k elementwise, A_bar_0 = |W_x0|,
                    A_bar_k = W_zk (s A_bar_{k-1}) + |W_xk|
* stiffness:        Hess Psi = sum_k A_k^T diag(lambda_k g''(a_k)) A_k, so
                    lambda_max(Hess V_d) <= max(S) + sum_k lambda_max(A_bar_k^T diag(c lambda_bar_k) A_bar_k)
                    and lambda_min(Hess V_d) >= min(S) (Hess Psi is PSD)          (N/m)

Damping D(v) = L L^T + d_min I: interval propagation through the tanh MLPs (hidden
outputs lie in [-1, 1] whatever v is) bounds every entry of L; then

* lambda_max(D) <= d_min + ||L_bar||_2^2 with L_bar the entrywise bound of |L|
* lambda_min(D) >= d_min + 1 / ||N_bar||_2^2 with N_bar an entrywise bound of |L^{-1}| from
  interval forward substitution (diag(L) >= eps > 0)                             (N s/m)

Soundness uses only ||A||_2 <= || |A| ||_2 <= ||B||_2 for |A| <= B entrywise.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["CertifiedBounds", "certified_bounds", "potential_bounds", "damping_bounds"]


@dataclass(frozen=True)
class CertifiedBounds:
    """Sound bounds over all x, v (see the module docstring for the derivation)."""

    stiffness_max: float  # N/m, >= lambda_max(Hess V_d(x)) for all x
    stiffness_min: float  # N/m, <= lambda_min(Hess V_d(x)) for all x
    potential_force_max: float  # N, >= |grad Psi(x)| for all x
    damping_min: float  # N s/m, <= lambda_min(D(v)) for all v
    damping_max: float  # N s/m, >= lambda_max(D(v)) for all v

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in asdict(self).items()}


def _spectral(B: np.ndarray) -> float:
    return float(np.linalg.norm(B, 2)) if B.size else 0.0


def potential_bounds(potential_net, stiffness: np.ndarray, activation=None) -> tuple[float, float, float]:
    """(stiffness_max, stiffness_min, potential_force_max) for an ICNNPotential, with the
    slope and curvature bounds of ``activation`` (default: the network's own; pass the
    activation rebuilt from its registered factory so that nothing the object declares
    about itself enters the bound)."""
    act = potential_net.activation if activation is None else activation
    s = act.slope_bound
    c = act.curvature_bound
    if s is None or c is None:
        return float("inf"), float(np.min(stiffness)), float("inf")
    layers = potential_net.weights()
    L = len(layers)
    lam_bar = [None] * L
    lam = np.ones(1)
    for k in range(L - 1, -1, -1):
        lam_bar[k] = lam
        delta = s * lam
        if k > 0:
            lam = layers[k]["Wz"].T @ delta
    force = np.zeros(potential_net.dim)
    for k in range(L):
        force += np.abs(layers[k]["Wx"]).T @ (s * lam_bar[k])
    curvature = 0.0
    A = None
    for k in range(L):
        Ak = np.abs(layers[k]["Wx"])
        if k > 0:
            Ak = layers[k]["Wz"] @ (s * A) + Ak
        A = Ak
        curvature += _spectral(A.T @ ((c * lam_bar[k])[:, None] * A))
    return float(np.max(stiffness) + curvature), float(np.min(stiffness)), float(np.linalg.norm(force))


def _mlp_output_interval(net, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Interval of the MLP's outputs over all inputs."""
    params = net.params
    lo = hi = None
    for j in range(net.num_layers):
        W = net.layout.view(params, f"{name}.W{j}")
        b = net.layout.view(params, f"{name}.b{j}")
        if j == 0:
            # any input: each pre-activation ranges over R (or is the constant b for a zero row)
            zero_row = ~np.any(W != 0.0, axis=1)
            plo = np.where(zero_row, b, -np.inf)
            phi = np.where(zero_row, b, np.inf)
        else:
            mid, rad = (lo + hi) / 2, (hi - lo) / 2
            cen = W @ mid + b
            r = np.abs(W) @ rad
            plo, phi = cen - r, cen + r
        if j < net.num_layers - 1:
            lo, hi = np.tanh(plo), np.tanh(phi)
        else:
            lo, hi = plo, phi
    return lo, hi


def damping_bounds(damping_net) -> tuple[float, float]:
    """(damping_min, damping_max) for a DampingNetwork over all velocities."""
    dim = damping_net.dim
    dlo, dhi = _mlp_output_interval(damping_net, "diag")
    diag_min = np.maximum(dlo, 0.0) + damping_net.eps
    diag_max = np.maximum(dhi, 0.0) + damping_net.eps
    Lbar = np.diag(diag_max)
    if damping_net.num_lower:
        llo, lhi = _mlp_output_interval(damping_net, "lower")
        Lbar[damping_net.tril_rows, damping_net.tril_cols] = np.maximum(np.abs(llo), np.abs(lhi))
    upper = damping_net.d_min + _spectral(Lbar) ** 2
    N = np.zeros((dim, dim))
    for i in range(dim):
        N[i, i] = 1.0 / diag_min[i]
        for j in range(i):
            N[i, j] = (Lbar[i, j:i] @ N[j:i, j]) / diag_min[i]
    lower = damping_net.d_min + 1.0 / _spectral(N) ** 2
    return float(lower), float(upper)


def certified_bounds(policy) -> CertifiedBounds:
    """Certified stiffness, potential-force and damping bounds of an ESPolicy."""
    kmax, kmin, fmax = potential_bounds(policy.potential_net, policy.stiffness)
    dmin, dmax = damping_bounds(policy.damping_net)
    return CertifiedBounds(kmax, kmin, fmax, dmin, dmax)
