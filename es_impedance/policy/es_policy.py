"""The energy-shaping (ES) policy in generalised coordinates.

    u(x, v) = -S x - grad Psi(x) - D(v) v
    V_d(x)  = 1/2 x^T S x + Psi(x)                 (shaped potential, J)

x is the error to the goal (goal at x = 0), v = dx/dt. S = diag(clamp(eta, lo, hi))
(N/m for translation), Psi an ICNN (:mod:`es_impedance.policy.potential`), D(v) positive
definite (:mod:`es_impedance.policy.damping`). For a gravity-compensated, fully actuated
Lagrangian system with storage V = V_d(x) + 1/2 v^T M(x) v this gives
dV/dt = -v^T D(v) v + v^T f_ext <= v^T f_ext for every parameter value.

When Psi has biases (or an activation with g(0) != 0) its minimum x* is not at 0. The
policy then acts on the re-centred potential Psi_c(x) = Psi(x + x*) - Psi(x*), with x*
found by the convex program of :mod:`es_impedance.policy.centering`; it refuses to act
(:class:`NotCenteredError`) while x* is not known for the current parameters.

Flat parameter vector (``get_params``/``set_params``), in order:

    [ ICNN (see ICNNPotential) | eta (dim) | damping (see DampingNetwork) ]

Parameter counts with the paper's sizes: dim 2, ICNN (16, 16), damping (8, 8): 559;
dim 3, ICNN (24, 24), damping (12, 12): 1236 (the authors' counts).

Why one module of this length: ESPolicy is one class, and ``verify.artefact`` checks
that every function in ``vars(ESPolicy)`` is the class's own definition; its methods
stay in it (a mixin would hide them from that check).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import kernel as _kernels
from .params import Layout
from .._validation import as_state, check_finite_output, param_vector, real_array
from .activations import Activation, activation_kernel
from .damping import DampingNetwork
from ..exceptions import InvalidInputError, NonFiniteOutputError, NotCenteredError
from .potential import ICNNPotential
from .specialise import specialise

__all__ = ["ESPolicy", "Centering", "shaped_potential"]


def shaped_potential(stiffness, x, psi, psi_at_offset):
    """V_d(x) = 1/2 x^T S x + (Psi(x + x*) - Psi(x*)), J: the shaped potential, written once.

    stiffness: S diagonal (..., dim), N/m; x (..., dim), m; psi = Psi(x + x*) (...) and
    psi_at_offset = Psi(x*) (scalar or broadcasting to psi), J. numpy arrays or torch
    tensors (the torch reference calls it too). Its compiled twin is
    :func:`es_impedance.policy.kernel.potential_value`."""
    return 0.5 * (stiffness * x * x).sum(axis=-1) + (psi - psi_at_offset)


def _quiet(method):
    """Silence numpy overflow warnings: results are checked by ``_finite`` and a
    NonFiniteOutputError is raised instead."""

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore"):
            return method(*args, **kwargs)

    return wrapper


@dataclass(frozen=True)
class Centering:
    """Where the potential's minimum was moved to the goal.

    status: "not_needed" (no biases and g(0) = g'(0) = 0: Psi(0) = 0, grad Psi(0) = 0
    by construction), "centred" (x* located by a convex solve for the current
    parameters) or "pending" (parameters changed, x* unknown: the policy refuses to act).
    offset: x* (the policy evaluates Psi(x + x*) - Psi(x*)); value: Psi(x*).
    """

    status: str
    offset: np.ndarray = field(repr=False)
    value: float
    solver: str | None = None
    solver_status: str | None = None
    solve_time: float | None = None

    @property
    def ready(self) -> bool:
        return self.status in ("not_needed", "centred")

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "offset": [float(o) for o in self.offset],
            "value": float(self.value),
            "solver": self.solver,
            "solver_status": self.solver_status,
            "solve_time": self.solve_time,
        }


class ESPolicy:
    """Energy-shaping policy u = -S x - grad Psi(x) - D(v) v (see module docstring).

    Args:
        dim: coordinate dimension.
        icnn_hidden: ICNN hidden widths.
        damping_hidden: hidden widths of each damping MLP.
        icnn_bias: give the ICNN biases (then the minimum is located and re-centred).
        seed: seed or numpy Generator of the initialisation.
        smoothing: d of the smooth ReLU (> 0).
        activation: ICNN activation (default smooth ReLU with ``smoothing``).
        eps: damping diagonal offset (> 0). d_min: damping eigenvalue floor (> 0).
        eta_init: initial raw stiffness (0.1 as in the paper), scalar or (dim,).
        eta_bounds: (lo, hi) clamp of eta, 0 < lo < hi (paper: (1e-3, 5)).
        recenter: "auto" (re-locate the minimum on every set_params) or "manual"
            (call :meth:`recenter` yourself; the policy refuses to act until then).
    """

    def __init__(
        self,
        dim: int,
        icnn_hidden: Sequence[int] = (16, 16),
        damping_hidden: Sequence[int] = (8, 8),
        icnn_bias: bool = False,
        seed: int | np.random.Generator | None = 0,
        *,
        smoothing: float = 0.01,
        activation: Activation | None = None,
        eps: float = 1e-3,
        d_min: float = 1e-3,
        eta_init: float | Sequence[float] = 0.1,
        eta_bounds: tuple[float, float] = (1e-3, 5.0),
        recenter: str = "auto",
        check_activation: bool = True,
    ) -> None:
        rng = np.random.default_rng(seed)
        self.potential_net = ICNNPotential(
            dim, icnn_hidden, bias=icnn_bias, smoothing=smoothing, activation=activation,
            seed=rng, check_activation=check_activation,
        )
        self.dim = self.potential_net.dim
        self.damping_net = DampingNetwork(self.dim, damping_hidden, eps=eps, d_min=d_min, seed=rng)
        self.eta_bounds = _eta_bounds(eta_bounds)
        if recenter not in ("auto", "manual"):
            raise InvalidInputError(f"recenter: expected 'auto' or 'manual', got {recenter!r}")
        self.recenter_mode = recenter

        self.layout = Layout()
        self.layout.add("potential", (self.potential_net.num_params,))
        self.layout.add("eta", (self.dim,))
        self.layout.add("damping", (self.damping_net.num_params,))
        self.num_params = self.layout.size
        self._theta = np.zeros(self.num_params)
        self.potential_net.bind(self.layout.view(self._theta, "potential"))
        self.damping_net.bind(self.layout.view(self._theta, "damping"))
        try:
            eta0 = np.broadcast_to(np.asarray(eta_init, dtype=np.float64), (self.dim,))
        except (TypeError, ValueError):
            eta0 = None
        if eta0 is None or not np.isfinite(eta0).all() or (eta0 <= 0).any():
            raise InvalidInputError(f"eta_init: expected finite values > 0 (scalar or ({self.dim},)), got {eta_init!r}")
        self.layout.view(self._theta, "eta")[:] = eta0
        self._ints, self._floats = _kernels.build_tables(self)
        self._kernel_name = self.potential_net.activation.kernel  # the compiled twin the tables are for
        self._compiled: dict = {}
        self._zero_offset = np.zeros(self.dim)
        self._centering = Centering("not_needed", self._zero_offset, 0.0)
        self._centred_params: np.ndarray | None = None
        if self.potential_net.needs_centering:
            self._centering = Centering("pending", self._zero_offset, 0.0)
            if recenter == "auto":
                self.recenter()

    @classmethod
    def from_impedance(
        cls,
        stiffness,
        *,
        damping_ratio=None,
        damping=None,
        mass=None,
        dim: int = 3,
        icnn_hidden: Sequence[int] = (16, 16),
        damping_hidden: Sequence[int] = (8, 8),
        seed: int | np.random.Generator | None = 0,
        stiffness_bounds: tuple[float, float] | None = None,
        d_min: float | None = None,
        eps: float = 1e-3,
        smoothing: float = 0.01,
        activation: Activation | None = None,
    ) -> "ESPolicy":
        """The classical spring-damper u = -K x - D v as an ES policy, exactly (to rounding)
        at every x and v, learnable from there (see :mod:`es_impedance.policy.impedance`).

        Args:
            stiffness: K (N/m), a number > 0 or ``dim`` of them (the diagonal).
            damping_ratio: zeta (1 = critically damped), scalar or per axis, with ``mass``:
                D = 2 zeta sqrt(K m) per axis; with an inertia matrix as ``mass``, one zeta
                for every mode (:func:`~es_impedance.policy.impedance.modal_damping`). For an
                arm, pass instead ``damping=es_impedance.control.impedance.damping_for_ratio(
                robot, K, zeta[, coupled=True])``, from the arm's translational Cartesian inertia.
            damping: D (N s/m), scalar, per axis or a (dim, dim) symmetric positive-definite
                matrix (exactly one of damping_ratio, damping).
            mass: the moving mass (kg), scalar, per axis or a (dim, dim) SPD inertia matrix;
                only with damping_ratio.
            dim: coordinates of x (3 for a tool position).
            icnn_hidden, damping_hidden, seed, eps, smoothing, activation: as the constructor;
                the hidden layers keep their seeded initialisation.
            stiffness_bounds: the clamp (lo, hi) of the learnable stiffness (N/m), holding
                K; default (min K / 10, 10 max K).
            d_min: the damping floor that learning keeps (N s/m), 0 < d_min <= min D - eps^2
                (a matrix D: its smallest eigenvalue); default min D - eps^2 (diag(L) >= eps
                adds eps^2, so D(v) = D exactly at init).

        Returns an ESPolicy with S = K, grad Psi = 0 everywhere (the ICNN's output layer is
        zero; Psi stays input-convex when it is learned) and D(v) = D (diag(D) for per-axis
        values) for every v.
        InvalidInputError names the argument that is wrong.
        """
        from . import impedance

        K, D = impedance.spring_damper_gains(stiffness, damping_ratio, damping, mass, dim)
        bounds = impedance.stiffness_bounds(K, stiffness_bounds)
        eps = float(eps) if isinstance(eps, (int, float, np.floating)) and not isinstance(eps, bool) else eps
        if not isinstance(eps, float) or not math.isfinite(eps) or eps <= 0:
            raise InvalidInputError(f"eps: expected a finite number > 0 (the damping factor's diagonal offset), got {eps!r}")
        floor = impedance.damping_floor(D, eps, d_min)
        policy = cls(int(dim), icnn_hidden, damping_hidden, icnn_bias=False, seed=seed, smoothing=smoothing,
                     activation=activation, eps=eps, d_min=floor, eta_init=K, eta_bounds=bounds)
        policy.set_params(impedance.spring_damper_params(policy, K, D))
        return policy

    # ------------------------------------------------------------------ parameters
    def get_params(self) -> np.ndarray:
        """Copy of the flat parameter vector (num_params,)."""
        return self._theta.copy()

    def set_params(self, theta) -> None:
        """Set all parameters from a flat vector (num_params,); re-centres if needed."""
        self._theta[:] = param_vector(theta, "theta", self.num_params)
        if self.potential_net.needs_centering:
            self._centering = Centering("pending", self._zero_offset, 0.0)
            if self.recenter_mode == "auto":
                self.recenter()

    @property
    def eta(self) -> np.ndarray:
        """Raw stiffness parameters (before the clamp)."""
        return self.layout.view(self._theta, "eta").copy()

    @property
    def stiffness(self) -> np.ndarray:
        """S diagonal = clamp(eta, lo, hi), (dim,)."""
        return np.clip(self.layout.view(self._theta, "eta"), *self.eta_bounds)

    def parameter_table(self) -> list[dict]:
        """Name, shape and [start, stop) of every block of the flat parameter vector."""
        pot = self.potential_net.layout.describe(self.layout["potential"].offset)
        eta = [{"name": "eta", "shape": [self.dim], **_span(self.layout["eta"])}]
        damp = self.damping_net.layout.describe(self.layout["damping"].offset)
        return [dict(r, name="potential." + r["name"]) for r in pot] + eta + [
            dict(r, name="damping." + r["name"]) for r in damp
        ]

    # ------------------------------------------------------------------ centring
    @property
    def centering(self) -> Centering:
        """A snapshot of where the minimum was moved: its ``offset`` is a copy, so changing
        it cannot move the policy's equilibrium behind a "centred" status."""
        self._check_centering_current()
        c = self._centering
        return dataclasses.replace(c, offset=c.offset.copy())

    @property
    def needs_centering(self) -> bool:
        return self.potential_net.needs_centering

    def recenter(self) -> Centering:
        """Locate x* = argmin Psi by a convex program and act on Psi(x + x*) - Psi(x*)."""
        from .centering import locate_minimum

        if not self.needs_centering:
            return self._centering
        self._centering = Centering("pending", self._zero_offset, 0.0)
        res = locate_minimum(self.potential_net)
        self._centering = Centering(
            "centred", np.asarray(res.x, dtype=np.float64).copy(), float(res.value),
            solver=getattr(res, "solver", None), solver_status=res.status,
            solve_time=getattr(res, "solve_time", None),
        )
        self._centred_params = self.potential_net.params.copy()
        return self._centering

    def _check_centering_current(self) -> None:
        if self._centering.status == "centred" and not np.array_equal(
            self._centred_params, self.potential_net.params
        ):
            self._centering = Centering("pending", self._zero_offset, 0.0)

    def require_centred(self) -> Centering:
        """The current :class:`Centering` (offset and Psi(x*) the compiled callers pass to the
        kernels; read them, never write), or NotCenteredError while the minimum is not
        located for the current parameters."""
        self._check_centering_current()
        c = self._centering
        if not c.ready:
            raise NotCenteredError(
                "this policy's potential has biases (or g(0) != 0) and its minimum has not been "
                "located for the current parameters; call policy.recenter() (or construct with "
                "recenter='auto') before evaluating it"
            )
        return c

    # ------------------------------------------------------------------ evaluation
    @_quiet
    def potential(self, x) -> np.ndarray:
        """V_d(x) = 1/2 x^T S x + Psi_c(x), x (..., dim) -> (...), J."""
        x = as_state(x, "x", self.dim)
        c = self.require_centred()
        psi = self.potential_net.evaluate(self.potential_net.params, x + c.offset, order=0)[0]
        return _finite(shaped_potential(self.stiffness, x, psi, c.value), "potential")

    @_quiet
    def potential_grad(self, x) -> np.ndarray:
        """grad V_d(x) = S x + grad Psi_c(x), (..., dim), N."""
        x = as_state(x, "x", self.dim)
        c = self.require_centred()
        g = self.potential_net.evaluate(self.potential_net.params, x + c.offset, order=1)[1]
        return _finite(self.stiffness * x + g, "potential_grad")

    @_quiet
    def potential_hessian(self, x) -> np.ndarray:
        """Hessian of V_d, S + Hess Psi_c(x), (..., dim, dim), N/m."""
        x = as_state(x, "x", self.dim)
        c = self.require_centred()
        H = self.potential_net.evaluate(self.potential_net.params, x + c.offset, order=2)[2]
        return _finite(H + np.diag(self.stiffness), "potential_hessian")

    @_quiet
    def damping(self, v) -> np.ndarray:
        """D(v), v (..., dim) -> (..., dim, dim), N s/m."""
        v = as_state(v, "v", self.dim)
        return _finite(self.damping_net.evaluate(self.damping_net.params, v), "damping")

    def action(self, x, v) -> np.ndarray:
        """u = -grad V_d(x) - D(v) v, x and v (..., dim) broadcasting -> (..., dim), N."""
        if self.uses_kernel:
            xa = real_array(x, "x")
            va = real_array(v, "v")
            dim = self.dim
            if xa.shape == (dim,) and va.shape == (dim,):
                c = self.require_centred()
                out = np.empty(dim)
                code = self.compiled(_kernels.action_single)(self._theta, self._ints, self._floats, c.offset, xa, va,
                                                             out)
                if code:
                    self._kernel_error(code, xa, va)
                return out
            xa = as_state(xa, "x", dim)
            va = as_state(va, "v", dim)
            xb, vb = np.broadcast_arrays(xa, va)
            c = self.require_centred()
            out = np.empty(xb.shape)
            code = self.compiled(_kernels.action_population)(
                self._theta[None], self._ints, self._floats, c.offset[None],
                np.ascontiguousarray(xb).reshape(1, -1, dim), np.ascontiguousarray(vb).reshape(1, -1, dim),
                out.reshape(1, -1, dim),
            )
            if code:
                self._kernel_error(code, xa, va)
            return out
        return self.action_reference(x, v)

    @_quiet
    def action_reference(self, x, v) -> np.ndarray:
        """The numpy reference of :meth:`action` (vectorised, no compiled code)."""
        x = as_state(x, "x", self.dim)
        v = as_state(v, "v", self.dim)
        D = self.damping(v)
        return _finite(-self.potential_grad(x) - np.einsum("...ij,...j->...i", D, v), "action")

    @property
    def uses_kernel(self) -> bool:
        """True when the compiled fast path serves :meth:`action` (the library's networks and
        an activation with a registered compiled twin); otherwise the numpy reference does."""
        return (
            type(self.potential_net) is ICNNPotential
            and type(self.damping_net) is DampingNetwork
            and self.potential_net.activation.kernel is not None
        )

    @property
    def kernel_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta, I, F): the live flat parameter vector and the index and float tables that
        the compiled functions read (:mod:`es_impedance.policy.kernel`). Read only."""
        return self._theta, self._ints, self._floats

    def compiled(self, root):
        """The compiled function ``root`` (one of :mod:`es_impedance.policy.kernel`, or a
        compiled caller of them such as the Cartesian law) specialised for this policy's
        activation (:func:`es_impedance.policy.specialise.specialise`); call it with
        :attr:`kernel_tables`. InvalidInputError when the activation has no compiled twin."""
        fn = self._compiled.get(root)
        if fn is None:
            if self._kernel_name is None:
                raise InvalidInputError(
                    f"activation {self.potential_net.activation.name!r} has no compiled twin: this policy runs "
                    "its numpy reference (uses_kernel is False)")
            fn = self._compiled[root] = specialise(root, activation_kernel(self._kernel_name))
        return fn

    def _kernel_error(self, code, x, v):
        if code == _kernels.BAD_X:
            as_state(x, "x", self.dim)
        if code == _kernels.BAD_V:
            as_state(v, "v", self.dim)
        raise NonFiniteOutputError(
            "action: the result is not finite (overflow from extreme parameter values or "
            "inputs); refusing to return it"
        )

    # ------------------------------------------------------------------ populations
    def population_centering(self, thetas) -> tuple[np.ndarray, np.ndarray]:
        """Minimum offsets (P, dim) and Psi values (P,) for a population (one convex
        solve per member; zeros when no centring is needed)."""
        thetas = param_vector(thetas, "thetas", self.num_params, batched=True)
        P = thetas.shape[0]
        if not self.needs_centering:
            return np.zeros((P, self.dim)), np.zeros(P)
        from .centering import locate_minimum

        offsets = np.zeros((P, self.dim))
        values = np.zeros(P)
        probe = ICNNPotential(
            self.dim, self.potential_net.hidden, bias=self.potential_net.bias,
            activation=self.potential_net.activation, seed=0, check_activation=False,
        )
        for p in range(P):
            probe.set_params(self.layout.view(thetas[p], "potential"))
            res = locate_minimum(probe)
            offsets[p], values[p] = res.x, res.value
        return offsets, values

    def _population_inputs(self, thetas, x, v=None, offsets=None):
        thetas = param_vector(thetas, "thetas", self.num_params, batched=True)
        P = thetas.shape[0]
        x = as_state(x, "x", self.dim)
        if x.ndim < 2 or x.shape[0] != P:
            raise InvalidInputError(f"x: expected shape ({P}, ..., {self.dim}) for {P} policies, got {x.shape}")
        if v is not None:
            v = as_state(v, "v", self.dim)
            if v.shape != x.shape:
                raise InvalidInputError(f"v: expected shape {x.shape} (same as x), got {v.shape}")
        values = None
        if offsets is None:
            if self.needs_centering:
                offsets, values = self.population_centering(thetas)
            else:
                offsets, values = np.zeros((P, self.dim)), np.zeros(P)
        else:
            offsets = as_state(offsets, "offsets", self.dim)
            if offsets.shape != (P, self.dim):
                raise InvalidInputError(f"offsets: expected shape ({P}, {self.dim}), got {offsets.shape}")
        return thetas, x, v, np.ascontiguousarray(offsets), values

    def population_action(self, thetas, x, v, offsets=None) -> np.ndarray:
        """Actions of P policies of this architecture in one vectorised call.

        Args:
            thetas: (P, num_params) parameter vectors.
            x, v: (P, dim) or (P, B, ..., dim) states; member p acts on x[p], v[p].
            offsets: (P, dim) potential-minimum offsets for biased potentials (from
                :meth:`population_centering`); computed when omitted.
        Returns:
            (P, ..., dim) actions, N.
        """
        thetas, x, v, offsets, _ = self._population_inputs(thetas, x, v, offsets)
        if not self.uses_kernel:
            return self.population_action_reference(thetas, x, v, offsets)
        P = thetas.shape[0]
        out = np.empty(x.shape)
        code = self.compiled(_kernels.action_population)(
            np.ascontiguousarray(thetas), self._ints, self._floats, offsets,
            np.ascontiguousarray(x).reshape(P, -1, self.dim), np.ascontiguousarray(v).reshape(P, -1, self.dim),
            out.reshape(P, -1, self.dim),
        )
        if code:
            self._kernel_error(code, x, v)
        return out

    def population_action_prepared(self, thetas, x, v, offsets) -> np.ndarray:
        """:meth:`population_action` for a population checked once beforehand (the rollout
        driver's per-step call, :class:`es_impedance.envs.rollout.Population`): thetas
        (P, n) finite float64 C-contiguous, offsets (P, dim), x and v (P, dim) float64.
        No validation or centring here; non-finite x, v or results still raise."""
        if not self.uses_kernel:
            return self.population_action_reference(thetas, x, v, offsets)
        out = np.empty(x.shape)
        P = x.shape[0]
        code = self.compiled(_kernels.action_population)(
            thetas, self._ints, self._floats, offsets, np.ascontiguousarray(x).reshape(P, 1, self.dim),
            np.ascontiguousarray(v).reshape(P, 1, self.dim), out.reshape(P, 1, self.dim),
        )
        if code:
            self._kernel_error(code, x, v)
        return out

    @_quiet
    def population_action_reference(self, thetas, x, v, offsets=None) -> np.ndarray:
        """numpy reference of :meth:`population_action` (batched matrix products)."""
        thetas, x, v, offsets, _ = self._population_inputs(thetas, x, v, offsets)
        P = thetas.shape[0]
        lead = x.shape
        xb = x.reshape(P, -1, self.dim)
        vb = v.reshape(P, -1, self.dim)
        g = self.potential_net.evaluate(self.layout.view(thetas, "potential"), xb + offsets[:, None], order=1)[1]
        S = np.clip(self.layout.view(thetas, "eta"), *self.eta_bounds)[:, None, :]
        D = self.damping_net.evaluate(self.layout.view(thetas, "damping"), vb)
        u = -S * xb - g - np.einsum("pbij,pbj->pbi", D, vb)
        return _finite(u.reshape(lead), "population_action")

    @_quiet
    def population_potential(self, thetas, x, offsets=None, values=None) -> np.ndarray:
        """V_d of P policies: x (P, ..., dim) -> (P, ...), J."""
        thetas, x, _, offsets, computed = self._population_inputs(thetas, x, None, offsets)
        P = thetas.shape[0]
        if values is None:
            if computed is None and self.needs_centering:
                raise InvalidInputError("values: pass Psi(offsets) (P,) together with offsets")
            values = np.zeros(P) if computed is None else computed
        lead = x.shape[:-1]
        xb = x.reshape(P, -1, self.dim)
        psi = self.potential_net.evaluate(self.layout.view(thetas, "potential"), xb + offsets[:, None], order=0)[0]
        S = np.clip(self.layout.view(thetas, "eta"), *self.eta_bounds)[:, None, :]
        V = shaped_potential(S, xb, psi, np.asarray(values, dtype=np.float64)[:, None])
        return _finite(V.reshape(lead), "population_potential")

    # ------------------------------------------------------------------ config
    def config(self) -> dict:
        """Everything needed to rebuild this architecture (stored in policy files)."""
        return {
            "dim": self.dim,
            "icnn_hidden": list(self.potential_net.hidden),
            "damping_hidden": list(self.damping_net.hidden),
            "icnn_bias": self.potential_net.bias,
            "activation": self.potential_net.activation.to_config(),
            "eps": self.damping_net.eps,
            "d_min": self.damping_net.d_min,
            "eta_bounds": list(self.eta_bounds),
            "recenter": self.recenter_mode,
        }

    def __repr__(self) -> str:
        return (
            f"ESPolicy(dim={self.dim}, icnn_hidden={self.potential_net.hidden}, "
            f"damping_hidden={self.damping_net.hidden}, icnn_bias={self.potential_net.bias}, "
            f"num_params={self.num_params}, centering={self._centering.status!r})"
        )


def _eta_bounds(bounds) -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise InvalidInputError(f"eta_bounds: expected a pair (lo, hi), got {bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0.0 or hi <= lo:
        raise InvalidInputError(f"eta_bounds: expected finite 0 < lo < hi, got ({lo}, {hi})")
    return lo, hi


def _span(block) -> dict:
    return {"start": block.offset, "stop": block.stop}


def _finite(arr, what):
    return check_finite_output(arr, what)
