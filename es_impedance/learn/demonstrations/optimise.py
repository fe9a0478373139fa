"""The batched optimiser of the demonstration fit: P independent parameter rows (P, n)
minimised at once by a per-row Adam (members do not interact), torch float64.

:func:`optimise_rows` minimises loss_fn(theta) -> (P,) dimensionless losses for ``steps``
Adam steps with a cosine-decayed step size lr_k = lr (0.1 + 0.45 (1 + cos(pi k / steps)))
(to a tenth at the end); gradients are multiplied by a trainable mask (1, n). Each row
keeps the parameters of its lowest finite loss seen and returns them; a row whose loss is
not finite is reset to them, its Adam moments zeroed and its step size halved, and takes no
step that iteration. (phase, step, losses) is appended to ``history`` every ``log_every``
steps and at the end.

torch is imported when a function runs, not when this module is imported.
"""

from __future__ import annotations

import math

__all__ = ["RowAdam", "optimise_rows"]


class RowAdam:
    """Adam over a (P, n) tensor with a step size per row (members do not interact)."""

    def __init__(self, shape, betas=(0.9, 0.999), eps=1e-8) -> None:
        import torch

        self.m = torch.zeros(shape, dtype=torch.float64)
        self.v = torch.zeros(shape, dtype=torch.float64)
        self.t = 0
        self.b1, self.b2, self.eps = betas[0], betas[1], eps

    def step(self, theta, grad, lr_rows):
        import torch

        self.t += 1
        self.m.mul_(self.b1).add_((1 - self.b1) * grad)
        self.v.mul_(self.b2).add_((1 - self.b2) * grad * grad)
        mhat = self.m / (1 - self.b1**self.t)
        vhat = self.v / (1 - self.b2**self.t)
        with torch.no_grad():
            theta -= lr_rows[:, None] * mhat / (torch.sqrt(vhat) + self.eps)


def optimise_rows(theta, mask, loss_fn, steps: int, lr: float, phase: str, history: list, log_every: int = 10):
    """Minimise loss_fn(theta) -> (P,) losses row by row; returns (best theta, best losses)."""
    import torch

    P = theta.shape[0]
    best = theta.detach().clone()
    best_loss = torch.full((P,), math.inf, dtype=torch.float64)
    scale = torch.ones(P, dtype=torch.float64)
    opt = RowAdam(theta.shape)
    mask_t = torch.as_tensor(mask, dtype=torch.float64)
    for k in range(steps + 1):
        th = theta.detach().clone().requires_grad_(True)
        losses = loss_fn(th)
        finite = torch.isfinite(losses).detach()
        with torch.no_grad():
            better = finite & (losses.detach() < best_loss)
            best[better] = th.detach()[better]
            best_loss[better] = losses.detach()[better]
        if k % log_every == 0 or k == steps:
            history.append((phase, k, [float(x) for x in losses.detach()]))
        if k == steps:
            break
        if not finite.all():  # back to the best parameters, a fresh Adam state, half the step
            with torch.no_grad():
                theta[~finite] = best[~finite]
                scale[~finite] *= 0.5
                opt.m[~finite] = 0.0
                opt.v[~finite] = 0.0
        if finite.any():
            total = losses[finite].sum()
            (grad,) = torch.autograd.grad(total, th)
            grad = torch.where(finite[:, None], grad, torch.zeros_like(grad)) * mask_t
            lr_k = lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * k / max(steps, 1))))
            opt.step(theta, grad, lr_k * scale * finite)  # no step for a member just reset
    return best, best_loss
