"""Learning tasks with the gymnasium API: 2-D block insertion and YuMi peg-in-hole. Their
gymnasium ids (:data:`ENV_IDS`) are registered by ``import es_impedance``.

Importing this package loads no MuJoCo or Pinocchio: the names below load their modules
on first use. The passive test environments of the verifier live in
:mod:`es_impedance.closedloop.passive`.
"""

from __future__ import annotations

import importlib

from .registration import ENV_IDS, register_envs

_LAZY = {
    "Block2DConfig": "block2d",
    "Block2DInsertion": "block2d",
    "PegConfig": "peg",
    "PegInHole": "peg",
    "RolloutResult": "rollout",
    "CameraView": "render",
    "Population": "rollout",
    "prepare_population": "rollout",
    "run_episodes": "rollout",
    "rollout_starts": "rollout",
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
