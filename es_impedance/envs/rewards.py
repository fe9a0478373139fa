"""The Levine-style shaped reward used by the insertion tasks (Levine et al. 2015, with the
weights of the energy-shaping paper's experiments).

    shape(d) = w d^2 + v log(d^2 + alpha) - v log(alpha)          (>= 0, shape(0) = 0)
    r_t      = -c_pos shape(|e_t|) - c_vel |xdot_t|^2 - c_u |u_t|^2

with w = 1, v = 2, alpha = 1e-5, c_vel = 0.1, c_u = 1e-3; c_pos = 1 on every step but the
last, where the block task multiplies the position term by 10. e in m, xdot in m/s, u in N
(or the 6-D wrench in N, N m for the peg task). The log term makes the reward sharply
peaked at the goal (its slope grows like 2 v / d for d^2 >> alpha), the quadratic term
keeps a gradient far away.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["ShapedReward", "levine_shape"]


def levine_shape(d2, w: float = 1.0, v: float = 2.0, alpha: float = 1e-5) -> np.ndarray:
    """shape = w d^2 + v log(d^2 + alpha) - v log(alpha), from the squared distance d2 (m^2).

    Computed as w d2 + v log1p(d2 / alpha) (exact, no cancellation near d = 0)."""
    d2 = np.asarray(d2, dtype=np.float64)
    return w * d2 + v * np.log1p(d2 / alpha)


@dataclass(frozen=True)
class ShapedReward:
    """Weights of r = -c_pos shape(|e|) - c_vel |xdot|^2 - c_u |u|^2 (see module docstring).

    Attributes:
        w, v, alpha: shape(d) = w d^2 + v log(d^2 + alpha) - v log(alpha); alpha > 0.
        velocity: c_vel (per (m/s)^2). action: c_u (per N^2).
        final_position: c_pos on the last step of an episode (block task: 10).
        rotation: weight of a shape term of the rotation angle (rad) (peg task; 0 = off).
    """

    w: float = 1.0
    v: float = 2.0
    alpha: float = 1e-5
    velocity: float = 0.1
    action: float = 1e-3
    final_position: float = 10.0
    rotation: float = 0.0

    def __post_init__(self) -> None:
        for name in ("w", "v", "velocity", "action", "final_position", "rotation"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
                raise InvalidInputError(f"reward.{name}: expected a finite number >= 0, got {value!r}")
        if not isinstance(self.alpha, (int, float)) or not math.isfinite(self.alpha) or self.alpha <= 0:
            raise InvalidInputError(f"reward.alpha: expected a finite number > 0, got {self.alpha!r}")

    def shape(self, d2) -> np.ndarray:
        return levine_shape(d2, self.w, self.v, self.alpha)

    def step_reward(self, err2, vel2, act2, final, rot2=None) -> np.ndarray:
        """r from squared norms: err2 = |e|^2, vel2 = |xdot|^2, act2 = |u|^2 (arrays
        broadcasting), final (bool or bool array) marks last steps, rot2 = theta^2."""
        pos_w = np.where(final, self.final_position, 1.0)
        r = -pos_w * self.shape(err2) - self.velocity * np.asarray(vel2) - self.action * np.asarray(act2)
        if rot2 is not None and self.rotation:
            r = r - self.rotation * self.shape(rot2)
        return r

    def to_dict(self) -> dict:
        return asdict(self)
