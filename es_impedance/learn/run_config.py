"""What defines a training run: :class:`TrainConfig` (stored in run.json, checked on resume)
and :func:`run_config`, which builds it from :func:`~es_impedance.learn.train`'s arguments.

run.json's ``config`` is :meth:`TrainConfig.to_dict`: the task, the seed, the optimiser's
name (``"optimizer"``) and its settings under that name (``"cem": {...}``), then the task,
policy, start, validation and score settings. A run.json written before a field existed
lacks it; :meth:`TrainConfig.defaults` fills what it lacks with the field's default (the
one home of the defaults is this dataclass).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

from .._validation import integer_at_least
from ..envs.registration import REFERENCE_PHYSICS
from ..exceptions import InvalidInputError
from .optimizers import optimizer_spec, spec_for_settings
from .optimizers.cem import CEMConfig
from .scores import StartScore
from .tasks import make_policy, make_task_config, task_names, task_spec

__all__ = ["MAX_SCORE_BONUS", "TrainConfig", "read_init_policy", "run_config", "settings_for"]

#: the most success_bonus x starts may be: larger scores lose the returns to rounding (1e12 + a
#: return keeps it to about 1e-4) and, near 1e308, overflow to inf
MAX_SCORE_BONUS = 1e12

#: the fields that identify a run: a run.json that lacks one is not filled in
IDENTITY_FIELDS = ("task", "seed")


@dataclass(frozen=True)
class TrainConfig:
    """What defines a run (stored in run.json; a resumed run must match, except the
    optimiser's ``iterations`` which may grow). ``optimizer``: the settings of a registered
    optimiser (:mod:`es_impedance.learn.optimizers`; their type names the optimiser).
    ``physics``: the physics of the training rollouts, a name of the task's
    :class:`~es_impedance.envs.registration.PhysicsVariants` ("reference", the default: the
    scene of ``task_kwargs`` itself; the peg also "fast"). ``task_kwargs`` is always the
    reference scene: validation and the final evaluation run in it
    (:attr:`training_task_kwargs`: the scene the training rollouts run in)."""

    task: str = "block2d"
    seed: int = 0
    optimizer: object = field(default_factory=CEMConfig)
    task_kwargs: dict = field(default_factory=dict)
    policy_kwargs: dict = field(default_factory=dict)
    starts: int = 1
    validation: int = 0
    validation_every: int = 1
    validation_scenes: list = field(default_factory=list)
    init_sha256: str | None = None
    start_score: str = "mean"
    success_bonus: float = 0.0
    physics: str = REFERENCE_PHYSICS

    def __post_init__(self) -> None:
        for name, minimum, what in (("starts", 1, "starts per sample and iteration"),
                                    ("validation", 0, "validation starts of the CEM mean"),
                                    ("validation_every", 1, "iterations between validations")):
            object.__setattr__(self, name, integer_at_least(getattr(self, name), name, minimum, what))
        scenes = self.validation_scenes
        if not isinstance(scenes, (list, tuple)) or not all(isinstance(d, dict) for d in scenes):
            raise InvalidInputError(f"validation_scenes: expected a list of task_kwargs dicts, got {scenes!r}")
        for d in scenes:
            make_task_config(self.task, d)  # every field and value of each scene
        object.__setattr__(self, "validation_scenes", json.loads(json.dumps([dict(d) for d in scenes])))
        if self.task not in task_names():
            raise InvalidInputError(f"task: expected one of {task_names()}, got {self.task!r}")
        object.__setattr__(self, "seed", integer_at_least(self.seed, "seed", 0))
        variants = task_spec(self.task).physics
        names = (REFERENCE_PHYSICS,) if variants is None else variants.names
        if not isinstance(self.physics, str) or self.physics not in names:
            raise InvalidInputError(f"physics: expected one of {names} (the {self.task} task's physics for "
                                    f"training), got {self.physics!r}")
        object.__setattr__(self, "success_bonus", self.score.success_bonus)
        if self.success_bonus * self.starts > MAX_SCORE_BONUS:
            raise InvalidInputError(
                f"success_bonus: {self.success_bonus:g} x {self.starts} starts = {self.success_bonus * self.starts:g} "
                f"exceeds {MAX_SCORE_BONUS:g}: scores that large overflow float64 or lose the returns to rounding "
                f"(the ranking by return is gone); use a bonus of at most {MAX_SCORE_BONUS / self.starts:g}")
        name = spec_for_settings(self.optimizer).name  # the settings of a registered optimiser
        if name in {f.name for f in fields(self)}:
            raise InvalidInputError(f"optimizer: the name {name!r} is a TrainConfig field; it cannot key run.json")
        for name in ("task_kwargs", "policy_kwargs"):
            value = getattr(self, name)
            if not isinstance(value, dict):
                raise InvalidInputError(f"{name}: expected a dict, got {type(value).__name__}")
            try:
                object.__setattr__(self, name, json.loads(json.dumps(value)))
            except (TypeError, ValueError):
                raise InvalidInputError(f"{name}: expected JSON-serialisable values, got {value!r}") from None
        if not self.reference_physics:
            make_task_config(self.task, self.training_task_kwargs)  # the training scene's fields and values

    @property
    def training_task_kwargs(self) -> dict:
        """The task settings of the training rollouts: ``task_kwargs`` in :attr:`physics`."""
        if self.reference_physics:
            return copy.deepcopy(self.task_kwargs)
        return task_spec(self.task).physics.kwargs(self.task_kwargs, self.physics)

    @property
    def reference_physics(self) -> bool:
        """Whether the training rollouts run in the reference physics (the scene of task_kwargs)."""
        return self.physics == REFERENCE_PHYSICS

    @property
    def optimizer_name(self) -> str:
        return spec_for_settings(self.optimizer).name

    @property
    def iterations(self) -> int:
        """Total iterations of the run (the optimiser's settings)."""
        return self.optimizer.iterations

    @property
    def score(self) -> StartScore:
        """How a sample's K episodes make its score (:mod:`~es_impedance.learn.scores`)."""
        return StartScore(self.start_score, self.success_bonus)

    def to_dict(self) -> dict:
        """The JSON form: the optimiser's name under "optimizer", its settings under the name."""
        name = self.optimizer_name
        d = {"task": self.task, "seed": self.seed, "optimizer": name, name: self.optimizer.to_dict()}
        d.update({f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self) if f.name not in d})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """The config of a JSON form (run.json's), written by this or an earlier version."""
        d = {**cls.defaults(), **d}
        name = d.pop("optimizer")
        d["optimizer"] = optimizer_spec(name).settings_from(d.pop(name))
        return cls(**d)

    @classmethod
    def defaults(cls) -> dict:
        """What a run.json written before a field existed is read with: the JSON form of every
        field's default, except the fields that identify a run (:data:`IDENTITY_FIELDS`) and
        the optimiser's settings; the optimiser's name is that of the field's default (CEM:
        the runs before there were others)."""
        d = {}
        for f in fields(cls):
            default = f.default_factory() if f.default is MISSING else f.default
            if f.name == "optimizer":
                d["optimizer"] = spec_for_settings(default).name
            elif f.name not in IDENTITY_FIELDS:
                d[f.name] = json.loads(json.dumps(default))
        return d


def settings_for(task: str, optimizer, cem=None):
    """The optimiser settings of :func:`~es_impedance.learn.train`'s ``optimizer`` (a
    registered name: its default settings for the task; or a settings object) and legacy
    ``cem`` (a CEMConfig: the same as ``optimizer=cem``)."""
    if cem is not None:
        if not isinstance(cem, CEMConfig):
            raise InvalidInputError(f"cem: expected a CEMConfig, got {type(cem).__name__}")
        if optimizer not in (None, "cem"):
            raise InvalidInputError(f"cem: CEM settings given with optimizer={optimizer!r}; give the settings as "
                                    "optimizer=... alone")
        return cem
    if optimizer is None or isinstance(optimizer, str):
        return optimizer_spec("cem" if optimizer is None else optimizer).default_settings(task_spec(task), False)
    spec_for_settings(optimizer)  # the settings of a registered optimiser
    return optimizer


def run_config(task, seed, iterations, optimizer, cem, task_kwargs, policy_kwargs, starts, validation,
               validation_every, validation_scenes, init_from, init_mean, start_score, success_bonus,
               physics=REFERENCE_PHYSICS):
    """(TrainConfig, init policy or None, init file bytes or None) of :func:`train`'s
    arguments, every one checked; writes nothing."""
    if task not in task_names():
        raise InvalidInputError(f"task: expected one of {task_names()}, got {task!r}")
    settings = settings_for(task, optimizer, cem)
    if iterations is not None:
        settings = spec_for_settings(settings).with_iterations(settings, iterations)
    if init_from is not None and init_mean is not None:
        raise InvalidInputError("init_from: give either init_from (a policy file) or init_mean, not both")
    init_policy, init_bytes = (None, None) if init_from is None else read_init_policy(init_from, task, seed,
                                                                                      policy_kwargs)
    config = TrainConfig(task, seed, settings, dict(task_kwargs or {}), dict(policy_kwargs or {}), starts, validation,
                         validation_every, list(validation_scenes or []),
                         None if init_bytes is None else hashlib.sha256(init_bytes).hexdigest(), start_score,
                         success_bonus, physics)
    return config, init_policy, init_bytes


def read_init_policy(path, task: str, seed: int, policy_kwargs: dict | None):
    """(policy, file bytes) of a warm-start policy file; refused unless its architecture is
    the task's (with ``policy_kwargs``)."""
    from ..policy.files import load_policy

    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"init_from: expected a policy file path, got {path!r}")
    pol = load_policy(path)  # PolicyFileError names what is wrong with the file
    want = make_policy(task, seed, policy_kwargs).config()
    if pol.config() != want:
        diff = sorted(k for k in set(want) | set(pol.config()) if want.get(k) != pol.config().get(k))
        raise InvalidInputError(f"init_from: {path} is not a policy of the {task} task's architecture (differs in "
                                f"{diff}: file {[pol.config().get(k) for k in diff]}, task {[want.get(k) for k in diff]})")
    return pol, Path(path).read_bytes()
