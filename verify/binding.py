"""Content bindings of a certificate: what it is bound to, and the re-check of each binding.

A certificate records SHA-256 digests of

* the policy file's bytes (``policy_sha256``, also ``artefact.policy_file_sha256``),
* the canonical artefact: ``artefact.architecture_sha256`` (canonical JSON of
  ``ESPolicy.config()``) and ``artefact.params_sha256`` (the float64 parameter vector),
* for a controller section, ``controller.binding.spec_sha256`` (canonical JSON of
  ``ControllerSpec.to_dict()``) and ``controller.binding.robot`` (the robot model's content:
  its model file and every file it includes, plus the RobotSpec fields;
  :func:`es_impedance.robots.content.robot_content`),

and the budget, domain, seed and library version it was made with.
:func:`binding_problems` re-computes every digest from the artefacts on disk now.
"""

from __future__ import annotations

import os
from typing import Any

from es_impedance._files import file_sha256

from .artefact import artefact_of, json_sha256

__all__ = ["binding_problems", "controller_binding"]


def controller_binding(spec: Any, robot: Any) -> dict:
    """The controller section's binding: {"spec_sha256", "robot": robot_content(robot)}
    (``spec`` None: a controller object was certified, only the robot is bound)."""
    from es_impedance.robots.content import robot_content

    return {"spec_sha256": None if spec is None else json_sha256(spec.to_dict()), "robot": robot_content(robot)}


def binding_problems(cert: Any, policy_path=None, spec=None, robot=None) -> list[str]:
    """Every binding of ``cert`` (a :class:`verify.Certificate`) that does not hold for
    the given artefacts; an empty list when all hold. ``robot`` defaults to the spec's."""
    import es_impedance as es

    problems: list[str] = []
    art = cert.artefact or {}
    if policy_path is not None:
        path = os.fspath(policy_path)
        try:
            sha = file_sha256(path)
        except OSError as exc:
            return [f"the policy file {path!r} cannot be read ({exc})"]
        if cert.policy_sha256 != sha or art.get("policy_file_sha256") != sha:
            problems.append(f"it certifies another policy file (sha256 {str(cert.policy_sha256)[:16]}..., this one "
                            f"{sha[:16]}...)")
        try:
            loaded = es.load_policy(path)
        except (OSError, ValueError, es.ESImpedanceError) as exc:
            return problems + [f"the policy file cannot be loaded ({exc})"]
        now = artefact_of(loaded)
        if art.get("subject") != "canonical":
            problems.append("it is about an object, not the canonical artefact of a policy file")
        if now is None or art.get("architecture_sha256") != now.architecture_sha256:
            problems.append("its architecture digest differs from the policy file's")
        if now is None or art.get("params_sha256") != now.params_sha256:
            problems.append("its parameter digest differs from the policy file's")
    if spec is not None or robot is not None:
        ctrl = cert.controller
        if ctrl is None:
            return problems + ["it has no controller section"]
        binding = getattr(ctrl, "binding", None) or {}
        if spec is not None:
            if ctrl.spec != spec.to_dict() or binding.get("spec_sha256") != json_sha256(spec.to_dict()):
                diff = sorted(k for k in set(ctrl.spec or {}) | set(spec.to_dict())
                              if (ctrl.spec or {}).get(k) != spec.to_dict().get(k))
                problems.append("it certifies another controller spec" + (f" (differs in {', '.join(diff)})"
                                                                          if diff else ""))
        target = robot if robot is not None else (spec.robot if spec is not None else None)
        if target is not None:
            from es_impedance.robots.content import robot_content

            try:
                now_robot = robot_content(es.RobotSpec.from_dict(target) if isinstance(target, dict) else target)
            except (OSError, ValueError, es.ESImpedanceError) as exc:
                return problems + [f"the robot model cannot be read ({exc})"]
            was = binding.get("robot") or {}
            if was.get("sha256") != now_robot["sha256"]:
                changed = sorted({f["name"] for f in now_robot["files"]} ^ {f.get("name") for f in was.get("files", [])}
                                 | {f["name"] for f in now_robot["files"]
                                    for g in was.get("files", []) if g.get("name") == f["name"]
                                    and g.get("sha256") != f["sha256"]})
                what = f" (changed: {', '.join(changed)})" if changed else (
                    " (RobotSpec fields changed)" if was.get("spec_sha256") != now_robot["spec_sha256"] else "")
                problems.append(f"the robot model's content differs from the one certified{what}")
    return problems
