"""Save and load ESPolicy objects: one safetensors file, a JSON header, never pickle.

File layout (``.safetensors`` recommended as suffix)::

    tensors    "theta"             float64 (num_params,)  the flat parameter vector
               "centering_offset"  float64 (dim,)         x*, only when the policy is centred
    metadata   "es_impedance"      JSON text:
        {"format": "es_impedance.policy", "format_version": 1, "class": "ESPolicy",
         "library_version": es_impedance.__version__,
         "config": ESPolicy.config(),            # sizes, activation + smoothing, bias, eps, ...
         "num_params": n,
         "parameter_layout": ESPolicy.parameter_table(),
         "centering": {"status": "not_needed" | "centred" | "pending",
                       "offset": [x*...] or null, "value": Psi(x*) or null,
                       "solver": ..., "solver_status": ..., "solve_time": ...},
         "sha256": {"theta": hex, "centering_offset": hex,    # of the little-endian bytes
                    "header": hex}}                            # of the rest of the header

The "header" digest covers every other header field (sorted-key JSON without "sha256"),
so a flipped bit in the config (an activation's smoothing 0.01 -> 4.01 still parses) is
caught like one in the tensors. A file without it (written before it existed, or with the
entry stripped to dodge it) is refused unless ``load_policy(path, allow_legacy=True)``.

Only safetensors (a JSON header and raw little-endian arrays) and :mod:`json` are
parsed; nothing is ever unpickled or executed.

:func:`load_policy` trusts nothing: every field, tensor name, dtype, length, value and
checksum is validated, the architecture is rebuilt from the config and must reproduce
``num_params`` and the parameter layout, and for a centred policy the minimum of the
potential is located again (the math is the source of truth): the located x* must agree
with the stored offset to OFFSET_TOL (1e-5 (1 + |x*|_inf), inf-norm) and Psi(x*) with the
stored value to VALUE_TOL (1e-9 (1 + |Psi(x*)|)). The loaded policy acts on the located
centre. Any problem raises :class:`~es_impedance.exceptions.PolicyFileError` (a
ValueError) naming the file and the problem.

:func:`save_policy` creates missing parent directories and writes atomically (a temporary
file in the target directory, then a rename), so a crash never leaves a half-written
policy under the final name.

Why one module of this length: the file format is the writer and every check of the
reader together, so that a field the writer adds cannot be left unchecked by a reader
elsewhere.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from .activations import activation_from_config, is_registered_instance
from .damping import DampingNetwork
from .._files import array_sha256, temp_beside
from ..exceptions import ESImpedanceError, InvalidInputError, PolicyFileError
from .es_policy import ESPolicy
from .potential import ICNNPotential

__all__ = ["save_policy", "load_policy", "FORMAT_NAME", "FORMAT_VERSION", "METADATA_KEY"]

FORMAT_NAME = "es_impedance.policy"
FORMAT_VERSION = 1
METADATA_KEY = "es_impedance"
OFFSET_TOL = 1e-5
VALUE_TOL = 1e-9

_HEADER_KEYS = {
    "format", "format_version", "class", "library_version", "config", "num_params",
    "parameter_layout", "centering", "sha256",
}
_CONFIG_KEYS = {
    "dim", "icnn_hidden", "damping_hidden", "icnn_bias", "activation", "eps", "d_min",
    "eta_bounds", "recenter",
}
_CENTERING_KEYS = {"status", "offset", "value", "solver", "solver_status", "solve_time"}


# ---------------------------------------------------------------------- save
def save_policy(policy: ESPolicy, path) -> None:
    """Write ``policy`` to ``path`` (str or pathlib.Path) as one safetensors file.

    Parent directories are created. A policy whose centring is pending (parameters
    changed in "manual" mode, not yet re-centred) is saved as pending and loads pending.

    Raises:
        InvalidInputError: ``policy`` is not a plain ESPolicy with built-in networks and
            a built-in activation (the file could not rebuild it faithfully), or ``path``
            is not a path.
        PolicyFileError: the file cannot be written.
    """
    from safetensors.numpy import save_file

    from .. import __version__

    _check_saveable(policy)
    p = _as_path(path)
    c = policy.centering
    theta = np.ascontiguousarray(policy.get_params(), dtype="<f8")
    tensors = {"theta": theta}
    centering = {
        "status": c.status, "offset": None, "value": None, "solver": c.solver,
        "solver_status": c.solver_status,
        "solve_time": None if c.solve_time is None else float(c.solve_time),
    }
    if c.status == "centred":
        offset = np.ascontiguousarray(c.offset, dtype="<f8")
        tensors["centering_offset"] = offset
        centering["offset"] = [float(o) for o in offset]
        centering["value"] = float(c.value)
    header = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "class": "ESPolicy",
        "library_version": __version__,
        "config": policy.config(),
        "num_params": int(policy.num_params),
        "parameter_layout": policy.parameter_table(),
        "centering": centering,
        "sha256": {k: array_sha256(v) for k, v in tensors.items()},
    }
    header["sha256"]["header"] = _header_digest(header)
    try:
        text = json.dumps(header, allow_nan=False, sort_keys=True)
    except ValueError as exc:
        raise PolicyFileError(f"policy file '{p}': cannot encode the header: {exc}") from None
    if p.is_dir():
        raise PolicyFileError(f"policy file '{p}': is a directory")
    tmp = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = temp_beside(p)  # the umask decides the mode (mkstemp: always 0600)
        mode = os.fstat(fd).st_mode & 0o777
        os.close(fd)
        save_file(tensors, tmp, metadata={METADATA_KEY: text})  # (re)creates the file 0600
        os.chmod(tmp, mode)
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise PolicyFileError(f"policy file '{p}': cannot write: {exc}") from exc
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _check_saveable(policy) -> None:
    if type(policy) is not ESPolicy:
        raise InvalidInputError(
            f"policy: expected an ESPolicy, got {type(policy).__name__} (subclasses cannot be "
            "rebuilt from a file)"
        )
    if type(policy.potential_net) is not ICNNPotential or type(policy.damping_net) is not DampingNetwork:
        raise InvalidInputError(
            "policy: only ESPolicy with the built-in ICNNPotential and DampingNetwork can be saved; got "
            f"{type(policy.potential_net).__name__} / {type(policy.damping_net).__name__}"
        )
    act = policy.potential_net.activation
    if not is_registered_instance(act):
        raise InvalidInputError(
            f"policy: activation {getattr(act, 'name', act)!r} is not a genuine registered activation (a user "
            "activation, or a registered one with replaced functions) and cannot be stored in a file"
        )


# ---------------------------------------------------------------------- load
def load_policy(path, *, allow_legacy: bool = False) -> ESPolicy:
    """Read a policy written by :func:`save_policy` (see the module docstring for the
    checks). ``path``: str or pathlib.Path. ``allow_legacy``: also accept a file whose header
    has no checksum (written before header checksums existed); never do this for a file
    you did not write yourself.

    Raises:
        PolicyFileError: missing or unreadable file, not safetensors / truncated, bad or
            missing metadata, unknown format or version, wrong class, missing or extra
            tensors, wrong dtype or length, non-finite values, checksum or size mismatch,
            an invalid config, or a stored centring the located minimum does not confirm.
    """
    from safetensors import safe_open

    p = _as_path(path)
    err = _Errors(p)
    if not p.exists():
        raise err("no such file")
    if not p.is_file():
        raise err("not a regular file")
    try:
        with safe_open(str(p), framework="numpy") as f:
            meta = f.metadata()
            keys = set(f.keys())
            header = _parse_header(meta, err)
            status = header["centering"]["status"]
            expected = {"theta"} | ({"centering_offset"} if status == "centred" else set())
            if keys != expected:
                missing, extra = sorted(expected - keys), sorted(keys - expected)
                raise err(
                    f"tensors do not match a {status!r} policy: missing {missing}, unexpected {extra}"
                )
            raw = {}
            for k in sorted(keys):
                try:
                    raw[k] = f.get_tensor(k)
                except Exception as exc:  # unreadable dtype etc.; safetensors has one error type
                    raise err(f"tensor {k!r} cannot be read: {exc}") from None
    except PolicyFileError:
        raise
    except Exception as exc:
        raise err(f"not a valid safetensors file (truncated or corrupt?): {exc}") from None

    config = _parse_config(header["config"], err)
    n = header["num_params"]
    theta = _vector(raw["theta"], "theta", n, err)
    offset = None
    if "centering_offset" in raw:
        offset = _vector(raw["centering_offset"], "centering_offset", config["dim"], err)
    digests = header["sha256"]
    if not isinstance(digests, dict) or set(digests) - {"header"} != set(raw):
        raise err(f"sha256: expected checksums for {sorted(raw)} (and the header), got {digests!r}")
    if "header" not in digests:
        if not allow_legacy:
            raise err("the header carries no sha256 checksum (a file written before header checksums existed, or "
                      "one whose checksum was stripped): refused, since any header field could have been edited; if "
                      "you trust this file, load it with load_policy(path, allow_legacy=True) and save it again")
    elif digests["header"] != _header_digest(header):
        raise err("the header does not match its sha256 checksum (corrupted file)")
    for k, arr in (("theta", theta), ("centering_offset", offset)):
        if arr is not None and digests[k] != array_sha256(arr):
            raise err(f"tensor {k!r} does not match its sha256 checksum (corrupted file)")
    _check_sizes_fit(config, n, err)
    try:
        policy = ESPolicy(
            config["dim"], config["icnn_hidden"], config["damping_hidden"], config["icnn_bias"], seed=0,
            activation=activation_from_config(config["activation"]), eps=config["eps"],
            d_min=config["d_min"], eta_bounds=tuple(config["eta_bounds"]), recenter="manual",
        )
    except (InvalidInputError, TypeError) as exc:
        raise err(f"invalid config: {exc}") from None
    if n != policy.num_params:
        raise err(f"num_params is {n} but the config describes a policy with {policy.num_params} parameters")
    if header["parameter_layout"] != policy.parameter_table():
        raise err("parameter_layout does not match the layout of the policy rebuilt from the config")
    policy.set_params(theta)
    _restore_centering(policy, header["centering"], offset, err)
    policy.recenter_mode = config["recenter"]
    return policy


def _parse_header(meta, err) -> dict:
    if not meta or METADATA_KEY not in meta:
        raise err(f"no {METADATA_KEY!r} metadata: not a policy file written by es_impedance.save_policy")

    def no_constants(name):
        raise ValueError(f"non-finite number {name} in JSON")

    def finite_float(text):
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"number {text[:40]} overflows float64")
        return value

    def bounded_int(text):
        # json would build any integer (a 400-digit one overflows every later float());
        # nothing in a policy header needs more than 2**53
        if len(text.lstrip("-")) > 16 or abs(int(text)) > 2**53:
            raise ValueError(f"integer {text[:40]}{'...' if len(text) > 40 else ''} is out of range (|n| <= 2**53)")
        return int(text)

    try:
        header = json.loads(meta[METADATA_KEY], parse_constant=no_constants, parse_float=finite_float,
                            parse_int=bounded_int)
    except ValueError as exc:
        raise err(f"metadata {METADATA_KEY!r} is not valid JSON: {exc}") from None
    if not isinstance(header, dict):
        raise err(f"metadata {METADATA_KEY!r}: expected a JSON object, got {type(header).__name__}")
    if header.get("format") != FORMAT_NAME:
        raise err(f"unknown format {header.get('format')!r} (expected {FORMAT_NAME!r})")
    version = header.get("format_version")
    if not _is_int(version) or version != FORMAT_VERSION:
        newer = " (written by a newer es_impedance?)" if _is_int(version) and version > FORMAT_VERSION else ""
        raise err(f"unsupported format_version {version!r}{newer}; this version reads {FORMAT_VERSION}")
    if header.get("class") != "ESPolicy":
        raise err(f"unknown class {header.get('class')!r} (expected 'ESPolicy')")
    missing, extra = sorted(_HEADER_KEYS - set(header)), sorted(set(header) - _HEADER_KEYS)
    if missing or extra:
        raise err(f"header fields: missing {missing}, unexpected {extra}")
    if not isinstance(header["library_version"], str):
        raise err(f"library_version: expected a string, got {header['library_version']!r}")
    if not _is_int(header["num_params"]) or header["num_params"] < 1:
        raise err(f"num_params: expected a positive integer, got {header['num_params']!r}")
    if not isinstance(header["config"], dict):
        raise err(f"config: expected a JSON object, got {header['config']!r}")
    c = header["centering"]
    if not isinstance(c, dict) or set(c) != _CENTERING_KEYS:
        raise err(f"centering: expected an object with keys {sorted(_CENTERING_KEYS)}, got {c!r}")
    if c["status"] not in ("not_needed", "centred", "pending"):
        raise err(f"centering.status: expected 'not_needed', 'centred' or 'pending', got {c['status']!r}")
    for k in ("solver", "solver_status"):
        if c[k] is not None and not isinstance(c[k], str):
            raise err(f"centering.{k}: expected a string or null, got {c[k]!r}")
    if c["solve_time"] is not None and not _is_number(c["solve_time"]):
        raise err(f"centering.solve_time: expected a number or null, got {c['solve_time']!r}")
    return header


def _parse_config(config: dict, err) -> dict:
    missing, extra = sorted(_CONFIG_KEYS - set(config)), sorted(set(config) - _CONFIG_KEYS)
    if missing or extra:
        raise err(f"config fields: missing {missing}, unexpected {extra}")
    if not _is_int(config["dim"]):
        raise err(f"config.dim: expected an integer, got {config['dim']!r}")
    for k in ("icnn_hidden", "damping_hidden"):
        v = config[k]
        if not isinstance(v, list) or not v or not all(_is_int(h) for h in v):
            raise err(f"config.{k}: expected a non-empty list of integers, got {v!r}")
    if not isinstance(config["icnn_bias"], bool):
        raise err(f"config.icnn_bias: expected true or false, got {config['icnn_bias']!r}")
    for k in ("eps", "d_min"):
        if not _is_number(config[k]):
            raise err(f"config.{k}: expected a number, got {config[k]!r}")
    eb = config["eta_bounds"]
    if not isinstance(eb, list) or len(eb) != 2 or not all(_is_number(b) for b in eb):
        raise err(f"config.eta_bounds: expected [lo, hi], got {eb!r}")
    act = config["activation"]
    if not isinstance(act, dict) or set(act) != {"name", "params"} or not isinstance(act["params"], dict):
        raise err(f"config.activation: expected {{'name': ..., 'params': {{...}}}}, got {act!r}")
    if config["recenter"] not in ("auto", "manual"):
        raise err(f"config.recenter: expected 'auto' or 'manual', got {config['recenter']!r}")
    return config


def _restore_centering(policy: ESPolicy, stored: dict, offset, err) -> None:
    status = stored["status"]
    if not policy.needs_centering:
        if status != "not_needed":
            raise err(
                f"centering.status is {status!r} but this potential (no biases, g(0) = g'(0) = 0) "
                "needs no centring; expected 'not_needed'"
            )
        _expect_null(stored, ("offset", "value"), err)
        return
    if status == "not_needed":
        raise err("centering.status is 'not_needed' but this potential has biases or g(0) != 0 and must be centred")
    if status == "pending":
        _expect_null(stored, ("offset", "value"), err)
        return
    listed = stored["offset"]
    if (
        not isinstance(listed, list) or len(listed) != policy.dim
        or not all(_is_number(o) for o in listed) or not np.array_equal(np.asarray(listed, dtype=float), offset)
    ):
        raise err(f"centering.offset {listed!r} does not equal the tensor 'centering_offset' {offset.tolist()}")
    value = stored["value"]
    if not _is_number(value) or not math.isfinite(value):
        raise err(f"centering.value: expected a finite number, got {value!r}")
    try:
        c = policy.recenter()
    except ESImpedanceError as exc:
        raise err(f"the potential's minimum cannot be located again to confirm the stored centring: {exc}") from None
    dx = float(np.max(np.abs(c.offset - offset)))
    tol = OFFSET_TOL * (1.0 + float(np.max(np.abs(c.offset))))
    if dx > tol:
        raise err(
            f"stored centering_offset {offset.tolist()} disagrees with the located minimum "
            f"{c.offset.tolist()} (max difference {dx:.3e} > tolerance {tol:.3e})"
        )
    dv = abs(c.value - value)
    if dv > VALUE_TOL * (1.0 + abs(c.value)):
        raise err(
            f"stored centering.value {value!r} disagrees with Psi at the located minimum {c.value!r} "
            f"(difference {dv:.3e})"
        )


def _check_sizes_fit(config: dict, n: int, err) -> None:
    # Every weight block is part of theta, so each product of adjacent widths is <= n:
    # a hostile config cannot make the rebuild allocate more than the file holds.
    dim = config["dim"]
    for k in ("icnn_hidden", "damping_hidden"):
        widths = [dim] + list(config[k])
        for a, b in zip(widths, widths[1:]):
            if a < 1 or b < 1 or a * b > n:
                raise err(f"config.{k} {config[k]} (dim {dim}) does not fit num_params {n}")


# ---------------------------------------------------------------------- helpers
class _Errors:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self, problem: str) -> PolicyFileError:
        return PolicyFileError(f"policy file '{self.path}': {problem}")


def _as_path(path) -> Path:
    if isinstance(path, (str, os.PathLike)) and not isinstance(path, bytes):
        p = Path(path)
        if str(p) != "":
            return p
    raise InvalidInputError(f"path: expected a str or pathlib.Path, got {path!r}")


def _vector(arr, name: str, size: int, err) -> np.ndarray:
    if arr.dtype != np.float64:
        raise err(f"tensor {name!r}: expected dtype float64, got {arr.dtype}")
    if arr.shape != (size,):
        raise err(f"tensor {name!r}: expected shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise err(f"tensor {name!r}: non-finite value {arr[i]} at index {i}")
    return np.array(arr, dtype=np.float64)


def _expect_null(stored: dict, keys, err) -> None:
    for k in keys:
        if stored[k] is not None:
            raise err(f"centering.{k}: expected null for status {stored['status']!r}, got {stored[k]!r}")


def _header_digest(header: dict) -> str:
    """sha256 of the header without its "sha256" field (sorted-key JSON)."""
    rest = {k: v for k, v in header.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(rest, sort_keys=True, allow_nan=False).encode()).hexdigest()


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
