"""Environments for the arm's tool. ``passive``: passive contacts, obstacles and payloads
for closed-loop passivity tests (see :mod:`es_impedance.envs.passive`).

Learning tasks (gymnasium API): 2-D block insertion and YuMi peg-in-hole. Their gymnasium
ids (:data:`ENV_IDS`) are registered by ``import es_impedance`` (importing this package
needs no MuJoCo or Pinocchio: the names below load their modules on first use).
"""

from __future__ import annotations

import importlib

from .registration import ENV_IDS, register_envs

_LAZY = {
    **{name: "passive" for name in (
        "PAYLOAD_RATING", "Obstacle", "Payload", "Scene", "ToolEnvironment", "ToolSpring", "Wall",
        "as_environment", "build_scene", "random_environment", "tool_environments", "tool_geometry_center",
    )},
    "Block2DConfig": "block2d",
    "Block2DInsertion": "block2d",
    "PegConfig": "peg",
    "PegInHole": "peg",
    "RolloutResult": "rollout",
    "CameraView": "render",
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


register_envs()
__all__ = sorted([*_LAZY, "ENV_IDS", "register_envs"])
