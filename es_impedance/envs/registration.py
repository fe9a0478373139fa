"""The task registry: one :class:`TaskSpec` per learning task, the single source that the
gymnasium registration, the CLI, training, evaluation, plots and the baselines read.

    import gymnasium as gym
    import es_impedance  # noqa: F401  (registers the ids; loads no MuJoCo or Pinocchio)
    env = gym.make("es_impedance/Block2DInsertion-v0")                  # or PegInHole-v0
    env = gym.make("es_impedance/Block2DInsertionNominal-v0")           # the noise-free start
    env = gym.make("es_impedance/PegInHole-v0", initial_joint_noise=0.05, action_bound=10.0)
    env = gym.make("es_impedance:es_impedance/PegInHole-v0")   # without importing anything first

A task is registered by ONE module that calls :func:`register_task`: the built-in ones are
the modules ``es_impedance/envs/task_*.py`` (found by name, imported by ``import
es_impedance``: they hold strings and small functions, so registration loads no MuJoCo);
others are plugins, modules named in the environment variable ``ES_IMPEDANCE_PLUGINS``
(comma-separated import paths, e.g. ``ES_IMPEDANCE_PLUGINS=mypkg.task_arm``), imported the
first time a registry is read (:func:`load_plugins`; the optimiser registry of
:mod:`es_impedance.learn.optimizers` reads the same variable), or imported by the caller.
Registering a task registers its gymnasium id.

Each task registers two ids (:meth:`TaskSpec.gym_registrations`, the one place they are
derived):

=========================================  ==================================================
id                                         start of ``reset(seed=s)``
=========================================  ==================================================
``gym_id`` (``.../Block2DInsertion-v0``)   the task's start distribution: ``noise_field`` =
                                           ``robust_noise``, the default of ``es-impedance
                                           train`` (block 0.05 m per axis, peg 0.1 rad per
                                           joint); a seed fixes the draw
``nominal_gym_id`` (``...Nominal-v0``)     the nominal start(s), no noise (every seed the same)
=========================================  ==================================================

Both register ``max_episode_steps`` = ``TaskSpec.horizon`` (the config's default T), so
``gym.make`` adds gymnasium's TimeLimit at the step where the environment itself truncates:
the two coincide (one ``truncated=True`` at step T, never two limits). A ``horizon=``
override changes the environment's own truncation but not the registered limit: pass
``max_episode_steps=`` with it when the horizon is longer (gymnasium's TimeLimit would
otherwise cut the episode at the registered T).

Keyword arguments of ``make`` are fields of the task's config plus the environment's own
options (``render_mode``, ``observation_dtype``, ``camera``, ``normalize_actions``; the peg
also ``action_bound``). A keyword overrides the registered start noise (``gym.make(id,
start_noise=0.02)``); so does it a ``config=`` argument's field: give a config to the
nominal id, or its noise as a keyword.

Why ``import es_impedance`` and not a package entry point: gymnasium 1.x no longer loads
plugins from package metadata (the ``gymnasium.envs`` entry-point group of gym 0.26 and
gymnasium < 1.0 was removed with ``load_plugin_envs`` in 1.0), so nothing an installed
package declares is read by ``gym.make``. What gymnasium 1.x does support is the
``"module:env_id"`` form above, which imports ``module`` first; since the ids register on
``import es_impedance``, ``"es_impedance:es_impedance/..."`` works in a fresh interpreter.
Registration stores strings only: it imports gymnasium (about 40 ms), not the tasks.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
from gymnasium.envs.registration import get_env_id, parse_env_id

from ..exceptions import InvalidInputError

__all__ = ["CommandOption", "ENV_IDS", "PLUGINS_VARIABLE", "PhysicsVariants", "REFERENCE_PHYSICS", "SceneVariants",
           "TaskOption", "TaskSpec", "load", "load_plugins", "option_refusal", "register_envs", "register_task", "scene_options", "scene_refusal",
           "task_names", "task_options", "task_spec", "task_spec_for", "task_specs", "unregister_task"]

#: the environment variable naming the plugin modules (comma-separated import paths)
PLUGINS_VARIABLE = "ES_IMPEDANCE_PLUGINS"
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def load(target):
    """``target`` itself, or the object a ``"module:attribute"`` string names (imported)."""
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class CommandOption:
    """One option of ``es-impedance train`` (or ``eval``) that a task or an optimiser declares:
    the argparse settings. Its default is None (not given): the one who declares it fills
    its own default, so that two declarations of the same flag (two optimisers with a sample
    count) share it.

    flag: "--robot". help: the help text, or a callable of the registered specs (a text that
    lists their defaults). type, choices, nargs, metavar: as argparse's. switch: a flag without
    a value (argparse "store_true"; True when given). commands: the subcommands that have it.
    """

    flag: str
    help: str | Callable[[list], str] = ""
    type: Callable | None = None
    choices: tuple | None = None
    nargs: str | None = None
    metavar: str | None = None
    switch: bool = False
    commands: tuple[str, ...] = ("train",)

    def __post_init__(self) -> None:
        if not isinstance(self.flag, str) or not re.match(r"^--[a-z][a-z0-9-]*$", self.flag):
            raise InvalidInputError(f"flag: expected a long option like '--name', got {self.flag!r}")

    @property
    def dest(self) -> str:
        """The argparse attribute of the option ("--start-noise" -> "start_noise")."""
        return self.flag[2:].replace("-", "_")

    def argparse_kwargs(self, specs: list) -> dict:
        """Keyword arguments of ``ArgumentParser.add_argument(self.flag, ...)``."""
        text = self.help(specs) if callable(self.help) else self.help
        if self.switch:
            return {"action": "store_true", "default": None, "help": text}
        kwargs = {"default": None, "help": text}
        for key in ("type", "choices", "nargs", "metavar"):
            value = getattr(self, key)
            if value is not None:
                kwargs[key] = list(value) if key == "choices" else value
        return kwargs


@dataclass(frozen=True)
class TaskOption(CommandOption):
    """A task's own option of ``es-impedance train``: ``apply(task_kwargs, value)`` returns the
    task_kwargs with the option's value in them, or, with ``alias`` (a common option such as
    "--start-noise"), the option is the task's own name of that one. Given for another task,
    it is refused with ``"{flag}: only the {task} task {refusal}"``. ``paper``: the values
    allowed with ``--paper`` (None: any) and ``paper_reason`` why the others are not."""

    apply: Callable[[dict, Any], dict] | None = None
    refusal: str = "has this option"
    paper: tuple | None = None
    paper_reason: str = ""
    alias: str | None = None


@dataclass(frozen=True)
class SceneVariants:
    """Named variants of a task's scene (the peg's holes). ``option`` names the settings:
    ``--{option}`` of train and eval (the scene to train or evaluate in), ``--validation-
    {option}`` of train (the scenes to validate in) and the keyword ``{option}`` of
    :func:`~es_impedance.learn.evaluate.evaluate_run`. ``apply(task_kwargs, name)`` returns the
    task_kwargs of variant ``name`` (every other setting kept; ``"module:function"`` or the
    function). ``refusal``: as for :class:`TaskOption`."""

    option: str
    names: tuple[str, ...]
    apply: str | Callable[[dict, str], dict]
    help: str = ""
    validation_help: str = ""
    refusal: str = "has scene variants"

    def kwargs(self, task_kwargs: dict, name: str) -> dict:
        """task_kwargs of the variant ``name``."""
        return load(self.apply)(task_kwargs, name)


#: the name of a task's own physics (its config's defaults): what every deliverable is validated and reported in
REFERENCE_PHYSICS = "reference"


@dataclass(frozen=True)
class PhysicsVariants:
    """Named physics of a task's scene for TRAINING (the peg: "reference" and "fast"):
    ``--physics NAME`` of ``es-impedance train`` and ``train(..., physics=NAME)``. The
    training rollouts run in the variant; validation and the final evaluation (every figure
    of the deliverable) run in :data:`REFERENCE_PHYSICS`, the task settings as given.
    ``names``: the variants, the first one :data:`REFERENCE_PHYSICS`. ``apply(task_kwargs,
    name)`` returns the task_kwargs of the training scene (``"module:function"`` or the
    function; it refuses task_kwargs that set the variant's own fields)."""

    names: tuple[str, ...]
    apply: str | Callable[[dict, str], dict]
    help: str = ""

    def __post_init__(self) -> None:
        if not self.names or self.names[0] != REFERENCE_PHYSICS or len(set(self.names)) != len(self.names):
            raise InvalidInputError(f"names: expected distinct physics names, the first {REFERENCE_PHYSICS!r}, "
                                    f"got {self.names!r}")

    def kwargs(self, task_kwargs: dict, name: str) -> dict:
        """task_kwargs of the training scene in physics ``name`` (the reference: as given)."""
        if name not in self.names:
            raise InvalidInputError(f"physics: expected one of {self.names}, got {name!r}")
        if name == REFERENCE_PHYSICS:
            return dict(task_kwargs)
        return load(self.apply)(task_kwargs, name)


@dataclass(frozen=True)
class TaskSpec:
    """Everything the library knows about a task besides its environment class.

    Identity: ``name`` (the CLI and API name, lowercase), ``gym_id`` (registered with
    gymnasium), ``env`` and ``config``: the environment class (``env(config, **options)``, a
    :class:`~es_impedance.envs.task.Task`) and its config dataclass, as objects or
    ``"module:attribute"`` strings loaded on first use (the module that DEFINES them).

    Learning: ``policy_kwargs`` (the ESPolicy arguments of the task's policy: dim, sizes),
    ``default_init_std`` (the search's initial std, e.g. the CEM's), the start distribution:
    ``noise_field`` (the config field of its sigma), ``noise_unit`` ("m", "rad") and
    ``noise_per`` ("per axis"), ``count_starts(config)`` (how many nominal starts a config lists; None: 1); robust
    training's defaults (``robust_starts`` K, ``robust_noise`` sigma, ``robust_min_std`` the
    std floor, ``robust_validation`` V, ``robust_validation_every``,
    ``robust_validation_scenes``: names of :attr:`scenes` to validate in, () = the training
    scene).

    Episodes: ``horizon`` (T policy steps of the config's default; registered as gymnasium's
    ``max_episode_steps``; None: no limit registered).

    Command line: ``options`` (:class:`TaskOption`), ``scenes`` (:class:`SceneVariants` or
    None), ``physics`` (:class:`PhysicsVariants` of training, or None: the reference only).
    Evaluation and figures: ``plot_plane(env)`` (what :mod:`es_impedance.learn.plots` draws:
    a dict with "axes", "labels", "extent", "goal", "rects"; None: no figure). Baselines:
    ``ppo_hidden`` (the PPO baseline's hidden sizes; None: no PPO baseline) and
    ``action_bound_option`` (the env option that bounds an unbounded action space, or None).
    """

    name: str
    gym_id: str
    env: str | type
    config: str | type
    policy_kwargs: dict
    default_init_std: float
    noise_field: str = "start_noise"
    noise_unit: str = "m"
    noise_per: str = "per axis"
    count_starts: Callable[[Any], int] | None = None
    robust_starts: int = 5
    robust_noise: float = 0.05
    robust_min_std: float = 0.02
    robust_validation: int = 0
    robust_validation_every: int = 1
    robust_validation_scenes: tuple = ()
    options: tuple[TaskOption, ...] = ()
    scenes: SceneVariants | None = None
    physics: PhysicsVariants | None = None
    plot_plane: str | Callable | None = None
    ppo_hidden: tuple | None = None
    action_bound_option: str | None = None
    horizon: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise InvalidInputError(f"name: expected a lowercase identifier, got {self.name!r}")
        if self.horizon is not None and (isinstance(self.horizon, bool) or not isinstance(self.horizon, int)
                                         or self.horizon < 1):
            raise InvalidInputError(f"horizon: expected an integer >= 1 or None, got {self.horizon!r}")
        if self.scenes is not None and not set(self.robust_validation_scenes) <= set(self.scenes.names):
            raise InvalidInputError(f"robust_validation_scenes: expected names of {self.scenes.names}, "
                                    f"got {self.robust_validation_scenes!r}")

    @property
    def env_class(self) -> type:
        return load(self.env)

    @property
    def config_class(self) -> type:
        return load(self.config)

    def start_noise(self, config) -> float:
        """sigma of a config's start distribution (0.0: exact starts)."""
        return float(getattr(config, self.noise_field, 0.0) or 0.0)

    def nominal_start_count(self, config) -> int:
        """How many nominal starts the config lists."""
        return 1 if self.count_starts is None else int(self.count_starts(config))

    @property
    def noise_description(self) -> str:
        """"m per axis", "rad per joint"."""
        return f"{self.noise_unit} {self.noise_per}".strip()

    @property
    def nominal_gym_id(self) -> str:
        """The id of the noise-free variant: ``gym_id`` with "Nominal" appended to its name
        ("es_impedance/PegInHole-v0" -> "es_impedance/PegInHoleNominal-v0")."""
        namespace, name, version = parse_env_id(self.gym_id)
        return get_env_id(namespace, name + "Nominal", version)

    def gym_registrations(self) -> dict[str, dict]:
        """gymnasium id -> the keyword arguments registered with it (module docstring):
        ``gym_id`` starts from the start distribution of robust training (``noise_field`` =
        ``robust_noise``), ``nominal_gym_id`` from the nominal start(s) (``noise_field`` = 0)."""
        return {self.gym_id: {self.noise_field: float(self.robust_noise)},
                self.nominal_gym_id: {self.noise_field: 0.0}}


_TASKS: dict[str, TaskSpec] = {}
_BUILTIN_LOADED = [False]
_PLUGINS_LOADED = [False]


def register_task(spec: TaskSpec, *, replace: bool = False) -> TaskSpec:
    """Add ``spec`` to the registry and its id to gymnasium's; a second task of the same name
    or gymnasium id is refused unless ``replace``."""
    if not isinstance(spec, TaskSpec):
        raise InvalidInputError(f"spec: expected a TaskSpec, got {type(spec).__name__}")
    ids = spec.gym_registrations()
    clash = [s.name for s in _TASKS.values() if s.name != spec.name and set(s.gym_registrations()) & set(ids)]
    if clash or (spec.name in _TASKS and not replace):
        raise InvalidInputError(f"spec: the task {spec.name!r} (gym id {spec.gym_id!r}) is already registered"
                                f"{' as ' + repr(clash[0]) if clash else ''}")
    if spec.name in _TASKS:
        unregister_task(spec.name)
    _TASKS[spec.name] = spec
    for gym_id, kwargs in ids.items():
        if gym_id in gym.registry:
            del gym.registry[gym_id]
        gym.register(id=gym_id, entry_point=spec.env, kwargs=kwargs, max_episode_steps=spec.horizon)
    return spec


def unregister_task(name: str) -> None:
    """Remove a task (and its gymnasium ids); for tests of plugins."""
    spec = _TASKS.pop(name, None)
    for gym_id in () if spec is None else spec.gym_registrations():
        if gym_id in gym.registry:
            del gym.registry[gym_id]


def register_envs() -> None:
    """Register the built-in tasks (the modules ``task_*.py`` of this package; idempotent)."""
    if _BUILTIN_LOADED[0]:
        return
    _BUILTIN_LOADED[0] = True
    package = __name__.rsplit(".", 1)[0]
    for mod in sorted(pkgutil.iter_modules(importlib.import_module(package).__path__), key=lambda m: m.name):
        if mod.name.startswith("task_"):
            importlib.import_module(f"{package}.{mod.name}")


def load_plugins() -> None:
    """Import the modules named in ``$ES_IMPEDANCE_PLUGINS`` (once per process): their
    :func:`register_task` (and :func:`~es_impedance.learn.optimizers.register_optimizer`)
    calls take effect. A module that cannot be imported is named in the error."""
    if _PLUGINS_LOADED[0]:
        return
    _PLUGINS_LOADED[0] = True
    for name in filter(None, (p.strip() for p in os.environ.get(PLUGINS_VARIABLE, "").split(","))):
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise InvalidInputError(f"{PLUGINS_VARIABLE}: cannot import the plugin {name!r} ({exc})") from exc


def task_specs(plugins: bool = True) -> list[TaskSpec]:
    """The registered tasks, in registration order (built-ins first); ``plugins=False``
    reads the registry without importing the plugins of ``$ES_IMPEDANCE_PLUGINS`` first."""
    register_envs()
    if plugins:
        load_plugins()
    return list(_TASKS.values())


def task_names() -> tuple[str, ...]:
    return tuple(s.name for s in task_specs())


def task_spec(name: str) -> TaskSpec:
    """The :class:`TaskSpec` of task ``name`` (InvalidInputError naming the registered ones)."""
    specs = {s.name: s for s in task_specs()}
    if not isinstance(name, str) or name not in specs:
        raise InvalidInputError(f"task: expected one of {', '.join(map(repr, specs))}, got {name!r}")
    return specs[name]


def task_spec_for(obj) -> TaskSpec:
    """The :class:`TaskSpec` of a task config, or of an environment (by its ``config``)."""
    config = getattr(obj, "config", obj)
    cls = type(config)
    path = f"{cls.__module__}:{cls.__qualname__}"
    for spec in task_specs():
        if spec.config is cls or spec.config == path:
            return spec
    raise InvalidInputError(f"config: a {cls.__name__} is the config of no registered task ({task_names()})")


def task_options() -> list[TaskOption]:
    """Every task's own options, one per flag (the first declaration), in registration order."""
    seen: dict[str, TaskOption] = {}
    for spec in task_specs():
        for option in spec.options:
            seen.setdefault(option.flag, option)
    return list(seen.values())


def scene_options() -> list[str]:
    """The option names of the tasks' scene variants ("hole"), once each."""
    return list(dict.fromkeys(s.scenes.option for s in task_specs() if s.scenes is not None))


def option_refusal(flag: str) -> str:
    """Why a task option is refused for another task: "--robot: only the peg task runs on an arm"."""
    owners = [(s.name, o.refusal) for s in task_specs() for o in s.options if o.flag == flag]
    return f"{flag}: only the {', '.join(n for n, _ in owners)} task {owners[0][1] if owners else 'has it'}"


def scene_refusal(option: str) -> str:
    """Why a scene variant is refused for another task: "hole: only the peg task has a hole"."""
    owners = [s for s in task_specs() if s.scenes is not None and s.scenes.option == option]
    return f"{option}: only the {', '.join(s.name for s in owners)} task {owners[0].scenes.refusal if owners else 'has it'}"


class _EnvIds(Mapping):
    """gymnasium id -> entry point of every registered task, both ids of each
    (:meth:`TaskSpec.gym_registrations`; a live view of the registry)."""

    def _ids(self) -> dict:
        return {gym_id: s.env for s in task_specs() for gym_id in s.gym_registrations()}

    def __getitem__(self, key):
        return self._ids()[key]

    def __iter__(self):
        return iter(self._ids())

    def __len__(self) -> int:
        return len(self._ids())

    def __repr__(self) -> str:
        return repr(self._ids())


#: gymnasium id -> entry point of every registered task (its default and its nominal id)
ENV_IDS: Mapping = _EnvIds()
