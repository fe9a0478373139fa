"""The learning tasks by name: environments, configs and policies of the registered tasks.

    make_task("block2d", {"start": "right"})      # a fresh Block2DInsertion
    make_policy("peg", seed=0)                   # ESPolicy(3, icnn (24, 24), damping (12, 12))

Every fact about a task (gymnasium id, classes, policy sizes, start noise, robust training
defaults, command-line options, plot plane, baseline support) is its
:class:`~es_impedance.envs.registration.TaskSpec`, registered by one module
(``es_impedance/envs/task_block2d.py``, ``task_peg.py``, or a plugin); this module reads the
registry. The defaults of robust training and where their numbers come from are in those
modules' docstrings; ``--paper``: K = 1, sigma = 0, no std floor, no validation (the paper's
single nominal start).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields

from ..envs.registration import TaskSpec, task_names, task_spec, task_specs
from ..exceptions import InvalidInputError
from ..policy.es_policy import ESPolicy

__all__ = ["TASKS", "TaskSpec", "default_init_std", "make_task", "make_task_config", "make_policy", "task_names",
           "task_spec"]


class _Tasks(Mapping):
    """name -> :class:`TaskSpec` of every registered task (a live view of the registry)."""

    def __getitem__(self, name: str) -> TaskSpec:
        return task_spec(name)

    def __iter__(self):
        return iter(task_names())

    def __len__(self) -> int:
        return len(task_specs())


#: name -> TaskSpec of every registered task
TASKS: Mapping = _Tasks()


def default_init_std(name: str) -> float:
    """The task's default initial search std (the CEM's init_std)."""
    return task_spec(name).default_init_std


def make_task_config(name: str, task_kwargs: dict | None = None):
    """The config of task ``name`` with fields ``task_kwargs`` (validated; builds no scene)."""
    spec = task_spec(name)
    kwargs = dict(task_kwargs or {})
    config_cls = spec.config_class
    known = {f.name for f in fields(config_cls)}
    unknown = set(kwargs) - known
    if unknown:
        raise InvalidInputError(f"task_kwargs: {sorted(unknown)} are not fields of the {name} task's config ({sorted(known)})")
    return config_cls(**kwargs)


def make_task(name: str, task_kwargs: dict | None = None, **env_options):
    """A fresh environment of task ``name``; ``task_kwargs`` are fields of its config
    (e.g. {"start": "right"} for the block, {"initial_joint_noise": 0.05} for the peg);
    ``env_options`` are the environment's own options (``render_mode``, ``render_size``,
    ``observation_dtype``, ...)."""
    return task_spec(name).env_class(make_task_config(name, task_kwargs), **env_options)


def make_policy(name: str, seed: int = 0, policy_kwargs: dict | None = None) -> ESPolicy:
    """A freshly initialised ESPolicy with task ``name``'s architecture (its spec's sizes
    unless ``policy_kwargs`` overrides ESPolicy arguments)."""
    kwargs = dict(task_spec(name).policy_kwargs)
    kwargs.update(policy_kwargs or {})
    for k in ("icnn_hidden", "damping_hidden"):
        if k in kwargs:
            kwargs[k] = tuple(kwargs[k])
    return ESPolicy(seed=seed, **kwargs)
