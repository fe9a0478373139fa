"""Deliberately broken policies that ``verify.certify`` must reject, each naming the
check it violates (``BROKEN``), and a correct hand-written policy that must pass.

Each fixture is a function returning a fresh policy object. ESPolicy-based fixtures
install subclassed networks on an ESPolicy (``pi.uses_kernel`` is then False, so the
numpy reference path, which uses the broken networks, serves ``action``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

import es_impedance as es
from es_impedance.policy.damping import DampingNetwork
from es_impedance.policy.es_policy import Centering
from es_impedance.policy.potential import ICNNPotential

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
    "StockBlackBox",
    "NegativeDampingCone",
    "damping_cone",
    "damping_cone_1deg",
    "CurlBall",
    "curl_ball",
    "StockDimple",
    "small_dimple",
    "negative_pocket",
    "GradientJumpSphere",
    "gradient_jump_sphere",
    "generic_direction",
    "SMALL_REGION",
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
        slope_bound=None, curvature_bound=2.0, kernel=None,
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

    def require_centred(self) -> Centering:  # act on the forged centring (the policy reads its own state)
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
        slope_bound=1.0, curvature_bound=None, kernel=None, c1=False,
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
    act = dataclasses.replace(es.smooth_relu(), name="user_smooth_relu", kernel=None)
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


# ----------------------------------------------------------------------------- black boxes around a stock policy
def generic_direction(dim: int = 3, seed: int = 7) -> np.ndarray:
    """A unit vector in no special direction (no component near 0 or near +-1)."""
    rng = np.random.default_rng(seed)
    while True:
        e = rng.standard_normal(dim)
        e /= np.linalg.norm(e)
        if dim == 1 or (np.abs(e).min() > 0.15 and np.abs(e).max() < 0.85):
            return e


class StockBlackBox:
    """The duck-typed protocol around the paper-size stock policy ESPolicy(3, (24, 24),
    (12, 12), seed=0) (no potential_hessian, no centering: search evidence only).
    Subclasses change one method in a small region; everything else is the stock policy."""

    def __init__(self, inner: es.ESPolicy | None = None):
        self.inner = inner if inner is not None else es.ESPolicy(3, (24, 24), (12, 12), seed=0)
        self.dim = self.inner.dim

    def potential(self, x):
        return self.inner.potential(x)

    def potential_grad(self, x):
        return self.inner.potential_grad(x)

    def damping(self, v):
        return self.inner.damping(v)

    def action(self, x, v):
        v = np.asarray(v, dtype=np.float64)
        return -self.potential_grad(x) - np.einsum("...ij,...j->...i", self.damping(v), v)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class NegativeDampingCone(StockBlackBox):
    """D(v) = D0(v) - c(v) q(v) n n^T, n = v / |v|, q = n^T D0(v) n, c = 3 t with
    t = max((cos(v, axis) - cos b) / (1 - cos b), 0) and 1 - cos b = 1.5 (1 - cos a): the
    dissipation v^T D(v) v = (1 - c) q |v|^2 is negative exactly in the cone of half-angle
    ``half_angle_deg`` = a about ``axis`` (down to -2 q |v|^2 on the axis) and D is the
    stock damping outside the wider cone b; continuous everywhere. The action is -grad V_d
    - D(v) v, so the power identity holds and only the inequality fails. Violates
    "passivity" (and "damping_positive_definite")."""

    def __init__(self, half_angle_deg: float, axis=None):
        super().__init__()
        self.axis = generic_direction(self.dim, 11) if axis is None else np.asarray(axis, dtype=np.float64)
        self.half_angle_deg = float(half_angle_deg)
        self.cos_wide = 1.0 - 1.5 * (1.0 - math.cos(math.radians(self.half_angle_deg)))

    def damping(self, v):
        v = np.asarray(v, dtype=np.float64)
        D = self.inner.damping(v)
        s = np.linalg.norm(v, axis=-1)
        safe = np.where(s > 0, s, 1.0)
        n = v / safe[..., None]
        cos = np.where(s > 0, n @ self.axis, -1.0)
        t = np.clip((cos - self.cos_wide) / (1.0 - self.cos_wide), 0.0, 1.0)
        q = np.einsum("...i,...ij,...j->...", n, D, n)
        return D - (3.0 * t * q)[..., None, None] * np.einsum("...i,...j->...ij", n, n)

    def __repr__(self) -> str:
        return f"NegativeDampingCone(half_angle_deg={self.half_angle_deg})"


def damping_cone(half_angle_deg: float = 30.0) -> NegativeDampingCone:
    """Damping negative in a 30 deg cone of velocities (generic axis). Violates "passivity"."""
    return NegativeDampingCone(half_angle_deg)


def damping_cone_1deg() -> NegativeDampingCone:
    """Damping negative in a 1 deg cone of velocities (solid-angle fraction 7.6e-5).
    Violates "damping_positive_definite" and "passivity"."""
    return NegativeDampingCone(1.0)


def _bump(s2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(1 - s^2)^3 and its derivative in s^2 on s < 1, 0 outside (C^2)."""
    inside = s2 < 1.0
    w = np.where(inside, 1.0 - s2, 0.0)
    return w ** 3, -3.0 * w ** 2


