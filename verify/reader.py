"""The one reader of certificate files: schema-validated, bound by content, re-derived.

    cert = verify.read_certificate("cert.json", policy_path="policy.safetensors",
                                   spec=spec, budget="default")     # or raises CertificateError

A certificate file is an unsigned JSON cache of a verifier run, not an authority: anyone
can edit it. The reader therefore trusts nothing in it that it can check, and says in one
line (:class:`CertificateError`) why a file is not used:

1. **Readable**: at most ``MAX_BYTES``, UTF-8, JSON, nested at most ``MAX_DEPTH`` deep, an
   object.
2. **Schema**: ``version`` is this library's :data:`CERTIFICATE_VERSION`; every field of the
   certificate, of each check and of the controller section has its type (booleans are
   booleans, counts integers, digests 64 hex digits); unknown top-level fields are refused.
3. **Complete and passed**: every registered policy condition is present and passed, no
   unknown check; ``ok`` and ``proved`` agree with the checks; with a spec, the controller
   section is present, every registered controller condition is present and passed, and
   its ``ok`` is true.
4. **Budget**: every evaluation count of the recorded budget is at least the asked
   budget's (a quick certificate does not stand in for a thorough one).
5. **Bindings** (verify.binding): the policy file's SHA-256, its canonical architecture and
   parameter digests, the ControllerSpec's canonical JSON and the robot model's content
   all equal what was certified.
6. **Re-derived structure**: the structural facts are derived again from the policy file
   itself (milliseconds) and must equal the recorded ones; every check that claims evidence
   "proof" must be supported by the re-derived facts. A hand-written ``"ok": true`` thus
   gains nothing: a proof claim is re-proved from the file, and a searched or simulated
   claim is only as good as the verifier run that wrote it.

What no reader can re-derive cheaply is the outcome of the searches and simulations (the
ledgers, the sample-rate scan): a file edited by someone who also fixes every digest can
claim them. Keep certificates where only you write, or certify afresh.
"""

from __future__ import annotations

import json
import math
import os
import re
from typing import Any

from .budget import Budget, resolve_budget
from .certificate import CERTIFICATE_VERSION, Certificate, proof_needs
from .registry import checks as registered_checks

__all__ = ["CertificateError", "read_certificate", "validate_certificate_dict", "MAX_BYTES", "MAX_DEPTH"]

MAX_BYTES = 16 * 1024 * 1024
MAX_DEPTH = 64
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_TOP_FIELDS = {"version", "ok", "proved", "status", "checks", "structural", "policy", "policy_sha256", "artefact",
               "library_version", "seed", "budget", "settings", "domain", "worst_counterexample", "controller",
               "seconds"}
_CHECK_FIELDS = {"name": str, "passed": bool, "margin": "number", "tolerance": "number", "margin_meaning": str,
                 "counterexample": (dict, type(None)), "evaluations": int, "seconds": "number", "message": str,
                 "details": dict, "examples": int, "evidence": str, "kind": str}
_CONTROLLER_FIELDS = {"ok": bool, "proved": bool, "robot": str, "rate_hz": "number", "seed": int, "checks": dict,
                      "bounds": (dict, type(None)), "facts": dict, "controller": dict, "spec": (dict, type(None)),
                      "binding": dict, "seconds": "number"}


class CertificateError(ValueError):
    """A certificate file that is not used: the message is one line saying why."""


def _fail(msg: str) -> None:
    raise CertificateError(msg)


def _depth(obj: Any, limit: int) -> int:
    stack = [(obj, 1)]
    deepest = 0
    while stack:
        o, d = stack.pop()
        deepest = max(deepest, d)
        if d > limit:
            return d
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return deepest


def _is(value: Any, kind: Any) -> bool:
    if kind == "number":
        if isinstance(value, bool):
            return False
        if isinstance(value, (int, float)):
            return not (isinstance(value, float) and math.isnan(value))
        return value in ("inf", "-inf")
    if kind is int or kind == (int,):
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is bool:
        return isinstance(value, bool)
    return isinstance(value, kind)


def _typed(obj: dict, spec: dict, where: str) -> None:
    missing = sorted(set(spec) - set(obj))
    if missing:
        _fail(f"{where}: missing field(s) {', '.join(missing)}")
    for key, kind in spec.items():
        if not _is(obj[key], kind):
            _fail(f"{where}.{key}: expected {kind if isinstance(kind, str) else getattr(kind, '__name__', kind)}, "
                  f"got {type(obj[key]).__name__} {str(obj[key])[:40]!r}")


