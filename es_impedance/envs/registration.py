"""Gymnasium ids of the insertion tasks, registered by ``import es_impedance``.

    import gymnasium as gym
    import es_impedance  # noqa: F401  (registers the ids; loads no MuJoCo or Pinocchio)
    env = gym.make("es_impedance/Block2DInsertion-v0")                  # or PegInHole-v0
    env = gym.make("es_impedance/PegInHole-v0", initial_joint_noise=0.05, action_bound=10.0)
    env = gym.make("es_impedance:es_impedance/PegInHole-v0")   # without importing anything first

Keyword arguments of ``make`` are fields of the task's config plus the environment's own
options (``render_mode``, ``observation_dtype``, ``camera``; the peg also ``action_bound``).
The environments truncate their own episodes at T steps, so no TimeLimit wrapper is added.

Why ``import es_impedance`` and not a package entry point: gymnasium 1.x no longer loads
plugins from package metadata (the ``gymnasium.envs`` entry-point group of gym 0.26 and
gymnasium < 1.0 was removed with ``load_plugin_envs`` in 1.0), so nothing an installed
package declares is read by ``gym.make``. What gymnasium 1.x does support is the
``"module:env_id"`` form above, which imports ``module`` first; since the ids register on
``import es_impedance``, ``"es_impedance:es_impedance/..."`` works in a fresh interpreter.
Registration stores strings only: it imports gymnasium (about 40 ms), not the tasks.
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
