"""The classical spring-damper as an ES policy: the parameters behind
:meth:`ESPolicy.from_impedance <es_impedance.policy.es_policy.ESPolicy.from_impedance>`.

A controls user's Cartesian impedance is u = -K x - D v with K = diag(k_i) (N/m) and
D = diag(d_i) (N s/m). The ES policy u = -S x - grad Psi(x) - D(v) v equals it exactly when

* S = diag(clamp(eta, lo, hi)) = K: eta = K with lo < min K and max K < hi (the clamp
  keeps K and leaves room to learn, :func:`stiffness_bounds`);
* grad Psi = 0 for all x: the ICNN's output layer a_L = w_zL z + w_xL x (+ b_L) gets
  w_xL = 0, raw w_zL = 0 (effective relu(0) = 0, still non-negative: Psi stays convex when
  learning moves it) and b_L = 0, so a_L = 0 and Psi = g(0) is constant; every hidden layer
  keeps its seeded initialisation, so perturbing the output layer makes Psi a convex
  non-constant function at once (a black-box optimiser such as CEM learns from there);
* D(v) = L L^T + d_min I = D: the damping MLPs' output weights are zero, the strictly lower
  outputs of L are 0 and its diagonal is relu(b_i) + eps with output bias
  b_i = sqrt(d_i - d_min) - eps >= 0, so D(v) = diag((b_i + eps)^2 + d_min) = D for all v.
  L = 0 is not reachable (diag(L) >= eps > 0 by construction), hence the default floor
  d_min = min_i d_i - eps^2 (:func:`damping_floor`): the stiffest-damped axis has b_i = 0.

With a damping ratio zeta and the Cartesian mass m_i (kg) along axis i,
d_i = 2 zeta_i sqrt(k_i m_i) (:func:`damping_from_ratio`): the per-axis spring-damper
m x'' + d x' + k x = 0 then has the damping ratio zeta_i (1 = critically damped). For an arm
m_i is the translational Cartesian inertia along the axis,
:func:`es_impedance.control.impedance.damping_for_ratio`.

A full damping matrix D (symmetric positive definite, N s/m) is taken as well: the
strictly lower outputs of L get biases too, L = chol(D - d_min I) (every pivot of a matrix
whose smallest eigenvalue is eps^2 is >= eps, so the default floor d_min = lambda_min(D) -
eps^2 keeps diag(L) >= eps). It is what a coupled inertia needs: with a mass matrix Lambda
(SPD, kg) the spring-damper Lambda x'' + D x' + K x = 0 has modes phi_j (K phi = w^2 Lambda phi,
Phi^T Lambda Phi = I) and the damping that gives every mode the ratio zeta is

    D = Lambda Phi diag(2 zeta w_j) Phi^T Lambda                     (:func:`modal_damping`)

(the "double diagonalisation" design of Cartesian impedance control; Phi^T D Phi =
diag(2 zeta w_j), and for a diagonal Lambda it is the per-axis 2 zeta sqrt(k_i m_i)).

Units: m, m/s, N/m, N s/m, kg.
"""

from __future__ import annotations

import numpy as np

from .._validation import is_real_number, real_array, spd_matrix
from ..exceptions import InvalidInputError

__all__ = ["per_axis", "damping_from_ratio", "modal_damping", "spring_damper_gains",
           "stiffness_bounds", "damping_floor", "spring_damper_params", "STIFFNESS_ROOM"]

#: the default clamp of the learnable stiffness: [min K / STIFFNESS_ROOM, max K * STIFFNESS_ROOM]
STIFFNESS_ROOM = 10.0


def per_axis(value, name: str, dim: int, unit: str) -> np.ndarray:
    """A finite real number > 0 or ``dim`` of them -> float64 (dim,); InvalidInputError
    naming ``name``, the expected and the received value otherwise (booleans, strings,
    NaN, inf, <= 0, a wrong length)."""
    what = f"a finite number > 0 ({unit}) or {dim} of them"
    if isinstance(value, (str, bytes)) or value is None:
        raise InvalidInputError(f"{name}: expected {what}, got {type(value).__name__} {value!r}")
    try:
        arr = real_array(value, name)
    except InvalidInputError:
        raise InvalidInputError(f"{name}: expected {what}, got {value!r}") from None
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, dim)):
        raise InvalidInputError(f"{name}: expected {what}, got shape {arr.shape}: {value!r}")
    out = np.broadcast_to(arr.reshape(-1), (dim,)).astype(np.float64)
    if not np.isfinite(out).all() or (out <= 0).any():
        raise InvalidInputError(f"{name}: expected {what}, got {value!r}")
    return out


