"""Torch modules of the ES policy: the autograd reference for the hand-derived numpy
and compiled paths, and a differentiable version for users who train by gradient.

``TorchESPolicy.from_policy(pi)`` copies an :class:`~es_impedance.ESPolicy`'s parameters
into ``nn.Parameter`` blocks (float64). ``action`` differentiates V_d with autograd:
u = -dV_d/dx - D(v) v. ``to_flat()`` returns the flat vector in the ESPolicy layout.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .es_policy import ESPolicy, shaped_potential

__all__ = ["TorchESPolicy"]


class TorchESPolicy(nn.Module):
    def __init__(self, policy: ESPolicy) -> None:
        super().__init__()
        self.dim = policy.dim
        self._pot = policy.potential_net
        self._damp = policy.damping_net
        self.eta_bounds = policy.eta_bounds
        theta = policy.get_params()
        self._names: list[tuple[str, str]] = []
        self.blocks = nn.ParameterDict()
        for prefix, sub in (("potential", self._pot.layout), ("damping", self._damp.layout)):
            base = policy.layout[prefix].offset
            for b in sub.blocks:
                key = f"{prefix}.{b.name}".replace(".", "_")
                self.blocks[key] = nn.Parameter(
                    torch.tensor(theta[base + b.offset : base + b.stop].reshape(b.shape), dtype=torch.float64)
                )
                self._names.append((prefix, b.name))
        self.eta = nn.Parameter(torch.tensor(policy.eta, dtype=torch.float64))
        c = policy.centering
        self.register_buffer("offset", torch.tensor(c.offset, dtype=torch.float64))
        self.register_buffer("psi_offset", torch.tensor(c.value, dtype=torch.float64))
        self._layout = policy.layout

    @classmethod
    def from_policy(cls, policy: ESPolicy) -> "TorchESPolicy":
        return cls(policy)

    def _p(self, prefix: str, name: str) -> torch.Tensor:
        return self.blocks[f"{prefix}.{name}".replace(".", "_")]

    def psi(self, x: torch.Tensor) -> torch.Tensor:
        """Raw ICNN Psi(x), x (..., dim) -> (...)."""
        g = self._pot.activation.torch_g
        z = None
        for k in range(self._pot.num_layers):
            a = x @ self._p("potential", f"Wx{k}").T
            if k > 0:
                a = a + z @ torch.relu(self._p("potential", f"Wz{k}")).T
            if self._pot.bias:
                a = a + self._p("potential", f"b{k}")
            z = g(a)
        return z[..., 0]

    def potential(self, x: torch.Tensor) -> torch.Tensor:
        """V_d(x) (the same :func:`~es_impedance.policy.es_policy.shaped_potential` as the numpy path)."""
        return shaped_potential(torch.clamp(self.eta, *self.eta_bounds), x, self.psi(x + self.offset), self.psi_offset)

    def damping(self, v: torch.Tensor) -> torch.Tensor:
        dim = self.dim
        outs = {}
        for net in self._damp.nets:
            h = v
            for j in range(self._damp.num_layers):
                h = h @ self._p("damping", f"{net}.W{j}").T + self._p("damping", f"{net}.b{j}")
                if j < self._damp.num_layers - 1:
                    h = torch.tanh(h)
            outs[net] = h
        diag = torch.relu(outs["diag"]) + self._damp.eps
        L = torch.diag_embed(diag)
        if self._damp.num_lower:
            rows, cols = np.tril_indices(dim, -1)
            low = torch.zeros(v.shape[:-1] + (dim, dim), dtype=v.dtype)
            low[..., rows, cols] = outs["lower"]
            L = L + low
        return L @ L.transpose(-1, -2) + self._damp.d_min * torch.eye(dim, dtype=v.dtype)

    def action(self, x: torch.Tensor, v: torch.Tensor, create_graph: bool = False) -> torch.Tensor:
        """u = -grad V_d(x) - D(v) v with grad V_d from autograd."""
        if not x.requires_grad:
            x = x.detach().requires_grad_(True)
        V = self.potential(x)
        (grad,) = torch.autograd.grad(V.sum(), x, create_graph=create_graph)
        return -grad - (self.damping(v) @ v.unsqueeze(-1)).squeeze(-1)

    def to_flat(self) -> np.ndarray:
        theta = np.zeros(self._layout.size)
        for prefix, name in self._names:
            sub = self._pot.layout if prefix == "potential" else self._damp.layout
            b = sub[name]
            base = self._layout[prefix].offset
            theta[base + b.offset : base + b.stop] = self._p(prefix, name).detach().numpy().ravel()
        e = self._layout["eta"]
        theta[e.offset : e.stop] = self.eta.detach().numpy()
        return theta
