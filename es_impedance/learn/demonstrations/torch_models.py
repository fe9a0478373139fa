"""Populations of policies in torch (float64) and their differentiable rollout: P policies
of one architecture evaluated with P flat parameter vectors (P, n) at once, on batches of
states (P, B, dim); errors e = x - x* in m, velocities in m/s, forces in N.

* :class:`TorchESPopulation`: the ES policy u = -S e - grad Psi(e) - D(v) v, grad Psi by the
  hand-derived backward pass of the ICNN (no double backward; equal to
  :class:`es_impedance.policy.torch_reference.TorchESPolicy` and to ``ESPolicy.action``).
* :class:`TorchNFPopulation`: the NF baseline u = -k J^T (phi(e) - phi(0)) - c J^T J v.
* :func:`torch_rollout`: m xddot = u - b xdot from x0, v0 at the sample times, per sample
  interval ``substeps`` steps of h = dt / substeps, semi-implicit Euler with the damping
  implicit (linearly, D at the step's start state):
  v' = (m I + h (D + b I))^{-1} (m v - h grad V_d(x)), x' = x + h v'; with a force limit
  the clipped policy force is explicit, v' = (m v + h u) / (m + h b). It dissipates for any
  h > 0 in the damping term. :func:`es_impedance.learn.demonstrations.simulate` is its numpy
  twin.

torch is imported when a method runs, not when this module is imported.
"""

from __future__ import annotations

import numpy as np

from ...exceptions import InvalidInputError
from ...policy import ESPolicy

__all__ = ["TorchESPopulation", "TorchNFPopulation", "torch_rollout"]


class TorchESPopulation:
    """P energy-shaping policies of one architecture in torch (float64), parameters as one
    (P, n) tensor in the ESPolicy flat layout (``template.parameter_table()``).

    For an unbiased ICNN with the smooth ReLU (the paper's structure): grad Psi by the
    hand-derived backward pass (lambda_L = 1, delta_k = lambda_k g'(a_k),
    lambda_{k-1} = W_zk^T delta_k, grad Psi = sum_k W_xk^T delta_k), so a rollout needs one
    backward pass, not a double one. :meth:`prepare` maps the parameters to the effective
    weights once per rollout; :meth:`conservative_force` is -grad V_d(e) = -S e - grad Psi(e)
    (N), :meth:`damping_matrix` D(v) (N s/m), :meth:`action` u = -grad V_d - D v.
    """

    def __init__(self, template: ESPolicy) -> None:
        if not isinstance(template, ESPolicy):
            raise InvalidInputError(f"template: expected an ESPolicy, got {type(template).__name__}")
        act = template.potential_net.activation
        if template.potential_net.bias or act.name != "smooth_relu":
            raise InvalidInputError("template: the demonstration fit takes an unbiased ICNN with the smooth ReLU "
                                    f"(the paper's structure), got icnn_bias={template.potential_net.bias}, "
                                    f"activation {act.name!r}")
        self.template = template
        self.dim = template.dim
        self.num_params = template.num_params
        self.table = {r["name"]: (r["start"], r["stop"], tuple(r["shape"])) for r in template.parameter_table()}
        self.n_pot = len(template.potential_net.widths)
        self.smoothing = float(act.params["smoothing"])
        self.eta_bounds = tuple(template.eta_bounds)
        self.eps = float(template.damping_net.eps)
        self.d_min = float(template.damping_net.d_min)
        self.n_damp = template.damping_net.num_layers
        self.nets = tuple(template.damping_net.nets)
        self.tril = np.tril_indices(self.dim, -1)

    def block(self, name: str) -> slice:
        """The columns of block ``name`` (e.g. "eta", "damping.diag.b2") in the flat vector."""
        a, b, _ = self.table[name]
        return slice(a, b)

    def _view(self, theta, name):
        a, b, shape = self.table[name]
        return theta[:, a:b].reshape((theta.shape[0],) + shape)

    def prepare(self, theta) -> dict:
        import torch

        w = {"S": torch.clamp(self._view(theta, "eta"), *self.eta_bounds)[:, None]}
        w["Wx"] = [self._view(theta, f"potential.Wx{k}") for k in range(self.n_pot)]
        w["Wz"] = [None] + [torch.relu(self._view(theta, f"potential.Wz{k}")) for k in range(1, self.n_pot)]
        for net in self.nets:
            w[net] = [(self._view(theta, f"damping.{net}.W{j}").transpose(1, 2),
                       self._view(theta, f"damping.{net}.b{j}")[:, None]) for j in range(self.n_damp)]
        return w

    def grad_psi(self, w, x):
        """grad Psi(e), e (P, B, dim) -> (P, B, dim)."""
        import torch

        d = self.smoothing
        pre, z = [], None
        for k in range(self.n_pot):
            a = torch.bmm(x, w["Wx"][k].transpose(1, 2))
            if k > 0:
                a = a + torch.bmm(z, w["Wz"][k].transpose(1, 2))
            if k < self.n_pot - 1:
                z = torch.where(a <= 0.0, torch.zeros_like(a), torch.where(a < d, a * a / (2.0 * d), a - 0.5 * d))
            pre.append(a)
        lam, grad = None, None
        for k in range(self.n_pot - 1, -1, -1):
            slope = torch.clamp(pre[k] / d, 0.0, 1.0)
            delta = slope if lam is None else lam * slope
            term = torch.bmm(delta, w["Wx"][k])
            grad = term if grad is None else grad + term
            if k > 0:
                lam = torch.bmm(delta, w["Wz"][k])
        return grad

    def conservative_force(self, w, x):
        return -w["S"] * x - self.grad_psi(w, x)

    def _mlp(self, layers, v):
        import torch

        h = v
        for j, (WT, b) in enumerate(layers):
            h = torch.baddbmm(b, h, WT)
            if j < len(layers) - 1:
                h = torch.tanh(h)
        return h

    def damping_matrix(self, w, x, v):
        """D(v) (P, B, dim, dim); x is not used (the ES damping depends on v only)."""
        import torch

        diag = torch.relu(self._mlp(w["diag"], v)) + self.eps
        L = torch.diag_embed(diag)
        if "lower" in self.nets:
            low = self._mlp(w["lower"], v)
            extra = torch.zeros_like(L)
            extra[..., self.tril[0], self.tril[1]] = low
            L = L + extra
        eye = torch.eye(self.dim, dtype=v.dtype)
        return L @ L.transpose(-1, -2) + self.d_min * eye

    def forces(self, w, x, v):
        """(conservative force, damping matrix) at (x, v): the integrator's two terms."""
        return self.conservative_force(w, x), self.damping_matrix(w, x, v)

    def action(self, w, x, v):
        f, D = self.forces(w, x, v)
        return f - (D @ v[..., None])[..., 0]

    def to_policy(self, theta_row: np.ndarray) -> ESPolicy:
        pol = ESPolicy(self.dim, self.template.potential_net.hidden, self.template.damping_net.hidden,
                       icnn_bias=False, seed=0, smoothing=self.smoothing, eps=self.eps, d_min=self.d_min,
                       eta_bounds=self.eta_bounds)
        pol.set_params(np.asarray(theta_row, dtype=np.float64))
        return pol