def _digest(value: Any, where: str, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not isinstance(value, str) or not _HEX64.match(value):
        _fail(f"{where}: expected a SHA-256 digest (64 hex digits), got {str(value)[:40]!r}")


def validate_certificate_dict(data: Any) -> None:
    """Schema validation of a certificate dict (steps 2 of the module docstring); raises
    :class:`CertificateError` naming the first field that is wrong."""
    if not isinstance(data, dict):
        _fail(f"expected a JSON object, got {type(data).__name__}")
    if "version" not in data:
        _fail("no 'version' field (not a certificate of this library)")
    if not _is(data["version"], int) or data["version"] != CERTIFICATE_VERSION:
        _fail(f"version {data['version']!r} is not this library's certificate version {CERTIFICATE_VERSION}")
    unknown = sorted(set(data) - _TOP_FIELDS)
    if unknown:
        _fail(f"unknown field(s) {', '.join(unknown)}")
    _typed(data, {"ok": bool, "proved": bool, "status": str, "checks": dict, "structural": (dict, type(None)),
                  "policy": dict, "artefact": dict, "library_version": str, "seed": int, "budget": dict,
                  "settings": dict, "domain": dict, "controller": (dict, type(None)), "seconds": "number"},
           "certificate")
    if data["seed"] < 0:
        _fail(f"seed: expected an integer >= 0, got {data['seed']}")
    _digest(data.get("policy_sha256"), "policy_sha256", optional=True)
    for name, c in data["checks"].items():
        if not isinstance(c, dict):
            _fail(f"checks.{name}: expected an object, got {type(c).__name__}")
        _typed(c, _CHECK_FIELDS, f"checks.{name}")
        if c["name"] != name:
            _fail(f"checks.{name}: its name field says {c['name']!r}")
        if c["evidence"] not in ("proof", "search") or c["kind"] not in ("condition", "diagnostic"):
            _fail(f"checks.{name}: evidence {c['evidence']!r} / kind {c['kind']!r} not recognised")
    art = data["artefact"]
    if art.get("subject") not in ("canonical", "object"):
        _fail(f"artefact.subject: expected 'canonical' or 'object', got {art.get('subject')!r}")
    if art["subject"] == "canonical":
        _typed(art, {"architecture": dict, "num_params": int, "activation": dict, "object": dict}, "artefact")
        _digest(art.get("architecture_sha256"), "artefact.architecture_sha256")
        _digest(art.get("params_sha256"), "artefact.params_sha256")
    _digest(art.get("policy_file_sha256"), "artefact.policy_file_sha256", optional=True)
    b = data["budget"]
    for k, v in b.items():
        if k != "name" and not _is(v, "number"):
            _fail(f"budget.{k}: expected a number, got {v!r}")
    ctrl = data["controller"]
    if ctrl is not None:
        _typed(ctrl, _CONTROLLER_FIELDS, "controller")
        for name, c in ctrl["checks"].items():
            if not isinstance(c, dict):
                _fail(f"controller.checks.{name}: expected an object, got {type(c).__name__}")
            _typed(c, _CHECK_FIELDS, f"controller.checks.{name}")
        _digest(ctrl["binding"].get("spec_sha256"), "controller.binding.spec_sha256", optional=True)
        robot = ctrl["binding"].get("robot")
        if not isinstance(robot, dict):
            _fail("controller.binding.robot: expected the robot model's content digests")
        _digest(robot.get("sha256"), "controller.binding.robot.sha256")


def _read(source: Any) -> Any:
    if isinstance(source, dict):
        return source
    if isinstance(source, (str, os.PathLike)) and not (isinstance(source, str) and source.lstrip()[:1] in ("{", "[")):
        path = os.fspath(source)
        try:
            size = os.path.getsize(path)
            if size > MAX_BYTES:
                _fail(f"{path}: {size} bytes, more than a certificate ({MAX_BYTES})")
            with open(path, "rb") as fh:
                raw = fh.read(MAX_BYTES + 1)
        except OSError as exc:
            _fail(f"cannot read {path[:200]!r} ({exc.strerror or type(exc).__name__})")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            _fail(f"{path}: not UTF-8 text (byte {exc.start})")
    elif isinstance(source, str):
        text = source
    else:
        _fail(f"expected a path, JSON text or dict, got {type(source).__name__}")
    try:
        data = json.loads(text)
    except RecursionError:
        _fail(f"JSON nested deeper than {MAX_DEPTH} levels")
    except ValueError as exc:
        _fail(f"not JSON ({exc})")
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        _fail(f"JSON nested deeper than {MAX_DEPTH} levels")
    return data


def _require_passed(cert: Certificate, data: dict, want_controller: bool) -> None:
    names = {c.name: c for c in registered_checks("policy")}
    unknown = sorted(set(cert.checks) - set(names))
    if unknown:
        _fail(f"unknown check(s) {', '.join(unknown)}")
    for name, spec in names.items():
        if spec.kind != "condition":
            continue
        if name not in cert.checks:
            _fail(f"the policy condition {name!r} was not checked")
        c = cert.checks[name]
        if c.kind != "condition":
            _fail(f"checks.{name}: recorded as a {c.kind}, but it is a condition")
        if not c.passed or c.margin < 0:
            _fail(f"the policy condition {name!r} FAILED")
    if cert.controller is None:
        if want_controller:
            _fail("it has no controller section for a spec")
    else:
        cnames = {c.name: c for c in registered_checks("controller")}
        unknown = sorted(set(cert.controller.checks) - set(cnames))
        if unknown:
            _fail(f"unknown controller check(s) {', '.join(unknown)}")
        for name, spec in cnames.items():
            if spec.kind != "condition":
                continue
            if name not in cert.controller.checks:
                _fail(f"the controller condition {name!r} was not checked")
            c = cert.controller.checks[name]
            if c.kind != "condition":
                _fail(f"controller.checks.{name}: recorded as a {c.kind}, but it is a condition")
            if not c.passed or c.margin < 0:
                _fail(f"the controller condition {name!r} FAILED")
        if not cert.controller.ok or not data["controller"]["ok"]:
            _fail("its controller section FAILED")
    recomputed_ok = cert.policy_ok and (cert.controller is None or cert.controller.ok)
    if data["ok"] is not True or not recomputed_ok:
        _fail("it FAILED" if data["ok"] is not True else "its 'ok' does not follow from its checks")
    if data["proved"] != cert.proved:
        _fail("its 'proved' does not follow from its checks")


def _require_budget(cert: Certificate, budget: Any) -> None:
    if budget is None:
        return
    name, want = resolve_budget(budget)
    have = cert.budget
    short = []
    for k, v in want.to_dict().items():
        got = have.get(k)
        if not _is(got, "number") or float(got) < float(v):
            short.append(f"{k} {got} < {v}")
    if short:
        _fail(f"its budget {have.get('name')!r} is below the {name!r} budget asked ({', '.join(short[:3])})")


def _rederive(cert: Certificate, policy_path) -> None:
    """Structural facts from the policy file itself; recorded facts and proof claims must
    follow from them."""
    import es_impedance as es

    from .structure import derive_structure

    try:
        policy = es.load_policy(policy_path)
    except (OSError, ValueError, es.ESImpedanceError) as exc:
        _fail(f"the policy file cannot be loaded ({exc})")
    d = derive_structure(policy, seed=cert.seed, activation_examples=min(int(cert.budget.get("activation", 20)), 40),
                         workspace=float(cert.domain.get("workspace_m", 1.5)),
                         max_speed=float(cert.domain.get("max_speed_m_per_s", 1e4)), agreement_states=0)
    now = {f["name"]: f for f in d.facts["facts"]}
    was = {f.get("name"): f for f in (cert.structural or {}).get("facts", []) if isinstance(f, dict)}
    if not was:
        _fail("it records no structural facts for an ESPolicy file")
    if set(now) != set(was):
        _fail(f"its structural facts ({', '.join(sorted(was))}) are not those of the file "
              f"({', '.join(sorted(now))})")
    for n, f in now.items():
        if bool(was[n].get("ok")) != f["ok"]:
            _fail(f"structural fact {n!r} is recorded {'ok' if was[n].get('ok') else 'failed'} but re-derived "
                  f"{'ok' if f['ok'] else 'failed'} from the file")
        if f["required"] and not f["ok"]:
            _fail(f"the required structural fact {n!r} fails for the file: {f['detail']}")
    needs_by_check = proof_needs()
    for name, c in cert.checks.items():
        if c.evidence != "proof":
            continue
        needs = needs_by_check.get(name)
        if needs is None or not now.get("stock_structure", {}).get("ok") or not all(
                now.get(k, {}).get("ok", False) for k in needs):
            _fail(f"checks.{name} claims a proof the file's structure does not support")


def read_certificate(source: Any, *, policy_path=None, spec=None, robot=None, budget: str | Budget | None = None
                     ) -> Certificate:
    """Read and check a certificate (see the module docstring for every step).

    Args:
        source: a path, JSON text, or a dict (``Certificate.to_dict()``).
        policy_path: the policy file it must be about (bytes, architecture and parameters;
            its structure is re-derived). None: not checked (the certificate is then only
            schema-valid and passed, not bound to a file).
        spec: the ControllerSpec that will run (the controller section is then required).
        robot: the robot it must be bound to (default: the spec's).
        budget: the least budget ("quick", "default", "thorough" or a Budget); None: any.

    Returns the :class:`Certificate`. Raises :class:`CertificateError` (one line) otherwise.
    """
    data = _read(source)
    validate_certificate_dict(data)
    try:
        cert = Certificate.from_dict(data)
    except (TypeError, ValueError, KeyError) as exc:
        _fail(f"malformed ({type(exc).__name__}: {exc})")
    if cert.controller is not None:
        cert.controller.binding = data["controller"]["binding"]
    _require_passed(cert, data, want_controller=spec is not None)
    _require_budget(cert, budget)
    from .binding import binding_problems

    problems = binding_problems(cert, policy_path=policy_path, spec=spec, robot=robot)
    if problems:
        _fail("; ".join(problems))
    if policy_path is not None:
        _rederive(cert, policy_path)
    return cert

