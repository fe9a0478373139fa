"""Environments for the arm's tool. ``passive``: passive contacts, obstacles and payloads
for closed-loop passivity tests (see :mod:`es_impedance.envs.passive`)."""

from .passive import (
    PAYLOAD_RATING,
    Obstacle,
    Payload,
    Scene,
    ToolEnvironment,
    ToolSpring,
    Wall,
    as_environment,
    build_scene,
    random_environment,
    tool_environments,
    tool_geometry_center,
)

__all__ = [
    "PAYLOAD_RATING",
    "Obstacle",
    "Payload",
    "Scene",
    "ToolEnvironment",
    "ToolSpring",
    "Wall",
    "as_environment",
    "build_scene",
    "random_environment",
    "tool_environments",
    "tool_geometry_center",
]

# Learning tasks (gymnasium API): 2-D block insertion and YuMi peg-in-hole.
from .block2d import Block2DConfig, Block2DInsertion  # noqa: E402
from .peg import PegConfig, PegInHole  # noqa: E402
from .registration import ENV_IDS, register_envs  # noqa: E402
from .rollout import RolloutResult  # noqa: E402

register_envs()
__all__ += ["Block2DConfig", "Block2DInsertion", "ENV_IDS", "PegConfig", "PegInHole", "RolloutResult", "register_envs"]