def modal_damping(stiffness, damping_ratio, mass_matrix) -> np.ndarray:
    """D = Lambda Phi diag(2 zeta w_j) Phi^T Lambda (N s/m, (n, n)): the damping that gives
    every mode of Lambda x'' + D x' + diag(K) x = 0 the damping ratio zeta (module
    docstring). stiffness K (n,) N/m > 0, damping_ratio zeta a scalar > 0, mass_matrix
    Lambda (n, n) SPD kg (validated by the callers)."""
    import scipy.linalg

    lam = np.asarray(mass_matrix, dtype=np.float64)
    w2, phi = scipy.linalg.eigh(np.diag(np.asarray(stiffness, dtype=np.float64)), lam)  # Phi^T Lambda Phi = I
    modal = lam @ phi
    D = (modal * (2.0 * float(damping_ratio) * np.sqrt(w2))) @ modal.T
    return 0.5 * (D + D.T)


def damping_from_ratio(stiffness, damping_ratio, mass) -> np.ndarray:
    """d_i = 2 zeta_i sqrt(k_i m_i) (N s/m): the damping of the mass-spring-damper
    m x'' + d x' + k x = 0 whose damping ratio is zeta (arrays broadcast; validated by the
    callers)."""
    return 2.0 * np.asarray(damping_ratio, dtype=np.float64) * np.sqrt(
        np.asarray(stiffness, dtype=np.float64) * np.asarray(mass, dtype=np.float64))


def spring_damper_gains(stiffness, damping_ratio=None, damping=None, mass=None, dim: int = 3):
    """(K (dim,) N/m, D N s/m) from a stiffness and exactly one of ``damping`` (N s/m) or
    ``damping_ratio`` (with ``mass``, kg); each a scalar or per axis. ``damping`` may be a
    (dim, dim) SPD matrix and ``mass`` a (dim, dim) SPD inertia matrix (then one damping
    ratio for every mode, :func:`modal_damping`): D is then (dim, dim), else (dim,)."""
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
        raise InvalidInputError(f"dim: expected an integer >= 1, got {dim!r}")
    dim = int(dim)
    K = per_axis(stiffness, "stiffness", dim, "N/m")
    if (damping_ratio is None) == (damping is None):
        raise InvalidInputError(
            "damping_ratio, damping: expected exactly one of them (damping_ratio with mass=, or damping in N s/m), "
            f"got damping_ratio={damping_ratio!r}, damping={damping!r}")
    if damping is not None:
        if mass is not None:
            raise InvalidInputError(f"mass: only used with damping_ratio (damping={damping!r} is given), got {mass!r}")
        if np.ndim(damping) == 2 and dim > 1:
            return K, spd_matrix(damping, "damping", dim, "N s/m")
        return K, per_axis(damping, "damping", dim, "N s/m")
    zeta = per_axis(damping_ratio, "damping_ratio", dim, "dimensionless; 1 = critically damped")
    if mass is None:
        raise InvalidInputError(
            "mass: damping_ratio needs the moving mass (kg, scalar, per axis or an inertia matrix); for an arm pass "
            "damping=es_impedance.control.impedance.damping_for_ratio(robot, stiffness, damping_ratio), got None")
    if np.ndim(mass) == 2 and dim > 1:
        lam = spd_matrix(mass, "mass", dim, "kg")
        if not np.all(zeta == zeta[0]):
            raise InvalidInputError(f"damping_ratio: a coupled (matrix) inertia takes one ratio for every mode "
                                    f"(a scalar), got {damping_ratio!r}")
        return K, modal_damping(K, zeta[0], lam)
    m = per_axis(mass, "mass", dim, "kg")
    return K, damping_from_ratio(K, zeta, m)


