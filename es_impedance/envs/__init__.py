"""Learning tasks with the gymnasium API: 2-D block insertion and YuMi peg-in-hole (one
:class:`~es_impedance.envs.registration.TaskSpec` each, in ``task_*.py``). Their gymnasium
ids (:data:`ENV_IDS`) are registered by ``import es_impedance``.

Importing this package loads no MuJoCo or Pinocchio: the task classes and configs (named by
the registry) and the rollout names below load their modules on first use. The passive
test environments of the verifier live in :mod:`es_impedance.closedloop.passive`.
"""

from __future__ import annotations

import importlib

from .registration import ENV_IDS, TaskSpec, register_envs, register_task, task_names, task_spec, task_specs

register_envs()

_ROLLOUT = ("RolloutResult", "Population", "prepare_population", "run_episodes", "rollout_starts")
#: public name -> module: the rollout driver, the renderer's camera and every built-in task's
#: environment class and config (from the registry's "module:attribute" paths)
_LAZY = {**{name: f"{__name__}.rollout" for name in _ROLLOUT}, "CameraView": f"{__name__}.render",
         "Task": f"{__name__}.task"}
_LAZY.update({path.partition(":")[2]: path.partition(":")[0] for spec in task_specs(plugins=False)
              for path in (spec.env, spec.config) if isinstance(path, str) and path.startswith(__name__ + ".")})


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = sorted([*_LAZY, "ENV_IDS", "TaskSpec", "register_envs", "register_task", "task_names", "task_spec",
                  "task_specs"])
