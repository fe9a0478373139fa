"""Deliberately broken policies that ``verify.certify`` must reject, each naming the
check it violates (``BROKEN``), and a correct hand-written policy that must pass.

Each fixture is a function returning a fresh policy object. ESPolicy-based fixtures
install subclassed networks on an ESPolicy (``pi.uses_kernel`` is then False, so the
numpy reference path, which uses the broken networks, serves ``action``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

import es_impedance as es
from es_impedance.activations import KERNEL_NONE
from es_impedance.damping import DampingNetwork
from es_impedance.policy import Centering
from es_impedance.potential import ICNNPotential

__all__ = [
    "BROKEN",
    "negative_z_weight",
    "square_activation",
    "uncentred_biases",
    "semidefinite_damping",
    "indefinite_damping_at_speed",
    "non_gradient_action",
    "QuadraticSpringDamper",
    "spring_damper",
    "DimplePolicy",
    "near_dimple",
    "far_dimple",
    "relu_activation",
    "plain_relu_icnn",
    "LOCAL_BROKEN",
    "user_activation_policy",
]


def _install_potential(pi: es.ESPolicy, net: ICNNPotential) -> None:
    net.bind(pi.layout.view(pi._theta, "potential"))
    pi.potential_net = net


def _install_damping(pi: es.ESPolicy, net: DampingNetwork) -> None:
    net.bind(pi.layout.view(pi._theta, "damping"))
    pi.damping_net = net


# ----------------------------------------------------------------------------- 1
class UnclampedICNN(ICNNPotential):
    """An ICNN whose z-weights are used raw (no ReLU): convexity is not guaranteed."""

    @staticmethod
    def z_weight_map(raw: np.ndarray) -> np.ndarray:
        return raw


def negative_z_weight(dim: int = 2, seed: int = 3) -> es.ESPolicy:
    """All z-weights made non-negative except one output-layer z-weight set clearly
    negative (-2 x the largest): V_d is not convex. Violates "convexity"."""
    pi = es.ESPolicy(dim, (8, 8), (6, 6), seed=seed)
    _install_potential(pi, UnclampedICNN(dim, (8, 8), seed=seed))
    theta = pi.get_params()
    table = {r["name"]: r for r in pi.parameter_table()}
    for name, r in table.items():
        if name.startswith("potential.Wz"):
            theta[r["start"] : r["stop"]] = np.abs(theta[r["start"] : r["stop"]])
    out = table["potential.Wz2"]
    block = theta[out["start"] : out["stop"]]
    block[0] = -2.0 * np.abs(block).max()
    theta[out["start"] : out["stop"]] = block
    pi.set_params(theta)
    assert pi.potential_net.effective_z_weights()[-1].min() < 0
    return pi


# ----------------------------------------------------------------------------- 2
def square_activation_object(nondecreasing: bool = False) -> es.Activation:
    """g(y) = y^2: convex but not monotone. ``nondecreasing=True`` makes it lie."""

    def g(y):
        y = np.asarray(y, dtype=np.float64)
        return y * y

    def dg(y):
        return 2.0 * np.asarray(y, dtype=np.float64)

    def d2g(y):
        return np.full(np.shape(y), 2.0)

    return es.Activation(
        name="square", params={}, g=g, dg=dg, d2g=d2g, torch_g=lambda y: y * y,
        convex=True, nondecreasing=nondecreasing, value_at_zero=0.0, slope_at_zero=0.0,
        slope_bound=None, curvature_bound=2.0, kernel_code=KERNEL_NONE,
    )


def square_activation(dim: int = 2, seed: int = 0) -> es.ESPolicy:
    """An ICNN with the convex but non-monotone activation y^2 (so the composition is
    not convex). Violates "convexity" (structurally: declared nondecreasing=False;
    behaviourally: the midpoint inequality)."""
    return es.ESPolicy(dim, (6, 6), (6, 6), seed=seed, activation=square_activation_object(), check_activation=False)


# ----------------------------------------------------------------------------- 3
class UncentredPolicy(es.ESPolicy):
    """Claims its biased potential is centred (offset 0, value 0) without a solve: it acts
    on the raw biased Psi."""

    @property
    def centering(self) -> Centering:
        return Centering("centred", np.zeros(self.dim), 0.0, solver="none (fixture)", solver_status="forged")

    def _require_centred(self) -> Centering:  # act on the forged centring (the policy reads its own state)
        return self.centering


def uncentred_biases(dim: int = 2, seed: int = 1) -> es.ESPolicy:
    """ICNN biases enabled and non-zero, no re-centring: V_d(0) = Psi(0) > 0 and
    grad V_d(0) != 0. Violates "minimum_at_goal"."""
    pi = UncentredPolicy(dim, (8, 8), (6, 6), icnn_bias=True, seed=seed, recenter="manual")
    rng = np.random.default_rng(seed)
    theta = pi.get_params()
    for r in pi.parameter_table():
        if r["name"].startswith("potential.b"):
            theta[r["start"] : r["stop"]] = rng.uniform(-0.5, 0.5, r["stop"] - r["start"])
        if r["name"] == f"potential.b{pi.potential_net.num_layers - 1}":
            theta[r["start"] : r["stop"]] = 1.0
    pi.set_params(theta)
    psi0, g0, _ = pi.potential_net.evaluate(pi.potential_net.params, np.zeros(dim), order=1)
    assert float(psi0) > 0.1 and np.linalg.norm(g0) > 1e-2, (psi0, g0)
    return pi


# ----------------------------------------------------------------------------- 4
class DiagonalTimesVelocityDamping(DampingNetwork):
    """The authors' quirk: the diagonal of L multiplied by v once more, so D(0) = 0 and D
    is only positive semi-definite."""

    def cholesky_factor(self, theta: np.ndarray, vb: np.ndarray) -> np.ndarray:
        L = super().cholesky_factor(theta, vb)
        idx = np.arange(self.dim)
        L[..., idx, idx] = L[..., idx, idx] * vb
        return L


def semidefinite_damping(dim: int = 2, seed: int = 0) -> es.ESPolicy:
    """D(v) = L(v) L(v)^T with diag(L) multiplied by v and d_min = 0: D(0) = 0.
    Violates "damping_positive_definite"."""
    pi = es.ESPolicy(dim, (8, 8), (6, 6), seed=seed)
    net = DiagonalTimesVelocityDamping(dim, (6, 6), seed=seed)
    _install_damping(pi, net)
    net.d_min = 0.0
    return pi


# ----------------------------------------------------------------------------- 5
class FadingDamping(DampingNetwork):
    """D(v) minus c (max(|v| - v_c, 0) / v_c)^2 n n^T: positive definite for |v| <= v_c,
    indefinite (one negative eigenvalue) once |v| exceeds about 2 v_c."""

    v_c = 2.0e3

    def evaluate(self, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        D = super().evaluate(theta, v)
        speed = np.linalg.norm(v, axis=-1)
        ramp = (np.maximum(speed - self.v_c, 0.0) / self.v_c) ** 2
        n = np.ones(self.dim) / np.sqrt(self.dim)
        peak = 4.0 * (1.0 + float(np.abs(theta).max()) ** 2 * self.dim * 16)
        return D - (peak * ramp)[..., None, None] * np.outer(n, n)


def indefinite_damping_at_speed(dim: int = 2, seed: int = 0) -> es.ESPolicy:
    """Damping that is positive definite up to |v| = 2000 and indefinite beyond about
    4000. Violates "damping_positive_definite" (only found by probing large speeds)."""
    pi = es.ESPolicy(dim, (8, 8), (6, 6), seed=seed)
    _install_damping(pi, FadingDamping(dim, (6, 6), seed=seed))
    return pi


# ----------------------------------------------------------------------------- 6
class CurlPolicy(es.ESPolicy):
    """Adds a rotational (non-gradient) force omega J x to the action."""

    omega = 1.0

    def action(self, x, v):
        u = super().action(x, v)
        x = np.asarray(x, dtype=np.float64)
        J = np.zeros((self.dim, self.dim))
        J[0, 1], J[1, 0] = -1.0, 1.0
        return u + self.omega * x @ J.T

    def action_reference(self, x, v):
        return self.action(x, v)


def non_gradient_action(dim: int = 2, seed: int = 0) -> es.ESPolicy:
    """action = -grad V_d - D v + omega J x (J skew): not the gradient of the potential,
    and it injects energy. Violates "action_structure" (and "passivity")."""
    if dim < 2:
        raise ValueError("dim: expected >= 2 for a rotational term")
    return CurlPolicy(dim, (8, 8), (6, 6), seed=seed)


# ----------------------------------------------------------------------------- correct
class QuadraticSpringDamper:
    """A hand-written policy (not an ESPolicy): V_d = 1/2 x^T K x, D constant SPD,
    u = -K x - D v. Satisfies every check."""

    def __init__(self, K: np.ndarray, D: np.ndarray):
        self.K = np.asarray(K, dtype=np.float64)
        self.Dm = np.asarray(D, dtype=np.float64)
        self.dim = self.K.shape[0]

    def potential(self, x):
        x = np.asarray(x, dtype=np.float64)
        return 0.5 * np.einsum("...i,ij,...j->...", x, self.K, x)

    def potential_grad(self, x):
        return np.asarray(x, dtype=np.float64) @ self.K.T

    def potential_hessian(self, x):
        x = np.asarray(x, dtype=np.float64)
        return np.broadcast_to(self.K, x.shape + (self.dim,)).copy()

    def damping(self, v):
        v = np.asarray(v, dtype=np.float64)
        return np.broadcast_to(self.Dm, v.shape + (self.dim,)).copy()

    def action(self, x, v):
        x = np.asarray(x, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        return -(x @ self.K.T) - v @ self.Dm.T

    def __repr__(self) -> str:
        return f"QuadraticSpringDamper(dim={self.dim})"


def spring_damper(dim: int = 3, seed: int = 0) -> QuadraticSpringDamper:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((dim, dim))
    B = rng.standard_normal((dim, dim))
    return QuadraticSpringDamper(A @ A.T + 0.5 * np.eye(dim), 0.2 * B @ B.T + 0.1 * np.eye(dim))


# ----------------------------------------------------------------------------- local violations
class DimplePolicy:
    """A black-box policy (duck-typed protocol, not an ESPolicy) whose potential is convex
    everywhere except a compactly supported dimple:

        V_d(x) = 1/2 k |x|^2 - A phi(|x - c| / r),   phi(s) = (1 - s^2)^3 for s < 1, else 0

    phi is C^2 with support |x - c| < r. Along a radius of the dimple the curvature of
    -A phi is -A phi''(s) / r^2 with phi'' = 6 (1 - s^2)(5 s^2 - 1), down to -4.8 A / r^2 at
    s^2 = 0.6; ``depth`` = 4.8 A / (k r^2) (3: curvature -2k in the dimple's rim). V_d stays
    positive with its only minimum at 0 (the dimple is shallow next to 1/2 k |c|^2), D
    constant SPD, u = -grad V_d - D v: every condition holds except convexity, and only
    inside the ball |x - c| < r.
    """

    def __init__(self, center, radius: float, k: float = 100.0, depth: float = 3.0, damping: float = 10.0):
        self.c = np.asarray(center, dtype=np.float64)
        self.dim = self.c.shape[0]
        self.r = float(radius)
        self.k = float(k)
        self.A = depth * self.k * self.r ** 2 / 4.8
        self.Dm = damping * (np.eye(self.dim) + 0.1 * np.ones((self.dim, self.dim)))

    def _s2(self, x):
        d = x - self.c
        return d, np.sum(d * d, axis=-1) / self.r ** 2

    def potential(self, x):
        x = np.asarray(x, dtype=np.float64)
        _, s2 = self._s2(x)
        return 0.5 * self.k * np.sum(x * x, axis=-1) - self.A * np.where(s2 < 1.0, (1.0 - s2) ** 3, 0.0)

    def potential_grad(self, x):
        x = np.asarray(x, dtype=np.float64)
        d, s2 = self._s2(x)
        w = np.where(s2 < 1.0, (1.0 - s2) ** 2, 0.0)
        return self.k * x + (6.0 * self.A / self.r ** 2) * w[..., None] * d

    def damping(self, v):
        v = np.asarray(v, dtype=np.float64)
        return np.broadcast_to(self.Dm, v.shape + (self.dim,)).copy()

    def action(self, x, v):
        return -self.potential_grad(x) - np.asarray(v, dtype=np.float64) @ self.Dm.T

    def __repr__(self) -> str:
        return f"DimplePolicy(center={self.c.tolist()}, radius={self.r})"


def near_dimple(dim: int = 3, seed: int = 0) -> DimplePolicy:
    """A 5 cm non-convex dimple centred 20 cm from the goal. Violates "convexity"."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(dim)
    return DimplePolicy(0.20 * e / np.linalg.norm(e), 0.05)


def far_dimple(dim: int = 3, seed: int = 1) -> DimplePolicy:
    """A 15 cm non-convex dimple centred 1.2 m from the goal (inside a 7-DOF arm's
    reach). Violates "convexity"."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(dim)
    return DimplePolicy(1.2 * e / np.linalg.norm(e), 0.15)


def relu_activation() -> es.Activation:
    """Plain ReLU: convex and nondecreasing, but not C^1 (g' jumps at 0)."""

    def g(y):
        return np.maximum(np.asarray(y, dtype=np.float64), 0.0)

    def dg(y):
        return (np.asarray(y, dtype=np.float64) > 0.0).astype(np.float64)

    def d2g(y):
        return np.zeros(np.shape(y))

    def torch_g(y):
        import torch

        return torch.relu(y)

    return es.Activation(
        name="relu", params={}, g=g, dg=dg, d2g=d2g, torch_g=torch_g,
        convex=True, nondecreasing=True, value_at_zero=0.0, slope_at_zero=0.0,
        slope_bound=1.0, curvature_bound=None, kernel_code=KERNEL_NONE, c1=False,
    )


def plain_relu_icnn(dim: int = 3, seed: int = 0) -> es.ESPolicy:
    """A paper-size ICNN with plain ReLU: convex, but its gradient (and so the action)
    jumps across the kinks; the stability proof needs a C^1 V_d. Violates
    "gradient_continuity"."""
    return es.ESPolicy(dim, (24, 24), (12, 12), seed=seed, activation=relu_activation())


# ----------------------------------------------------------------------------- proof withheld
def user_activation_policy(dim: int = 3, seed: int = 0) -> es.ESPolicy:
    """A stock ESPolicy whose activation is the smooth ReLU under a user's name
    ("user_smooth_relu", no compiled kernel): the same function and declarations, so every
    check passes and most are proved from structure, but it is not a built-in activation
    (structural fact activation_builtin fails, not required), so "convexity" and
    "gradient_continuity" keep search evidence and the certificate as a whole is NOT
    proved. Violates nothing; withholds one proof."""
    act = dataclasses.replace(es.smooth_relu(), name="user_smooth_relu", kernel_code=KERNEL_NONE)
    return es.ESPolicy(dim, (16, 16), (8, 8), seed=seed, activation=act)


#: local violations only the domain falsifier finds (fixture -> the check that must fail)
LOCAL_BROKEN = {
    near_dimple: "convexity",
    far_dimple: "convexity",
    plain_relu_icnn: "gradient_continuity",
}

#: fixture -> the check certify must fail on it
BROKEN = {
    negative_z_weight: "convexity",
    square_activation: "convexity",
    uncentred_biases: "minimum_at_goal",
    semidefinite_damping: "damping_positive_definite",
    indefinite_damping_at_speed: "damping_positive_definite",
    non_gradient_action: "action_structure",
}


# ----------------------------------------------------------------------------- subtle injection
class SlightlyWeakDampingPolicy(es.ESPolicy):
    """Applies 0.999 D(v) v while damping() reports D(v): the power identity
    dV/dt = v.f - v.D.v is off by 0.001 v.D.v. Violates "passivity" (power_identity) by a
    margin far below the gross violations (found only by a tight pointwise identity)."""

    factor = 0.999

    def action(self, x, v):
        u = super().action(x, v)
        v = np.asarray(v, dtype=np.float64)
        Dv = np.einsum("...ij,...j->...i", self.damping(v), v)
        return u + (1.0 - self.factor) * Dv

    def action_reference(self, x, v):
        return self.action(x, v)


def slightly_weak_damping(dim: int = 2, seed: int = 0) -> es.ESPolicy:
    return SlightlyWeakDampingPolicy(dim, (8, 8), (6, 6), seed=seed)
