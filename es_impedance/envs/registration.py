"""Gymnasium ids of the insertion tasks (registered when ``es_impedance.envs`` is imported).

    import es_impedance.envs  # noqa: F401
    env = gymnasium.make("es_impedance/Block2DInsertion-v0")            # or PegInHole-v0
    env = gymnasium.make("es_impedance.envs:es_impedance/PegInHole-v0", initial_joint_noise=0.05)

Keyword arguments of ``make`` are fields of the task's config. The environments truncate
their own episodes at T steps, so no TimeLimit wrapper is added.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS = {
    "es_impedance/Block2DInsertion-v0": "es_impedance.envs.block2d:Block2DInsertion",
    "es_impedance/PegInHole-v0": "es_impedance.envs.peg:PegInHole",
}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with gymnasium (idempotent)."""
    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)