def stiffness_bounds(K: np.ndarray, bounds=None) -> tuple[float, float]:
    """The clamp (lo, hi) of eta for a policy whose stiffness is K: default
    (min K / STIFFNESS_ROOM, max K * STIFFNESS_ROOM); a given pair must hold K inside it
    (lo <= k_i <= hi), else the clamp would not keep K."""
    if bounds is None:
        return float(K.min() / STIFFNESS_ROOM), float(K.max() * STIFFNESS_ROOM)
    try:
        lo, hi = bounds
    except (TypeError, ValueError):
        raise InvalidInputError(f"stiffness_bounds: expected a pair (lo, hi) in N/m, got {bounds!r}") from None
    if not (is_real_number(lo) and is_real_number(hi)) or not (np.isfinite(lo) and np.isfinite(hi)) or not (
            0.0 < float(lo) < float(hi)):
        raise InvalidInputError(f"stiffness_bounds: expected finite 0 < lo < hi (N/m), got {bounds!r}")
    lo, hi = float(lo), float(hi)
    if K.min() < lo or K.max() > hi:
        raise InvalidInputError(
            f"stiffness_bounds: expected (lo, hi) with lo <= stiffness <= hi (the clamp keeps K exactly), got "
            f"({lo:g}, {hi:g}) for stiffness {K.tolist()}")
    return lo, hi


def damping_floor(D: np.ndarray, eps: float, d_min=None) -> float:
    """The damping network's floor d_min (N s/m): default min D - eps^2 (the learned damping
    never drops below the given damping's smallest axis; for a matrix D its smallest
    eigenvalue); a given d_min must be > 0 and <= min D - eps^2 (diag(L) >= eps adds at
    least eps^2)."""
    smallest = float(np.linalg.eigvalsh(D).min()) if D.ndim == 2 else float(D.min())
    top = smallest - eps * eps
    if top <= 0.0:
        raise InvalidInputError(
            f"damping: expected every axis (eigenvalue) > eps^2 = {eps * eps:g} N s/m (D = L L^T + d_min I with "
            f"diag(L) >= eps), got {D.tolist()}")
    if d_min is None:
        return top
    if not is_real_number(d_min) or not np.isfinite(d_min) or not (0.0 < float(d_min) <= top):
        raise InvalidInputError(
            f"d_min: expected a damping floor with 0 < d_min <= min(damping) - eps^2 = {top:g} N s/m, got {d_min!r}")
    return float(d_min)


def spring_damper_params(policy, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The flat parameter vector of ``policy`` (an ESPolicy built with eta_init = K and its
    damping floor) whose law is u = -K x - D v exactly (see the module docstring): a copy of
    its parameters with eta = K, the ICNN's output layer and the damping MLPs' output layers
    set as described. D: (dim,) the diagonal, or a (dim, dim) SPD matrix."""
    theta = policy.get_params()
    pot = policy.potential_net
    dn = policy.damping_net
    pot_view = policy.layout.view(theta, "potential")
    last = pot.num_layers - 1
    for name in (f"Wz{last}", f"Wx{last}", f"b{last}"):
        if name in pot.layout:
            pot.layout.view(pot_view, name)[...] = 0.0
    policy.layout.view(theta, "eta")[:] = K
    damp_view = policy.layout.view(theta, "damping")
    out = dn.num_layers - 1
    for net in dn.nets:
        dn.layout.view(damp_view, f"{net}.W{out}")[...] = 0.0
        dn.layout.view(damp_view, f"{net}.b{out}")[...] = 0.0
    if D.ndim == 2:
        L = np.linalg.cholesky(D - dn.d_min * np.eye(D.shape[0]))
        dn.layout.view(damp_view, f"diag.b{out}")[:] = np.maximum(np.diag(L) - dn.eps, 0.0)
        if dn.num_lower:
            dn.layout.view(damp_view, f"lower.b{out}")[:] = L[dn.tril_rows, dn.tril_cols]
        return theta
    dn.layout.view(damp_view, f"diag.b{out}")[:] = np.maximum(np.sqrt(D - dn.d_min) - dn.eps, 0.0)
    return theta
