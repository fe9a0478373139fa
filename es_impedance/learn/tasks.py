"""The learning tasks by name: environment factories and the paper's policy sizes.

    "block2d": Block2DInsertion, ESPolicy(2, icnn (16, 16), damping (8, 8))  -> 559 parameters
    "peg":     PegInHole,        ESPolicy(3, icnn (24, 24), damping (12, 12)) -> 1236 parameters

Default initial CEM std per task: block2d 0.25 (the authors' final code; the paper says
0.2: measured over seeds 0-9 with our scene, 0.25 gave 10/10 inserted final policies,
0.2 gave 7/10), peg 0.2 (the paper). Measured on the peg (seeds 0-2): with the paper's
settings 1 of 3 final policies is inserted (CEM's std collapses by iteration ~30 and the
others rest on the hole's rim, where the learned potential restricted to the rim plane has
its minimum); a std floor ``min_std=0.02`` (``--min-std 0.02``) gave 3 of 3 within 60
iterations, and init std 0.3 inserted seed 0 too.

Robust training (``es-impedance train`` without ``--paper``): every sample is scored on
K starts per iteration drawn from the task's start distribution, the config field
``noise_field`` with sigma ``robust_noise`` (block: m per axis, peg: rad per joint).
The defaults (experiments/RESULTS.md): block K = 5, sigma = 0.05 m, CEM std floor 0.02
(the per-iteration starts make the elite selection noisy and the std collapses by
iteration ~35 without it, measured on the block); peg K = 4, sigma = 0.1 rad, floor 0.05
(K = 3 at sigma 0.05 with floor 0.02 met the generalisation target on 2 of 4 seeds, K = 4
at sigma 0.1 with floor 0.02 stalled outside the hole on seed 3 with its std at the floor
by iteration 20; with floor 0.05 all seeds insert from every start we tried). The block's
CEM mean keeps moving under the floor (its success on its own 5 starts swings between 0 and
5 until the last iteration), so block training also scores every iteration's mean on 20
validation starts and delivers the best one (``robust_validation``; ``validated.safetensors``,
:func:`~es_impedance.learn.train`): measured over seeds 0-4 it inserts from 18, 20, 18, 20,
20 of the 20 fresh starts of experiments/RESULTS.md (the final mean 16, 20, 20, 18, 20). The peg
validates every 5th iteration's mean on 20 starts in each of two holes, ours and the paper's
physical one (``robust_validation_holes``): its final means meet the generalisation target
on our scene but only 2 of 5 in the physical hole, while earlier means of the same runs
insert in both (measured on seed 4: the means of iterations 35, 40 and 50 inserted from 16/16
starts at sigma 0.05 in both holes, the final one 8/16 in the physical hole). With 20
validation starts per hole the validated means meet the target in both holes on 5/5 seeds
(10 starts: 4/5); validating every 5th iteration adds 40 episodes per 5 iterations to the
68 of each iteration (about 12 % more episodes; counted, not timed). ``--paper``: K = 1,
sigma = 0, no floor, no validation (the paper's single nominal start).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..exceptions import InvalidInputError
from ..policy.es_policy import ESPolicy

__all__ = ["TASKS", "TaskSpec", "default_init_std", "make_task", "make_task_config", "make_policy", "task_names",
           "task_spec"]


@dataclass(frozen=True)
class TaskSpec:
    name: str
    env_path: str  # "module:Class"
    config_path: str
    policy_kwargs: dict
    default_init_std: float
    noise_field: str = "start_noise"  # the config field of the start noise sigma
    robust_starts: int = 5  # K of robust training (starts per sample and iteration)
    robust_noise: float = 0.05  # sigma of robust training (units of noise_field)
    robust_min_std: float = 0.02  # CEM std floor of robust training (the paper: none)
    robust_validation: int = 0  # validation starts of the CEM means in robust training (0: none)
    robust_validation_every: int = 1  # iterations between validations
    robust_validation_holes: tuple = ()  # peg: the holes to validate in ("sim", "physical"); (): the training scene


TASKS: dict[str, TaskSpec] = {
    "block2d": TaskSpec(
        "block2d", "es_impedance.envs.block2d:Block2DInsertion", "es_impedance.envs.block2d:Block2DConfig",
        {"dim": 2, "icnn_hidden": [16, 16], "damping_hidden": [8, 8]}, 0.25, "start_noise", 5, 0.05,
        robust_validation=20,
    ),
    "peg": TaskSpec(
        "peg", "es_impedance.envs.peg:PegInHole", "es_impedance.envs.peg:PegConfig",
        {"dim": 3, "icnn_hidden": [24, 24], "damping_hidden": [12, 12]}, 0.2, "initial_joint_noise", 4, 0.1, 0.05,
        robust_validation=20, robust_validation_every=5, robust_validation_holes=("sim", "physical"),
    ),
}


def task_names() -> tuple[str, ...]:
    return tuple(TASKS)


def _spec(name) -> TaskSpec:
    if not isinstance(name, str) or name not in TASKS:
        raise InvalidInputError(f"task: expected one of {', '.join(map(repr, TASKS))}, got {name!r}")
    return TASKS[name]


def task_spec(name: str) -> TaskSpec:
    """The :class:`TaskSpec` of task ``name``."""
    return _spec(name)


def default_init_std(name: str) -> float:
    """The task's default initial CEM std (see the module docstring)."""
    return _spec(name).default_init_std


def _load(path: str):
    import importlib

    module, attr = path.split(":")
    return getattr(importlib.import_module(module), attr)


def make_task_config(name: str, task_kwargs: dict | None = None):
    """The config of task ``name`` with fields ``task_kwargs`` (validated; builds no scene)."""
    spec = _spec(name)
    kwargs = dict(task_kwargs or {})
    config_cls = _load(spec.config_path)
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
    return _load(_spec(name).env_path)(make_task_config(name, task_kwargs), **env_options)


def make_policy(name: str, seed: int = 0, policy_kwargs: dict | None = None) -> ESPolicy:
    """A freshly initialised ESPolicy with task ``name``'s architecture (paper sizes unless
    ``policy_kwargs`` overrides ESPolicy arguments)."""
    spec = _spec(name)
    kwargs = dict(spec.policy_kwargs)
    kwargs.update(policy_kwargs or {})
    for k in ("icnn_hidden", "damping_hidden"):
        kwargs[k] = tuple(kwargs[k])
    return ESPolicy(seed=seed, **kwargs)
