"""The canonical artefact a certificate is about, and whether an object IS that artefact.

A policy certificate is about an artefact, not a Python object:

    artefact = (architecture, parameter vector, activation by registered name + params)

For an :class:`es_impedance.ESPolicy` (or anything claiming to be one) the artefact is read
from the object's configuration and flat parameter vector, and :func:`rebuild` makes the
*canonical* policy from it: ``ESPolicy(**architecture)`` with a freshly built registered
activation, then ``set_params(theta)`` (re-centred when the potential needs it). The
canonical policy is what ``load_policy`` gives for a file holding that artefact, so proofs
from structure are proofs about it.

:func:`compare_to_canonical` decides whether the object given to ``certify`` behaves as the
canonical policy. It checks, structurally,

* the exact classes (``ESPolicy``, ``ICNNPotential``, ``DampingNetwork``: no subclass),
* no instance attribute shadowing a method or property of those classes (``pi.action =
  lambda ...``), and the classes' functions are their own definitions (a function
  monkeypatched onto the class has another module or qualified name),
* an activation carrying a registered name is the genuine registered one
  (:func:`es_impedance.policy.activations.is_registered_instance`: the factory's own code with
  the same parameters, never dataclass equality); a user activation under its own name is no
  difference, but it proves nothing (the fact ``activation_builtin`` fails), and neither does
  a registered plugin's (only a built-in's declarations are trusted),
* the compiled kernel's index and float tables equal the canonical's, and the compiled
  action it runs is the one specialised for its activation,

and, behaviourally, that potential, gradient, Hessian, damping and action agree with the
canonical policy (relative 1e-12) at ``states`` sampled over the stated domain. Any
difference makes the certificate about the object (black box: search evidence only).

What it cannot see: a violation hidden from every sampled state *and* from the structure
(e.g. the library's own source edited on disk, or attributes forged to look genuine from
inside the same process). Certify a file in a fresh process (``python -m verify FILE``) to
certify exactly what ``load_policy`` gives.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import es_impedance as es
from es_impedance.policy.kernel import action_population, action_single, build_tables
from es_impedance._files import array_sha256
from es_impedance.policy.activations import (activation_from_config, builtin_names, is_registered_instance,
                                             registered_names)

__all__ = ["PolicyArtefact", "Comparison", "artefact_of", "rebuild", "compare_to_canonical", "canonical_json",
           "json_sha256", "TrustedView", "AGREEMENT_STATES", "AGREEMENT_RTOL"]

#: states at which an object claiming to be an ESPolicy is compared with its canonical rebuild
AGREEMENT_STATES = 2048
#: relative tolerance of that comparison (same code, same inputs: differences are rounding only)
AGREEMENT_RTOL = 1e-12

_CLASSES = (es.ESPolicy, es.ICNNPotential, es.DampingNetwork)


def canonical_json(obj: Any) -> str:
    """Canonical JSON text (sorted keys, no whitespace, finite numbers only)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def json_sha256(obj: Any) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``obj`` (UTF-8)."""
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class PolicyArtefact:
    """Architecture + parameters of an ES policy: what a certificate is about.

    Attributes:
        architecture: ``ESPolicy.config()`` as plain JSON (dim, widths, bias, activation
            {name, params}, eps, d_min, eta_bounds, recenter).
        params: the flat parameter vector (float64, read-only copy).
        activation_registered: the activation is a genuine instance of its registered factory
            (built-in or plugin): the canonical rebuild makes it afresh from the registry.
    """

    architecture: dict
    params: np.ndarray = field(repr=False)
    activation_registered: bool

    @property
    def activation_builtin(self) -> bool:
        """The activation is a genuine built-in: its declarations are trusted for proofs."""
        return self.activation_registered and self.architecture.get("activation", {}).get("name") in builtin_names()

    @property
    def architecture_sha256(self) -> str:
        return json_sha256(self.architecture)

    @property
    def params_sha256(self) -> str:
        return array_sha256(self.params)

    def to_dict(self) -> dict:
        act = self.architecture.get("activation", {})
        return {
            "architecture": self.architecture,
            "architecture_sha256": self.architecture_sha256,
            "params_sha256": self.params_sha256,
            "num_params": int(self.params.size),
            "activation": {"name": act.get("name"), "params": act.get("params"),
                           "registered": bool(self.activation_registered)},
        }


def artefact_of(policy: Any) -> PolicyArtefact | None:
    """The artefact of an ESPolicy (or subclass); None for any other object or when its
    configuration or parameters cannot be read. Read through ESPolicy's own methods,
    never through (possibly patched) attributes of the instance."""
    if not isinstance(policy, es.ESPolicy):
        return None
    try:
        config = es.ESPolicy.config(policy)
        theta = np.array(es.ESPolicy.get_params(policy), dtype=np.float64)
        arch = json.loads(canonical_json(_plain_config(config)))
    except Exception:  # noqa: BLE001 - an object whose config cannot be read has no artefact
        return None
    if theta.ndim != 1:
        return None
    theta.setflags(write=False)
    act = getattr(getattr(policy, "potential_net", None), "activation", None)
    return PolicyArtefact(arch, theta, is_registered_instance(act))


def _plain_config(config: dict) -> dict:
    out = {}
    for k, v in config.items():
        if isinstance(v, dict):
            out[k] = _plain_config(v)
        elif isinstance(v, (list, tuple)):
            out[k] = [float(x) if isinstance(x, (float, np.floating)) else x for x in v]
        elif isinstance(v, np.generic):
            out[k] = v.item()
        else:
            out[k] = v
    return out


def rebuild(artefact: PolicyArtefact, activation: Any = None) -> es.ESPolicy:
    """The canonical ESPolicy of ``artefact``: built from the architecture with a fresh
    registered activation (``activation`` is used only for an unregistered one, whose
    declarations then stay unproved), parameters set, re-centred when needed.

    Raises InvalidInputError (or NotCenteredError) when the artefact cannot be built."""
    a = artefact.architecture
    if artefact.activation_registered:
        act = activation_from_config(a["activation"])
    elif activation is not None:
        act = activation
    else:
        raise es.InvalidInputError("artefact: its activation is not registered and none was given")
    pol = es.ESPolicy(
        int(a["dim"]), tuple(a["icnn_hidden"]), tuple(a["damping_hidden"]), bool(a["icnn_bias"]), seed=0,
        activation=act, eps=float(a["eps"]), d_min=float(a["d_min"]), eta_bounds=tuple(a["eta_bounds"]),
        recenter="manual", check_activation=False,
    )
    if pol.num_params != artefact.params.size:
        raise es.InvalidInputError(
            f"artefact: the architecture has {pol.num_params} parameters, the vector {artefact.params.size}")
    pol.set_params(artefact.params)
    if pol.needs_centering:
        pol.recenter()
    pol.recenter_mode = a["recenter"]
    return pol


@dataclass
class Comparison:
    """Outcome of :func:`compare_to_canonical`: ``canonical`` is True when no structural
    or behavioural difference was found; ``differences`` says what differed."""

    canonical: bool
    differences: list[str]
    states: int
    max_relative_difference: float

    def to_dict(self) -> dict:
        return {"canonical": self.canonical, "differences": list(self.differences), "agreement_states": self.states,
                "max_relative_difference": self.max_relative_difference}


def _class_integrity() -> list[str]:
    """Functions of the library classes that are not their own definitions (patched)."""
    out = []
    for cls in _CLASSES:
        for name, attr in vars(cls).items():
            fn = attr.fget if isinstance(attr, property) else getattr(attr, "__func__", attr)
            if not callable(fn) or name.startswith("__"):
                continue
            mod = getattr(fn, "__module__", None)
            qual = getattr(fn, "__qualname__", "")
            if mod != cls.__module__ or not qual.startswith(cls.__qualname__ + "."):
                out.append(f"{cls.__name__}.{name} is not the library's definition (module {mod}, {qual})")
    return out


def _instance_overrides(obj: Any, cls: type, label: str) -> list[str]:
    out = []
    try:
        d = vars(obj)
    except TypeError:
        return out
    for name in d:
        attr = getattr(cls, name, None)
        if attr is not None and (callable(attr) or isinstance(attr, property)):
            out.append(f"{label}.{name} is set on the instance (it overrides {cls.__name__}.{name})")
    return out


def _structural_differences(obj: es.ESPolicy, canonical: es.ESPolicy) -> list[str]:
    diffs: list[str] = []
    net, dn = getattr(obj, "potential_net", None), getattr(obj, "damping_net", None)
    for o, cls, label in ((obj, es.ESPolicy, "policy"), (net, es.ICNNPotential, "potential_net"),
                          (dn, es.DampingNetwork, "damping_net")):
        if type(o) is not cls:
            diffs.append(f"{label} is a {type(o).__name__}, not the library's {cls.__name__}")
        else:
            diffs += _instance_overrides(o, cls, label)
    diffs += _class_integrity()
    act = getattr(net, "activation", None)
    name = getattr(act, "name", None)
    if name in registered_names() and not is_registered_instance(act):
        # a registered name on functions that are not the factory's: a look-alike. (A user
        # activation under its own name is no difference: the fact activation_builtin then
        # withholds every proof that rests on the activation's declarations.)
        kind = "a built-in's" if name in builtin_names() else "a registered"
        diffs.append(f"activation {name!r} carries {kind} name but its functions (or declarations) are not "
                     "the registered factory's: a look-alike")
    try:
        _, ints, floats = es.ESPolicy.kernel_tables.fget(obj)
        c_ints, c_floats = build_tables(canonical)
        if not (np.array_equal(ints, c_ints) and np.array_equal(floats, c_floats)):
            diffs.append("the compiled kernel's tables differ from the canonical policy's")
    except Exception as exc:  # noqa: BLE001
        diffs.append(f"the compiled kernel's tables cannot be compared ({type(exc).__name__})")
    if getattr(canonical.potential_net.activation, "kernel", None) is not None:
        try:  # the compiled action the object runs is the one specialised for its activation
            same = all(es.ESPolicy.compiled(obj, root) is es.ESPolicy.compiled(canonical, root)
                       for root in (action_single, action_population))
        except Exception:  # noqa: BLE001
            same = False
        if not same:
            diffs.append("the compiled action is not the one specialised for the policy's activation")
    return diffs


def _sample_states(dim: int, n: int, workspace: float, max_speed: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((n, dim))
    e /= np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-300)
    r = np.concatenate([workspace * rng.uniform(0, 1, n // 2) ** (1.0 / dim),
                        workspace * 10.0 ** rng.uniform(-6, 0, n - n // 2)])
    f = rng.standard_normal((n, dim))
    f /= np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-300)
    s = max_speed * 10.0 ** rng.uniform(-6, 0, n)
    x, v = e * r[:, None], f * s[:, None]
    x[0] = 0.0
    v[0] = 0.0
    return x, v


def compare_to_canonical(obj: Any, canonical: es.ESPolicy, *, workspace: float = 1.5, max_speed: float = 1e4,
                         states: int = AGREEMENT_STATES, seed: int = 0) -> Comparison:
    """Structural and behavioural comparison of ``obj`` with its canonical rebuild (see the
    module docstring; ``states`` 0: structure only). Never raises: an object method that
    raises where the canonical one returns is a difference."""
    diffs = _structural_differences(obj, canonical) if isinstance(obj, es.ESPolicy) else [
        f"{type(obj).__name__} is not an ESPolicy"]
    dim = canonical.dim
    if states <= 0:
        return Comparison(not diffs, diffs, 0, 0.0)
    x, v = _sample_states(dim, max(int(states), 2), workspace, max_speed, seed)
    worst = 0.0
    for method, args in (("potential", (x,)), ("potential_grad", (x,)), ("potential_hessian", (x[:256],)),
                         ("damping", (v,)), ("action", (x, v)), ("action", (x[1], v[1]))):
        try:
            ref = np.asarray(getattr(canonical, method)(*args), dtype=np.float64)
        except Exception:  # noqa: BLE001 - the canonical overflows here: nothing to compare
            continue
        try:
            got = np.asarray(getattr(obj, method)(*args), dtype=np.float64)
        except Exception as exc:  # noqa: BLE001
            diffs.append(f"{method} raised {type(exc).__name__} where the canonical policy returns a value")
            continue
        if got.shape != ref.shape:
            diffs.append(f"{method} returned shape {got.shape}, the canonical policy {ref.shape}")
            continue
        with np.errstate(all="ignore"):
            den = np.abs(ref) + np.abs(got) + 1e-300
            rel = np.where(got == ref, 0.0, np.abs(got - ref) / den)
        rel = np.where(np.isnan(rel), np.inf, rel)
        m = float(np.max(rel)) if rel.size else 0.0
        worst = max(worst, m)
        if m > AGREEMENT_RTOL:
            i = int(np.argmax(rel.reshape(rel.shape[0], -1).max(axis=1))) if rel.ndim > 1 else 0
            where = f" at x = {np.round(x[i], 6).tolist()}" if method != "damping" else \
                f" at v = {np.round(v[i], 6).tolist()}"
            diffs.append(f"{method} differs from the canonical policy by {m:.2e} (relative){where}")
    return Comparison(not diffs, diffs, int(x.shape[0]), worst if math.isfinite(worst) else float("inf"))


class TrustedView:
    """What the searches evaluate: the object's own protocol methods, and a ``centering``
    that comes from the canonical artefact (None for a black box). Nothing the object
    declares about itself (its own ``centering`` or any other attribute) reaches the
    tolerances."""

    def __init__(self, obj: Any, canonical: es.ESPolicy | None, identical: bool = False):
        self._obj = obj
        #: True when the object has a canonical artefact (its rounding scale is then known)
        self.canonical = canonical is not None
        #: the canonical policy when the object was found identical to it (its certified
        #: bounds then hold for the object); None otherwise
        self.identical_canonical = canonical if (identical and canonical is not None) else None
        self.centering = canonical.centering if canonical is not None and canonical.needs_centering else None
        for name in ("dim", "potential", "potential_grad", "potential_hessian", "damping", "action"):
            try:
                setattr(self, name, getattr(obj, name))
            except Exception:  # noqa: BLE001 - a missing attribute is reported by the checks' probe
                pass
        if not callable(getattr(self, "potential_hessian", None)):
            self.__dict__.pop("potential_hessian", None)

    def __repr__(self) -> str:
        return f"TrustedView({self._obj!r})"


def trusted_centering(policy: Any) -> tuple[float, float]:
    """(|x*|, |Psi(x*)|) that the tolerances may use for ``policy``: from the canonical
    rebuild of its artefact (a :class:`TrustedView` carries it), never from the object's
    own ``centering``; (0, 0) for a black box or when the rebuild fails."""
    if isinstance(policy, TrustedView):
        c = policy.centering
    else:
        art = artefact_of(policy)
        if art is None:
            return 0.0, 0.0
        try:
            can = rebuild(art, activation=policy.potential_net.activation)
        except Exception:  # noqa: BLE001 - no canonical policy: no allowance
            return 0.0, 0.0
        c = can.centering if can.needs_centering else None
    if c is None:
        return 0.0, 0.0
    off = float(np.linalg.norm(np.asarray(c.offset, dtype=np.float64)))
    val = abs(float(c.value))
    if not (math.isfinite(off) and math.isfinite(val)):
        return 0.0, 0.0
    return off, val