class TorchNFPopulation:
    """P normalizing-flow policies (:class:`~es_impedance.learn.baselines.NFPolicy`) in torch,
    parameters (P, n) in NFPolicy's flat layout: the RealNVP map phi and its Jacobian J by
    the same hand-derived chain rule as :class:`~es_impedance.learn.baselines.NFFlow`;
    conservative force -k J^T (phi(e) - phi(0)), damping matrix c J^T J (at the position)."""

    def __init__(self, template) -> None:
        from ..baselines.nf import NFPolicy

        if not isinstance(template, NFPolicy):
            raise InvalidInputError(f"template: expected an NFPolicy, got {type(template).__name__}")
        self.template = template
        self.flow = template.flow
        self.dim = template.dim
        self.num_params = template.num_params
        self.k, self.c = float(template.k), float(template.c)

    def prepare(self, theta) -> dict:
        blocks = []
        for blk in self.flow.blocks:
            blocks.append({name: theta[:, b.offset:b.offset + b.size].reshape((theta.shape[0],) + tuple(b.shape))
                           for name, b in blk.items()})
        return {"blocks": blocks}

    def _forward(self, w, x):
        import torch

        P, B, d = x.shape
        y = x
        J = torch.eye(d, dtype=x.dtype).expand(P, B, d, d)
        eye = torch.eye(d, dtype=x.dtype)
        for m_np, blk in zip(self.flow.masks, w["blocks"]):
            m = torch.as_tensor(m_np, dtype=x.dtype)
            z = y * m
            hs = torch.tanh(torch.baddbmm(blk["b1s"][:, None], z, blk["W1s"].transpose(1, 2)))
            s = torch.tanh(torch.baddbmm(blk["b2s"][:, None], hs, blk["W2s"].transpose(1, 2)))
            ht = torch.tanh(torch.baddbmm(blk["b1t"][:, None], z, blk["W1t"].transpose(1, 2)))
            t = torch.baddbmm(blk["b2t"][:, None], ht, blk["W2t"].transpose(1, 2))
            es = torch.exp(s)
            y_new = m * y + (1.0 - m) * (y * es + t)
            ds = (1.0 - s * s)[..., None] * ((blk["W2s"][:, None] * (1.0 - hs * hs)[:, :, None, :]) @ blk["W1s"][:, None])
            dt = (blk["W2t"][:, None] * (1.0 - ht * ht)[:, :, None, :]) @ blk["W1t"][:, None]
            cross = ((1.0 - m)[:, None] * ((y * es)[..., None] * ds + dt)) * m[None, :]
            Jc = cross + (m + (1.0 - m) * es)[..., None] * eye
            J = Jc @ J
            y = y_new
        return y, J

    def _terms(self, w, x):
        import torch

        both = torch.cat([x, torch.zeros_like(x[:, :1])], dim=1)
        y, J = self._forward(w, both)
        return y[:, :-1] - y[:, -1:], J[:, :-1]

    def conservative_force(self, w, x):
        dy, J = self._terms(w, x)
        return -self.k * (J.transpose(-1, -2) @ dy[..., None])[..., 0]

    def damping_matrix(self, w, x, v):
        _, J = self._terms(w, x)
        return self.c * (J.transpose(-1, -2) @ J)

    def forces(self, w, x, v):
        dy, J = self._terms(w, x)
        Jt = J.transpose(-1, -2)
        return -(Jt @ (w.get("k", self.k) * dy)[..., None])[..., 0], w.get("c", self.c) * (Jt @ J)

    def action(self, w, x, v):
        f, D = self.forces(w, x, v)
        return f - (D @ v[..., None])[..., 0]

    def to_policy(self, theta_row: np.ndarray):
        from ..baselines.nf import NFPolicy

        pol = NFPolicy(self.dim, self.flow.n_flows, self.flow.hidden, stiffness=self.k, damping=self.c)
        pol.set_params(np.asarray(theta_row, dtype=np.float64))
        return pol


