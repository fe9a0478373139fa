"""Input-convex neural network potential Psi (the paper's fully connected ICNN).

    a_0     = W_x0 x + b_0,                      z_0 = g(a_0)
    a_k     = W_zk z_{k-1} + W_xk x + b_k,       z_k = g(a_k),   k = 1 .. L-1
    a_L     = w_zL z_{L-1} + w_xL x + b_L,       Psi(x) = g(a_L)   (scalar)

with effective z-weights ``W_zk = relu(raw W_zk) >= 0`` and ``g`` convex and
nondecreasing, so Psi is convex in x; the output passes through g, so Psi >= inf g.
With no biases and g(0) = g'(0) = 0 (the smooth ReLU) Psi(0) = 0 and grad Psi(0) = 0
exactly. Units: x in the policy's coordinates (m for Cartesian translation), Psi in J.

Gradient and Hessian are derived by hand (backpropagation and the exact layer-wise
Hessian below), never by autograd in the numpy path:

    lambda_L = 1,  delta_k = lambda_k * g'(a_k),  lambda_{k-1} = W_zk^T delta_k
    grad Psi = sum_k W_xk^T delta_k
    A_0 = W_x0,  A_k = W_zk diag(g'(a_{k-1})) A_{k-1} + W_xk      (A_k = d a_k / d x)
    Hess Psi = sum_k A_k^T diag(lambda_k * g''(a_k)) A_k           (PSD: lambda, g'' >= 0)

Flat parameter layout (row-major matrices), per layer k = 0 .. L in order:
``Wz{k}`` (n_k, n_{k-1}) for k >= 1, ``Wx{k}`` (n_k, dim), ``b{k}`` (n_k,) if bias.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .params import Layout, ParameterOwner
from .._validation import as_state, check_finite_output, hidden_sizes, positive_int
from .activations import Activation, smooth_relu
from ..exceptions import InvalidInputError

__all__ = ["ICNNPotential"]


class ICNNPotential(ParameterOwner):
    """Convex potential Psi(x) >= 0 (smooth ReLU) from an FICNN.

    Args:
        dim: input dimension.
        hidden: hidden layer widths, e.g. (16, 16).
        bias: add biases (then Psi(0) != 0 in general and a policy must re-centre).
        smoothing: d of the smooth ReLU (ignored when ``activation`` is given).
        activation: an :class:`Activation`; must be declared convex and nondecreasing
            unless ``check_activation=False`` (for deliberately broken fixtures only).
        seed: seed or numpy Generator for the xavier-uniform initialisation.
    """

    HIDDEN_ARGUMENT = "icnn_hidden"  # named in the too-many-parameters error

    def __init__(
        self,
        dim: int,
        hidden: Sequence[int] = (16, 16),
        bias: bool = False,
        smoothing: float = 0.01,
        activation: Activation | None = None,
        seed: int | np.random.Generator | None = 0,
        check_activation: bool = True,
    ) -> None:
        self.dim = positive_int(dim, "dim")
        self.hidden = hidden_sizes(hidden, "icnn_hidden")
        self.bias = bool(bias)
        if activation is None:
            activation = smooth_relu(smoothing)
        if not isinstance(activation, Activation):
            raise InvalidInputError(f"activation: expected an Activation, got {type(activation).__name__}")
        if check_activation and not activation.icnn_admissible:
            raise InvalidInputError(
                f"activation: an ICNN needs a convex, nondecreasing activation; {activation.name!r} "
                f"declares convex={activation.convex}, nondecreasing={activation.nondecreasing}"
            )
        self.activation = activation
        self.widths = self.hidden + (1,)
        self.layout = Layout()
        prev = None
        for k, n in enumerate(self.widths):
            if k > 0:
                self.layout.add(f"Wz{k}", (n, prev))
            self.layout.add(f"Wx{k}", (n, self.dim))
            if self.bias:
                self.layout.add(f"b{k}", (n,))
            prev = n
        self._allocate(seed)

    # ------------------------------------------------------------------ parameters
    @property
    def num_layers(self) -> int:
        """Number of affine layers including the scalar output layer (L + 1)."""
        return len(self.widths)

    @property
    def smoothing(self) -> float | None:
        return self.activation.params.get("smoothing")

    @property
    def needs_centering(self) -> bool:
        """True when Psi(0) = 0 and grad Psi(0) = 0 do not hold by construction."""
        return self.bias or not self.activation.zero_at_zero

    @staticmethod
    def z_weight_map(raw: np.ndarray) -> np.ndarray:
        """Raw z-weights -> effective non-negative weights (ReLU, exact zero clamp)."""
        return np.maximum(raw, 0.0)

    def weights(self, theta: np.ndarray | None = None) -> list[dict]:
        """Effective per-layer weights: dicts with 'Wz' (or None), 'Wx', 'b' (or None).

        ``theta`` may be (num_params,) or a population (P, num_params); views then have a
        leading P axis.
        """
        theta = self.params if theta is None else theta
        out = []
        for k in range(self.num_layers):
            out.append(
                {
                    "Wz": self.z_weight_map(self.layout.view(theta, f"Wz{k}")) if k > 0 else None,
                    "Wx": self.layout.view(theta, f"Wx{k}"),
                    "b": self.layout.view(theta, f"b{k}") if self.bias else None,
                }
            )
        return out

    def effective_z_weights(self) -> list[np.ndarray]:
        """The non-negative z-weight matrices actually used, layers 1 .. L."""
        return [w["Wz"] for w in self.weights()[1:]]

    # ------------------------------------------------------------------ evaluation
    def value(self, x) -> np.ndarray:
        """Psi(x), x of shape (..., dim) -> (...)."""
        x = as_state(x, "x", self.dim)
        with np.errstate(over="ignore", invalid="ignore"):
            return check_finite_output(self.evaluate(self.params, x, order=0)[0], "Psi")

    def grad(self, x) -> np.ndarray:
        """grad Psi(x) -> (..., dim)."""
        x = as_state(x, "x", self.dim)
        with np.errstate(over="ignore", invalid="ignore"):
            return check_finite_output(self.evaluate(self.params, x, order=1)[1], "grad Psi")

    def hessian(self, x) -> np.ndarray:
        """Hessian of Psi at x -> (..., dim, dim)."""
        x = as_state(x, "x", self.dim)
        with np.errstate(over="ignore", invalid="ignore"):
            return check_finite_output(self.evaluate(self.params, x, order=2)[2], "Hessian of Psi")

    def evaluate(self, theta: np.ndarray, x: np.ndarray, order: int = 1):
        """Reference numpy evaluation, vectorised over parameters and states.

        Args:
            theta: (num_params,) or (P, num_params).
            x: states broadcastable against the parameter batch: (..., dim) for a single
                theta; (P, ..., dim) for a population.
            order: 0 value; 1 value and gradient; 2 value, gradient and Hessian.
        Returns:
            (value, grad or None, hessian or None).
        """
        act = self.activation
        layers = self.weights(theta)
        batched = theta.ndim == 2
        # Put the population axis first and flatten the state batch: xb (P, B, dim).
        if batched:
            P = theta.shape[0]
            lead = x.shape[1:-1]
            xb = x.reshape(P, -1, self.dim)
        else:
            lead = x.shape[:-1]
            xb = x.reshape(1, -1, self.dim)

        def W(w):  # (out, in) or (P, out, in) -> (P', in, out) for right-multiplication
            w = w if batched else w[None]
            return np.swapaxes(w, -1, -2)

        def B(b):
            return (b if batched else b[None])[:, None, :]

        pre = []
        z = None
        for k, lay in enumerate(layers):
            a = xb @ W(lay["Wx"])
            if k > 0:
                a = a + z @ W(lay["Wz"])
            if lay["b"] is not None:
                a = a + B(lay["b"])
            pre.append(a)
            z = act.g(a)
        value = z[..., 0]
        grad = hess = None
        if order >= 1:
            lam = np.ones_like(pre[-1])
            lams = [None] * len(layers)
            grad = np.zeros_like(xb)
            for k in range(len(layers) - 1, -1, -1):
                lams[k] = lam
                delta = lam * act.dg(pre[k])
                grad = grad + delta @ np.swapaxes(W(layers[k]["Wx"]), -1, -2)
                if k > 0:
                    lam = delta @ np.swapaxes(W(layers[k]["Wz"]), -1, -2)
        if order >= 2:
            hess = np.zeros(xb.shape + (self.dim,))
            A = None
            for k, lay in enumerate(layers):
                Wx = lay["Wx"] if batched else lay["Wx"][None]
                Ak = np.broadcast_to(Wx[:, None], xb.shape[:2] + Wx.shape[1:])
                if k > 0:
                    Wz = lay["Wz"] if batched else lay["Wz"][None]
                    J = act.dg(pre[k - 1])[..., None] * A
                    Ak = Wz[:, None] @ J + Ak
                A = Ak
                c = lams[k] * act.d2g(pre[k])
                hess = hess + np.swapaxes(A, -1, -2) @ (c[..., None] * A)
        shape = ((theta.shape[0],) if batched else ()) + lead
        value = value.reshape(shape)
        if grad is not None:
            grad = grad.reshape(shape + (self.dim,))
        if hess is not None:
            hess = hess.reshape(shape + (self.dim, self.dim))
        return value, grad, hess

    def config(self) -> dict:
        return {
            "dim": self.dim,
            "hidden": list(self.hidden),
            "bias": self.bias,
            "activation": self.activation.to_config(),
        }

    def __repr__(self) -> str:
        return (
            f"ICNNPotential(dim={self.dim}, hidden={self.hidden}, bias={self.bias}, "
            f"activation={self.activation.name}, num_params={self.num_params})"
        )
