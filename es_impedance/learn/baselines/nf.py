"""NF-CEM baseline: the normalizing-flow policy of Khader et al. (ICRA 2021), in numpy.

A diffeomorphism phi: R^d -> R^d (a RealNVP flow) carries a fixed spring-damper from
the latent space to the task space:

    u(x, xdot) = -J(x)^T K (phi(x) - phi(0)) - J(x)^T D J(x) xdot,   J = dphi/dx
    V(x)       = 1/2 (phi(x) - phi(0))^T K (phi(x) - phi(0))          (J; grad V = J^T K (phi - phi(0)))
    D_x(x)     = J(x)^T D J(x)                                         (N s/m)

with K = k I (N/m, ``stiffness``) and D = c I (N s/m, ``damping``; the paper's D = I).
V >= 0, V(0) = 0, and since phi is a bijection with an invertible Jacobian, V(x) = 0
only at x = 0 and D_x is positive definite everywhere: the closed loop of a fully
actuated mechanical system is passive with storage V + kinetic energy. V is radially
unbounded (each coupling keeps the conditioning coordinates and maps the others to
x exp(s) + t with exp(s) >= 1/e and |t| bounded, so |phi(x) - phi(0)| >= e^{-2 n_flows}
|x| - const), but V is NOT convex in general (the pull-back of a quadratic through a
nonlinear map) and not monotone along rays, and D_x has no eigenvalue floor (its
smallest eigenvalue can be tiny where the coupling cross terms are large).
D_x depends on the position x, not on the velocity: an interface that asks for D(v)
(``verify``'s) sees :meth:`damping` evaluated at the point it passes, and verify's
action-structure and passivity checks (u = -grad V - D(v) v) do not apply.

Flow. ``n_flows`` RealNVP layers, each two affine couplings with complementary binary
masks m and 1 - m (m_i = 1 for even i): for a coupling with mask m and z = m * x,

    y = m * x + (1 - m) * (x * exp(s(z)) + t(z))
    s(z) = tanh(W2s tanh(W1s z + b1s) + b2s),   t(z) = W2t tanh(W1t z + b1t) + b2t

(s is bounded by tanh so exp(s) in [1/e, e]: the flow is bi-Lipschitz for any
parameters), hidden width ``hidden`` (16). The Jacobian of a coupling is

    dy/dx = diag(m + (1 - m) exp(s)) + diag(1 - m) (diag(x exp(s)) ds/dz + dt/dz) diag(m)

and J is the product of the couplings' Jacobians (chain rule, hand-derived; tested
against finite differences and torch autograd).

Flat parameter vector (get/set_params), per coupling c = 0 .. 2 n_flows - 1 in order:
[W1s (h, d), b1s (h), W2s (d, h), b2s (d), W1t (h, d), b1t (h), W2t (d, h), b2t (d)],
row-major. Initialisation: xavier-uniform weights, zero biases. Sizes: d = 2, 2 flows:
656 parameters; d = 3: 920.

Everything is vectorised over a population: :meth:`NFPolicy.population_action` takes
(P, n) parameter vectors and (P, ..., d) states and makes one set of batched matrix
products for all P members.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..._validation import as_state, check_finite_output, param_vector
from ...exceptions import InvalidInputError

__all__ = ["NFPolicy", "NFFlow"]


@dataclass(frozen=True)
class _Block:
    name: str
    shape: tuple[int, ...]
    offset: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


class NFFlow:
    """The RealNVP map phi and its Jacobian for P parameter vectors at once.

    Args:
        dim: d. n_flows: RealNVP layers (two couplings each). hidden: s/t net width.
    """

    def __init__(self, dim: int, n_flows: int = 2, hidden: int = 16) -> None:
        for name, v in (("dim", dim), ("n_flows", n_flows), ("hidden", hidden)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer, got {v!r}")
        if dim < 2:
            raise InvalidInputError(f"dim: expected at least 2 (a coupling needs two coordinate groups), got {dim}")
        self.dim, self.n_flows, self.hidden = int(dim), int(n_flows), int(hidden)
        base = (np.arange(self.dim) % 2 == 0).astype(np.float64)
        self.masks = [base if c % 2 == 0 else 1.0 - base for c in range(2 * self.n_flows)]
        d, h = self.dim, self.hidden
        self.blocks: list[dict[str, _Block]] = []
        off = 0
        for _ in range(2 * self.n_flows):
            blk = {}
            for name, shape in (("W1s", (h, d)), ("b1s", (h,)), ("W2s", (d, h)), ("b2s", (d,)),
                                ("W1t", (h, d)), ("b1t", (h,)), ("W2t", (d, h)), ("b2t", (d,))):
                blk[name] = _Block(name, shape, off)
                off += blk[name].size
            self.blocks.append(blk)
        self.num_params = off

    @property
    def num_couplings(self) -> int:
        return 2 * self.n_flows

    def init_params(self, rng: np.random.Generator) -> np.ndarray:
        """Xavier-uniform weights, zero biases (n,)."""
        theta = np.zeros(self.num_params)
        for blk in self.blocks:
            for b in blk.values():
                if b.name.startswith("W"):
                    fan_out, fan_in = b.shape
                    a = math.sqrt(6.0 / (fan_in + fan_out))
                    theta[b.offset:b.offset + b.size] = rng.uniform(-a, a, b.size)
        return theta

    def _view(self, thetas: np.ndarray, b: _Block) -> np.ndarray:
        return thetas[:, b.offset:b.offset + b.size].reshape((thetas.shape[0],) + b.shape)

    def forward(self, thetas: np.ndarray, x: np.ndarray, jacobian: bool = True):
        """phi(x) and J = dphi/dx.

        thetas (P, n); x (P, B, d). Returns y (P, B, d) and J (P, B, d, d) (or None).
        """
        P, B, d = x.shape
        y = x
        J = np.broadcast_to(np.eye(d), (P, B, d, d)).copy() if jacobian else None
        for m, blk in zip(self.masks, self.blocks):
            W1s, b1s, W2s, b2s = (self._view(thetas, blk[k]) for k in ("W1s", "b1s", "W2s", "b2s"))
            W1t, b1t, W2t, b2t = (self._view(thetas, blk[k]) for k in ("W1t", "b1t", "W2t", "b2t"))
            z = y * m
            hs = np.tanh(np.einsum("phd,pbd->pbh", W1s, z) + b1s[:, None])
            s = np.tanh(np.einsum("pdh,pbh->pbd", W2s, hs) + b2s[:, None])
            ht = np.tanh(np.einsum("phd,pbd->pbh", W1t, z) + b1t[:, None])
            t = np.einsum("pdh,pbh->pbd", W2t, ht) + b2t[:, None]
            es = np.exp(s)
            y_new = m * y + (1.0 - m) * (y * es + t)
            if jacobian:
                # ds/dz = diag(1 - s^2) W2s diag(1 - hs^2) W1s; dt/dz = W2t diag(1 - ht^2) W1t
                ds = (1.0 - s * s)[..., None] * ((W2s[:, None] * (1.0 - hs * hs)[:, :, None, :]) @ W1s[:, None])
                dt = (W2t[:, None] * (1.0 - ht * ht)[:, :, None, :]) @ W1t[:, None]
                cross = ((1.0 - m)[:, None] * ((y * es)[..., None] * ds + dt)) * m[None, :]
                Jc = cross + np.einsum("pbi,ij->pbij", m + (1.0 - m) * es, np.eye(d))
                J = np.einsum("pbij,pbjk->pbik", Jc, J)
            y = y_new
        return y, J


class NFPolicy:
    """Normalizing-flow spring-damper policy (see the module docstring).

    Args:
        dim: d. n_flows: RealNVP layers (2). hidden: s/t net width (16).
        stiffness: k of K = k I (N/m; the paper: 1 fails on the block, 2 block, 4 peg).
        damping: c of D = c I in the latent space (N s/m; the paper: 1).
        seed: int or numpy Generator of the initialisation.

    Same population interface as :class:`es_impedance.ESPolicy` (``get_params``,
    ``set_params``, ``num_params``, ``population_action``, ``population_centering``), so
    the same CEM trains it; and the single-policy evaluation interface verify uses
    (``potential``, ``potential_grad``, ``damping``, ``action``).
    """

    def __init__(self, dim: int, n_flows: int = 2, hidden: int = 16, stiffness: float = 1.0,
                 damping: float = 1.0, seed: int | np.random.Generator | None = 0) -> None:
        self.flow = NFFlow(dim, n_flows, hidden)
        self.dim = self.flow.dim
        for name, v in (("stiffness", stiffness), ("damping", damping)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v <= 0:
                raise InvalidInputError(f"{name}: expected a finite number > 0, got {v!r}")
        self.k = float(stiffness)
        self.c = float(damping)
        self.num_params = self.flow.num_params
        self._theta = self.flow.init_params(np.random.default_rng(seed))

    # ------------------------------------------------------------------ parameters
    def get_params(self) -> np.ndarray:
        return self._theta.copy()

    def set_params(self, theta) -> None:
        self._theta = param_vector(theta, "theta", self.num_params).copy()

    def config(self) -> dict:
        return {"family": "nf", "dim": self.dim, "n_flows": self.flow.n_flows, "hidden": self.flow.hidden,
                "stiffness": self.k, "damping": self.c}

    def __repr__(self) -> str:
        return (f"NFPolicy(dim={self.dim}, n_flows={self.flow.n_flows}, hidden={self.flow.hidden}, "
                f"stiffness={self.k}, damping={self.c}, num_params={self.num_params})")

    # ------------------------------------------------------------------ populations
    def _thetas(self, thetas) -> np.ndarray:
        return np.ascontiguousarray(param_vector(thetas, "thetas", self.num_params, batched=True))

    def _states(self, P, x, name):
        x = as_state(x, name, self.dim)
        if x.ndim < 2 or x.shape[0] != P:
            raise InvalidInputError(f"{name}: expected shape ({P}, ..., {self.dim}) for {P} policies, got {x.shape}")
        return x

    def population_terms(self, thetas, x):
        """phi(x) - phi(0) (P, ..., d) and J(x) (P, ..., d, d) for P members."""
        thetas = self._thetas(thetas)
        P = thetas.shape[0]
        x = self._states(P, x, "x")
        lead = x.shape
        xb = x.reshape(P, -1, self.dim)
        both = np.concatenate([xb, np.zeros((P, 1, self.dim))], axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            y, J = self.flow.forward(thetas, both)
        dy = y[:, :-1] - y[:, -1:]
        return dy.reshape(lead), J[:, :-1].reshape(lead + (self.dim,))

    def population_action(self, thetas, x, v, offsets=None) -> np.ndarray:
        """u of P members, x and v (P, ..., d) -> (P, ..., d) N. ``offsets`` is accepted
        for interface compatibility and must be None or zeros (the goal is x = 0 by
        construction: phi(x) - phi(0) vanishes there)."""
        thetas = self._thetas(thetas)
        P = thetas.shape[0]
        v = self._states(P, v, "v")
        if offsets is not None and np.any(np.asarray(offsets) != 0):
            raise InvalidInputError("offsets: an NFPolicy has its equilibrium at x = 0; expected None or zeros")
        dy, J = self.population_terms(thetas, x)
        if v.shape != dy.shape:
            raise InvalidInputError(f"v: expected shape {dy.shape} (same as x), got {v.shape}")
        with np.errstate(over="ignore", invalid="ignore"):
            Jv = np.einsum("...ij,...j->...i", J, v)
            u = -np.einsum("...ji,...j->...i", J, self.k * dy + self.c * Jv)
        return check_finite_output(u, "population_action")

    def population_centering(self, thetas) -> tuple[np.ndarray, np.ndarray]:
        """Zeros (P, d), (P,): the equilibrium is at x = 0 for every parameter value."""
        P = self._thetas(thetas).shape[0]
        return np.zeros((P, self.dim)), np.zeros(P)

    def population_potential(self, thetas, x) -> np.ndarray:
        """V of P members: x (P, ..., d) -> (P, ...), J."""
        dy, _ = self.population_terms(thetas, x)
        return check_finite_output(0.5 * self.k * np.sum(dy * dy, axis=-1), "population_potential")

    # ------------------------------------------------------------------ single policy (verify's interface)
    def _single(self, x, name):
        x = as_state(x, name, self.dim)
        return x, x.shape

    def potential(self, x) -> np.ndarray:
        """V(x), x (..., d) -> (...), J."""
        x, lead = self._single(x, "x")
        return self.population_potential(self._theta[None], x.reshape(1, -1, self.dim)).reshape(lead[:-1])

    def potential_grad(self, x) -> np.ndarray:
        """grad V = J^T K (phi(x) - phi(0)), (..., d), N."""
        x, lead = self._single(x, "x")
        dy, J = self.population_terms(self._theta[None], x.reshape(1, -1, self.dim))
        g = self.k * np.einsum("...ji,...j->...i", J, dy)
        return check_finite_output(g.reshape(lead), "potential_grad")

    def damping_at(self, x) -> np.ndarray:
        """Task-space damping J(x)^T D J(x) at positions x (..., d) -> (..., d, d), N s/m."""
        x, lead = self._single(x, "x")
        _, J = self.population_terms(self._theta[None], x.reshape(1, -1, self.dim))
        D = self.c * np.einsum("...ki,...kj->...ij", J, J)
        return check_finite_output(D.reshape(lead + (self.dim,)), "damping")

    def damping(self, v) -> np.ndarray:
        """J^T D J evaluated AT THE POINT passed (the damping depends on the position,
        not on the velocity; see the module docstring). (..., d) -> (..., d, d)."""
        return self.damping_at(v)

    def flow_jacobian(self, x) -> np.ndarray:
        """J = dphi/dx at x (..., d) -> (..., d, d)."""
        x, lead = self._single(x, "x")
        _, J = self.population_terms(self._theta[None], x.reshape(1, -1, self.dim))
        return J.reshape(lead + (self.dim,))

    def flow_map(self, x) -> np.ndarray:
        """phi(x) - phi(0), (..., d)."""
        x, lead = self._single(x, "x")
        dy, _ = self.population_terms(self._theta[None], x.reshape(1, -1, self.dim))
        return dy.reshape(lead)

    def action(self, x, v) -> np.ndarray:
        """u(x, v) (broadcasting (..., d)) -> (..., d), N."""
        x = as_state(x, "x", self.dim)
        v = as_state(v, "v", self.dim)
        xb, vb = np.broadcast_arrays(x, v)
        u = self.population_action(self._theta[None], xb.reshape(1, -1, self.dim), vb.reshape(1, -1, self.dim))
        return u.reshape(xb.shape)

    # ------------------------------------------------------------------ files
    def save(self, path) -> None:
        """Parameters and config in a safetensors file (float64; config in metadata)."""
        import json

        from safetensors.numpy import save_file

        save_file({"theta": np.ascontiguousarray(self._theta)}, str(path), metadata={"config": json.dumps(self.config())})

    @classmethod
    def load(cls, path) -> "NFPolicy":
        import json

        from safetensors import safe_open

        with safe_open(str(path), framework="numpy") as f:
            cfg = json.loads(f.metadata()["config"])
            theta = f.get_tensor("theta")
        if cfg.pop("family", None) != "nf":
            raise InvalidInputError(f"path: {path} is not an NFPolicy file")
        pol = cls(cfg["dim"], cfg["n_flows"], cfg["hidden"], cfg["stiffness"], cfg["damping"])
        pol.set_params(theta)
        return pol
