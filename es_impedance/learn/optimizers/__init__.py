"""The search over policy parameters: the :class:`Optimizer` protocol that
:func:`~es_impedance.learn.train` calls, and the registry of optimisers.

    es-impedance train block2d --optimizer cem          # the default
    train("runs/b0", "block2d", optimizer=CEMConfig(num_samples=30))

One iteration of :func:`~es_impedance.learn.train` with an optimiser ``opt``::

    thetas, redraws, still_rejected = opt.ask(accept)   # (N, n) candidates; accept screens them
    ... roll out the N candidates and opt.mean on the iteration's starts ...
    used = opt.tell(thetas, scores)                     # update from the (N,) scores (higher = better)
    opt.mean, opt.spread(), opt.iteration               # the point the log, validation and final.safetensors follow

The protocol (every method is called by train and nothing else is):

* ``Optimizer(mean, settings, seed, *, frozen=None)``: start at ``mean`` (n,); ``seed`` an int
  or a numpy Generator (train passes ``default_rng(SeedSequence([seed, 0xCE]))``: all of the
  optimiser's draws come from it); ``frozen`` a bool mask (n,) of entries no candidate may
  change (in-memory runs only: it is not part of the state);
* ``ask(accept=None) -> (thetas (N, n), redraws, still_rejected)``: ``accept`` maps (k, n)
  candidates to a (k,) bool mask; a rejected candidate is redrawn from the same generator
  while the settings' redraw budget lasts; ``tell(thetas, scores) -> indices`` (the
  candidates the update used, best first: the log's ``elite_return``);
* ``mean`` (n,): the current point (rolled out every iteration as "the mean policy",
  validated, saved as ``final.safetensors``); ``iteration``: completed tells; ``spread()``:
  the mean sampling std (the log's ``cem_std_mean`` column);
* ``state() -> (arrays, meta)``: float arrays (n,)-shaped or not, and a JSON-serialisable
  dict (the generator's state included) such that ``from_state(arrays, meta)`` continues
  EXACTLY: a resumed run gives the same bits as an uninterrupted one. Train saves both in the
  run's one state file (atomically replaced, with the run's own arrays);
* ``config``: the settings the optimiser was made with; on resume train sets it to the
  run's own (which may differ from the saved ones only in ``iterations``).

Settings (one dataclass per optimiser): ``iterations`` (of a run), ``reject_initial_action``
(train passes ``accept`` only when True), ``to_dict()`` (JSON, stored in run.json under the
optimiser's name) and ``from_dict(d)``.

Registering: one module calls :func:`register_optimizer` with an :class:`OptimizerSpec`: the
modules of this package are imported on the first read of the registry (CEM is
:mod:`.cem`), plugins are named in ``$ES_IMPEDANCE_PLUGINS``
(:func:`~es_impedance.envs.registration.load_plugins`).
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from dataclasses import dataclass
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from ...envs.registration import CommandOption, load_plugins
from ...exceptions import InvalidInputError

__all__ = ["Optimizer", "OptimizerSpec", "SettingOption", "optimizer_names", "optimizer_spec", "optimizer_specs",
           "optimizers_with", "register_optimizer", "setting_options", "spec_for_settings", "unregister_optimizer"]


@runtime_checkable
class Optimizer(Protocol):
    """What :func:`~es_impedance.learn.train` calls on an optimiser (module docstring)."""

    config: Any
    iteration: int

    @property
    def mean(self) -> np.ndarray: ...

    def ask(self, accept: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, int, int]: ...

    def tell(self, thetas, scores) -> np.ndarray: ...

    def spread(self) -> float: ...

    def state(self) -> tuple[dict[str, np.ndarray], dict]: ...

    @classmethod
    def from_state(cls, arrays: dict, meta: dict) -> "Optimizer": ...


@dataclass(frozen=True)
class SettingOption(CommandOption):
    """A command-line option of ``es-impedance train`` that sets the field ``field`` of an
    optimiser's settings (to ``value(given)``, default the given value itself)."""

    field: str = ""
    value: Callable[[Any], Any] | None = None

    def setting(self, given):
        return given if self.value is None else self.value(given)


