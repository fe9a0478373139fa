"""Velocity-dependent positive-definite damping D(v) = L(v) L(v)^T + d_min I.

L is lower triangular. Two tanh MLPs of v give its entries:

    diag(L)   = relu(MLP_diag(v)) + eps          (dim outputs)
    tril(L)   = MLP_lower(v)                      (dim (dim - 1) / 2 outputs, linear)

Each MLP: h_0 = v, h_{j+1} = tanh(W_j h_j + b_j) for hidden layers, linear output.
For every v and every parameter value D(v) is symmetric and
lambda_min(D(v)) >= d_min > 0 (L L^T is PSD; eps > 0 makes it PD as well).
Units: for translation D in N s / m.

The authors' code multiplied the diagonal by v once more, which makes D only PSD and
D(0) = 0; this is not reproduced (``verify`` catches it, see the test fixtures).

Flat layout: ``diag.W{j}``, ``diag.b{j}`` for j = 0 .. J, then ``lower.W{j}``,
``lower.b{j}`` (absent when dim == 1). Strictly-lower entries are ordered row-major:
(1,0), (2,0), (2,1), (3,0), ...
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .params import Layout, ParameterOwner
from .._validation import as_state, check_finite_output, hidden_sizes, positive_float, positive_int

__all__ = ["DampingNetwork"]


class DampingNetwork(ParameterOwner):
    """Positive-definite damping matrix D(v).

    Args:
        dim: velocity dimension.
        hidden: hidden widths of each of the two MLPs, e.g. (8, 8).
        eps: added to the ReLU'd diagonal of L (> 0).
        d_min: lower bound on the eigenvalues of D (> 0), N s / m.
        seed: seed or Generator for the xavier-uniform initialisation (biases zero).
    """

    HIDDEN_ARGUMENT = "damping_hidden"  # named in the too-many-parameters error

    def __init__(
        self,
        dim: int,
        hidden: Sequence[int] = (8, 8),
        eps: float = 1e-3,
        d_min: float = 1e-3,
        seed: int | np.random.Generator | None = 0,
    ) -> None:
        self.dim = positive_int(dim, "dim")
        self.hidden = hidden_sizes(hidden, "damping_hidden")
        self.eps = positive_float(eps, "eps")
        self.d_min = positive_float(d_min, "d_min")
        self.num_lower = self.dim * (self.dim - 1) // 2
        self.layout = Layout()
        self.nets = ["diag"] + (["lower"] if self.num_lower else [])
        for net in self.nets:
            sizes = (self.dim,) + self.hidden + ((self.dim,) if net == "diag" else (self.num_lower,))
            for j in range(len(sizes) - 1):
                self.layout.add(f"{net}.W{j}", (sizes[j + 1], sizes[j]))
                self.layout.add(f"{net}.b{j}", (sizes[j + 1],))
        self._allocate(seed)
        self.tril_rows, self.tril_cols = np.tril_indices(self.dim, -1)

    @property
    def num_layers(self) -> int:
        return len(self.hidden) + 1

    def mlp(self, theta: np.ndarray, net: str, vb: np.ndarray) -> np.ndarray:
        """Run MLP ``net`` on vb (P, B, dim) -> (P, B, out)."""
        batched = theta.ndim == 2
        h = vb
        for j in range(self.num_layers):
            Wt = np.swapaxes(self.layout.view(theta, f"{net}.W{j}"), -1, -2)
            b = self.layout.view(theta, f"{net}.b{j}")
            if not batched:
                Wt, b = Wt[None], b[None]
            h = h @ Wt + b[:, None, :]
            if j < self.num_layers - 1:
                h = np.tanh(h)
        return h

    def cholesky_factor(self, theta: np.ndarray, vb: np.ndarray) -> np.ndarray:
        """L(v) for vb of shape (P, B, dim) -> (P, B, dim, dim)."""
        L = np.zeros(vb.shape + (self.dim,))
        diag = np.maximum(self.mlp(theta, "diag", vb), 0.0) + self.eps
        idx = np.arange(self.dim)
        L[..., idx, idx] = diag
        if self.num_lower:
            L[..., self.tril_rows, self.tril_cols] = self.mlp(theta, "lower", vb)
        return L

    def evaluate(self, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Reference numpy D(v), vectorised over parameters (theta (P, n)) and states.

        v: (..., dim) for a single theta, (P, ..., dim) for a population.
        """
        batched = theta.ndim == 2
        lead = v.shape[:-1]
        vb = v.reshape((theta.shape[0] if batched else 1), -1, self.dim)
        L = self.cholesky_factor(theta, vb)
        D = L @ np.swapaxes(L, -1, -2) + self.d_min * np.eye(self.dim)
        return D.reshape(lead + (self.dim, self.dim))

    def matrix(self, v) -> np.ndarray:
        """D(v), v of shape (..., dim) -> (..., dim, dim)."""
        v = as_state(v, "v", self.dim)
        with np.errstate(over="ignore", invalid="ignore"):
            return check_finite_output(self.evaluate(self.params, v), "D(v)")

    def config(self) -> dict:
        return {"dim": self.dim, "hidden": list(self.hidden), "eps": self.eps, "d_min": self.d_min}

    def __repr__(self) -> str:
        return (
            f"DampingNetwork(dim={self.dim}, hidden={self.hidden}, eps={self.eps}, "
            f"d_min={self.d_min}, num_params={self.num_params})"
        )