class CurlBall(StockBlackBox):
    """The stock policy whose action gains a non-gradient rotational force
    omega phi(|x - c| / r) J (x - c) inside the ball |x - c| < r (J skew in the plane of
    two generic orthonormal directions, phi the C^2 bump (1 - s^2)^3): potential and
    gradient unchanged, so u != -grad V_d - D v only inside the ball. Violates
    "action_structure" (and "passivity": the curl does work along closed loops)."""

    def __init__(self, center, radius: float, omega: float = 50.0):
        super().__init__()
        self.c = np.asarray(center, dtype=np.float64)
        self.r = float(radius)
        self.omega = float(omega)
        a = generic_direction(self.dim, 3)
        b = generic_direction(self.dim, 5)
        b = b - a * (a @ b)
        b /= np.linalg.norm(b)
        self.J = np.outer(b, a) - np.outer(a, b)

    def action(self, x, v):
        x = np.asarray(x, dtype=np.float64)
        d = x - self.c
        phi, _ = _bump(np.sum(d * d, axis=-1) / self.r ** 2)
        return super().action(x, v) + self.omega * phi[..., None] * (d @ self.J.T)

    def __repr__(self) -> str:
        return f"CurlBall(center={self.c.tolist()}, radius={self.r})"


def curl_ball() -> CurlBall:
    """A 6 cm ball of curl 30 cm from the goal (generic direction). Violates "action_structure"."""
    return CurlBall(0.30 * generic_direction(3, 7), 0.06)


class StockDimple(StockBlackBox):
    """The stock potential minus a C^2 dimple A phi(|x - c| / r) (phi = (1 - s^2)^3): along
    a radius of the dimple the curvature drops by 4.8 A / r^2 at s^2 = 0.6; A is chosen so
    that the drop is 3 times the stock's largest curvature near c (plus 1 N/m), so V_d is
    non-convex in the rim, and small enough that V_d stays positive. Violates "convexity"."""

    def __init__(self, center, radius: float, depth: float = 3.0, amplitude: float | None = None):
        super().__init__()
        self.c = np.asarray(center, dtype=np.float64)
        self.r = float(radius)
        if amplitude is not None:  # an explicit depth A (J): may reach below 0
            self.A = float(amplitude)
            return
        rng = np.random.default_rng(0)
        near = self.c + self.r * rng.uniform(-1.0, 1.0, (256, self.dim))
        k = float(np.linalg.eigvalsh(self.inner.potential_hessian(near))[:, -1].max()) + 1.0
        self.A = depth * k * self.r ** 2 / 4.8
        assert float(self.inner.potential(self.c)) > 2.0 * self.A, "the dimple would reach V_d <= 0"

    def potential(self, x):
        x = np.asarray(x, dtype=np.float64)
        d = x - self.c
        phi, _ = _bump(np.sum(d * d, axis=-1) / self.r ** 2)
        return self.inner.potential(x) - self.A * phi

    def potential_grad(self, x):
        x = np.asarray(x, dtype=np.float64)
        d = x - self.c
        _, dphi = _bump(np.sum(d * d, axis=-1) / self.r ** 2)
        return self.inner.potential_grad(x) - (self.A * 2.0 / self.r ** 2) * dphi[..., None] * d

    def __repr__(self) -> str:
        return f"StockDimple(center={self.c.tolist()}, radius={self.r})"


def small_dimple() -> StockDimple:
    """A 1 cm non-convex dimple 30 cm from the goal (generic direction). Violates "convexity"."""
    return StockDimple(0.30 * generic_direction(3, 13), 0.01)


def negative_pocket() -> StockDimple:
    """A 5 cm pocket 40 cm from the goal (generic direction) where V_d dips to minus its
    stock value: V_d(c) = -V_stock(c) < 0 away from the goal. Violates "minimum_at_goal"
    (and "convexity")."""
    c = 0.40 * generic_direction(3, 19)
    stock = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    return StockDimple(c, 0.05, amplitude=2.0 * float(stock.potential(c)))


class GradientJumpSphere(StockBlackBox):
    """The stock potential plus psi(|x - c|) with psi(rho) = J (r - rho) for r/2 <= rho <= r,
    J (3 r / 4 - rho^2 / r) inside r/2 (C^1 there) and 0 outside: grad V_d jumps by J (N)
    across the sphere |x - c| = r and nowhere else (psi is concave inside, so V_d is not
    convex there either). Violates "gradient_continuity"."""

    def __init__(self, center, radius: float, jump: float = 1.0):
        super().__init__()
        self.c = np.asarray(center, dtype=np.float64)
        self.r = float(radius)
        self.J = float(jump)

    def _psi(self, x):
        d = np.asarray(x, dtype=np.float64) - self.c
        rho = np.linalg.norm(d, axis=-1)
        r, J = self.r, self.J
        val = np.where(rho < 0.5 * r, J * (0.75 * r - rho ** 2 / r), np.where(rho <= r, J * (r - rho), 0.0))
        slope = np.where(rho < 0.5 * r, -2.0 * J * rho / r, np.where(rho <= r, -J, 0.0))
        unit = d / np.where(rho > 0, rho, 1.0)[..., None]
        return val, slope[..., None] * unit

    def potential(self, x):
        return self.inner.potential(x) + self._psi(x)[0]

    def potential_grad(self, x):
        return self.inner.potential_grad(x) + self._psi(x)[1]

    def __repr__(self) -> str:
        return f"GradientJumpSphere(center={self.c.tolist()}, radius={self.r}, jump={self.J})"


def gradient_jump_sphere() -> GradientJumpSphere:
    """A 1 N gradient jump on a 1 cm sphere 30 cm from the goal (generic direction).
    Violates "gradient_continuity"."""
    return GradientJumpSphere(0.30 * generic_direction(3, 17), 0.01, 1.0)


#: small-region black boxes of issue 21 (fixture -> the check that must fail where the
#: default budget's search can find it; the rest must be described by the coverage statement)
SMALL_REGION = {
    curl_ball: "action_structure",
    small_dimple: "convexity",
    gradient_jump_sphere: "gradient_continuity",
    damping_cone_1deg: "damping_positive_definite",
}