@dataclass(frozen=True)
class OptimizerSpec:
    """An optimiser of the registry.

    name: ``--optimizer NAME`` (a lowercase identifier). optimizer: the class (the protocol of
    the module docstring). settings: its settings dataclass. default_settings(task, robust):
    the settings for a task (a :class:`~es_impedance.envs.registration.TaskSpec`) when none are
    given; ``robust`` False is :func:`~es_impedance.learn.train`'s default (the paper's), True
    the command line's robust training. options: the command-line options that set its
    fields. summary: one line for the help.
    """

    name: str
    optimizer: type
    settings: type
    default_settings: Callable[[Any, bool], Any]
    options: tuple[SettingOption, ...] = ()
    summary: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not re.match(r"^[a-z][a-z0-9_]*$", self.name):
            raise InvalidInputError(f"name: expected a lowercase identifier, got {self.name!r}")
        for required in ("ask", "tell", "spread", "state", "from_state"):
            if not callable(getattr(self.optimizer, required, None)):
                raise InvalidInputError(f"optimizer: {self.optimizer!r} lacks the protocol's {required}()")
        for required in ("to_dict", "from_dict"):
            if not callable(getattr(self.settings, required, None)):
                raise InvalidInputError(f"settings: {self.settings!r} lacks {required}()")

    def settings_from(self, d: dict):
        """Settings from their JSON form (run.json)."""
        return self.settings.from_dict(d)

    def with_iterations(self, settings, iterations: int):
        """``settings`` with ``iterations`` replaced."""
        return self.settings.from_dict({**settings.to_dict(), "iterations": iterations})


_OPTIMIZERS: dict[str, OptimizerSpec] = {}
_BUILTIN_LOADED = [False]


def register_optimizer(spec: OptimizerSpec, *, replace: bool = False) -> OptimizerSpec:
    """Add ``spec`` to the registry (a second optimiser of the same name or settings class is
    refused unless ``replace``)."""
    if not isinstance(spec, OptimizerSpec):
        raise InvalidInputError(f"spec: expected an OptimizerSpec, got {type(spec).__name__}")
    clash = [s.name for s in _OPTIMIZERS.values() if s.name != spec.name and s.settings is spec.settings]
    if clash or (spec.name in _OPTIMIZERS and not replace):
        raise InvalidInputError(f"spec: the optimizer {spec.name!r} is already registered"
                                f"{' (its settings class as ' + repr(clash[0]) + ')' if clash else ''}")
    _OPTIMIZERS[spec.name] = spec
    return spec


def unregister_optimizer(name: str) -> None:
    """Remove an optimiser (for tests of plugins)."""
    _OPTIMIZERS.pop(name, None)


def _load_builtin() -> None:
    if _BUILTIN_LOADED[0]:
        return
    _BUILTIN_LOADED[0] = True
    for mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        importlib.import_module(f"{__name__}.{mod.name}")


def optimizer_specs() -> list[OptimizerSpec]:
    """The registered optimisers (built-ins first, then plugins, in registration order)."""
    _load_builtin()
    load_plugins()
    return list(_OPTIMIZERS.values())


def optimizer_names() -> tuple[str, ...]:
    return tuple(s.name for s in optimizer_specs())


def optimizer_spec(name: str) -> OptimizerSpec:
    """The :class:`OptimizerSpec` of ``name`` (InvalidInputError naming the registered ones)."""
    specs = {s.name: s for s in optimizer_specs()}
    if not isinstance(name, str) or name not in specs:
        raise InvalidInputError(f"optimizer: expected one of {', '.join(map(repr, specs))}, got {name!r}")
    return specs[name]


def setting_options() -> list[SettingOption]:
    """Every optimiser's command-line options, one per flag (the first declaration)."""
    seen: dict[str, SettingOption] = {}
    for spec in optimizer_specs():
        for option in spec.options:
            seen.setdefault(option.flag, option)
    return list(seen.values())


def optimizers_with(flag: str) -> list[OptimizerSpec]:
    """The optimisers that declare the option ``flag``."""
    return [s for s in optimizer_specs() if any(o.flag == flag for o in s.options)]


def spec_for_settings(settings) -> OptimizerSpec:
    """The :class:`OptimizerSpec` whose settings class ``settings`` is an instance of."""
    for spec in optimizer_specs():
        if type(settings) is spec.settings:
            return spec
    raise InvalidInputError(f"optimizer: expected the settings of a registered optimizer ({', '.join(optimizer_names())}: "
                            f"{', '.join(s.settings.__name__ for s in optimizer_specs())}), got {type(settings).__name__}")