def _step(x, v, f, D, h, mass, plant_damping=0.0, force_limit=None):
    """One integrator step (module docstring), torch, batched: x, v, f (..., dim), D
    (..., dim, dim), h (...). Without a force limit the damping D + b I is implicit; with one
    the policy's force u = clip(f - D v, +-force_limit) is explicit and only the plant's
    damping b implicit."""
    import torch

    dim = x.shape[-1]
    if force_limit is not None:
        u = torch.clamp(f - (D @ v[..., None])[..., 0], -force_limit, force_limit)
        v_new = (mass * v + h[..., None] * u) / (mass + h[..., None] * plant_damping)
        return x + h[..., None] * v_new, v_new
    eye = torch.eye(dim, dtype=x.dtype)
    A = mass * eye + h[..., None, None] * (D + plant_damping * eye)
    rhs = mass * v + h[..., None] * f
    if dim == 1:
        v_new = rhs / A[..., 0]
    elif dim == 2:
        a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
        det = a * d - b * c
        v_new = torch.stack([(d * rhs[..., 0] - b * rhs[..., 1]) / det, (a * rhs[..., 1] - c * rhs[..., 0]) / det], -1)
    else:
        v_new = torch.linalg.solve(A, rhs[..., None])[..., 0]
    return x + h[..., None] * v_new, v_new


def torch_rollout(model, w, x0, v0, dts, substeps: int, mass: float, plant_damping: float = 0.0,
                   force_limit: float | None = None):
    """Differentiable rollout of a torch population model (:class:`TorchESPopulation`,
    :class:`TorchNFPopulation`) with prepared weights ``w``: the states at the sample times
    from x0, v0 (P, B, dim) with per-interval steps dts (P, B, n - 1) s (0 = padding) and
    the integrator of the module docstring. Returns xs, vs (P, B, n, dim)."""
    import torch

    x, v = x0, v0
    xs, vs = [x], [v]
    for k in range(dts.shape[-1]):
        h = dts[..., k] / substeps
        for _ in range(substeps):
            f, D = model.forces(w, x, v)
            x, v = _step(x, v, f, D, h, mass, plant_damping, force_limit)
        xs.append(x)
        vs.append(v)
    return torch.stack(xs, 2), torch.stack(vs, 2)
