"""The content of a robot model, as digests: what a controller certificate binds to.

    content = robot_content("yumi_right")      # or a RobotSpec, a model path, a RobotModel
    content["sha256"]                          # one digest of everything below
    content["files"]                           # [{"name", "sha256", "bytes"}]: the model file
                                               #  and every file it includes or references
    content["spec_sha256"]                     # the RobotSpec fields (tool frame, home, limits,
                                               #  armature, ...), the file's location excluded

Files followed: MJCF ``<include file=...>`` (recursively) and every ``file=`` attribute of
assets (mesh, hfield, texture, skin), resolved against the compiler's ``meshdir`` /
``texturedir`` / ``assetdir`` as MuJoCo does; URDF ``<mesh filename=...>`` given as a plain
or ``file://`` path. A referenced file that does not exist (e.g. a ``package://`` URI no
resolver here knows) is listed under ``unresolved`` with its reference text, which is part
of the digest through the model file's own bytes.

Moving identical files elsewhere keeps the digest (names are relative to the model file);
changing one byte of any of them changes it, as does changing any RobotSpec field that
shapes the model (tripling a link mass in the MJCF after certifying invalidates the
certificate).
"""

from __future__ import annotations

import hashlib
import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from ..exceptions import InvalidInputError

__all__ = ["robot_content", "model_files"]

#: largest model file followed (bytes); larger ones are hashed but not parsed for includes
MAX_PARSED_BYTES = 64 * 1024 * 1024
_ASSET_TAGS = ("mesh", "hfield", "texture", "skin")


def _sha256(path: Path) -> tuple[str, int]:
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
            n += len(chunk)
    return h.hexdigest(), n


def _parse(path: Path):
    if path.stat().st_size > MAX_PARSED_BYTES:
        return None
    try:
        return ET.parse(path).getroot()
    except (ET.ParseError, OSError, ValueError):
        return None


def model_files(path) -> tuple[list[Path], list[str]]:
    """(files, unresolved): the model file first, then every file it includes or
    references (see the module docstring), each once; ``unresolved`` holds references
    that name no existing file."""
    root_path = Path(path).expanduser().resolve()
    files: list[Path] = []
    unresolved: list[str] = []
    seen: set[Path] = set()

    def add(p: Path) -> bool:
        p = p.resolve()
        if p in seen:
            return False
        seen.add(p)
        files.append(p)
        return True

    def visit(p: Path, base: Path, dirs: dict) -> None:
        if not add(p):
            return
        root = _parse(p)
        if root is None:
            return
        if root.tag == "robot":  # URDF
            for mesh in root.iter("mesh"):
                ref = mesh.get("filename")
                if not ref:
                    continue
                target = ref[len("file://"):] if ref.startswith("file://") else ref
                q = Path(target) if os.path.isabs(target) else base / target
                if "://" in target or not q.is_file():
                    unresolved.append(ref)
                else:
                    add(q)
            return
        for comp in root.iter("compiler"):
            for key in ("meshdir", "texturedir", "assetdir"):
                if comp.get(key):
                    dirs[key] = comp.get(key)
        for inc in root.iter("include"):
            ref = inc.get("file")
            if ref:
                q = Path(ref) if os.path.isabs(ref) else base / ref
                if q.is_file():
                    visit(q, base, dirs)
                else:
                    unresolved.append(ref)
        for tag in _ASSET_TAGS:
            for el in root.iter(tag):
                ref = el.get("file")
                if not ref:
                    continue
                sub = dirs.get("meshdir" if tag in ("mesh", "skin", "hfield") else "texturedir") or dirs.get("assetdir")
                cands = [Path(ref)] if os.path.isabs(ref) else [base / sub / ref] if sub else [base / ref]
                q = next((c for c in cands if c.is_file()), None)
                if q is None:
                    unresolved.append(ref)
                else:
                    add(q)

    if not root_path.is_file():
        raise InvalidInputError(f"robot: no such model file {str(path)!r}")
    visit(root_path, root_path.parent, {})
    return files, unresolved


def robot_content(robot: Any) -> dict:
    """Digests of ``robot``'s model content (see the module docstring). ``robot``: a
    built-in name, a RobotSpec, a model or RobotSpec-JSON path, or a RobotModel."""
    from .loader import resolve_spec

    spec = getattr(robot, "spec", None) if hasattr(robot, "pin_model") else None
    if spec is None:
        spec = resolve_spec(robot if not hasattr(robot, "pin_model") else robot.model_path)
    path = spec.path()
    files, unresolved = model_files(path)
    base = path.expanduser().resolve().parent
    listed = []
    for f in files:
        digest, size = _sha256(f)
        try:
            name = str(f.relative_to(base))
        except ValueError:
            name = str(f)
        listed.append({"name": name, "sha256": digest, "bytes": size})
    fields = spec.to_dict()
    fields.pop("file", None)
    spec_sha = hashlib.sha256(json.dumps(fields, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    total = hashlib.sha256(json.dumps({"files": [[x["name"], x["sha256"]] for x in listed], "spec": spec_sha,
                                       "unresolved": sorted(unresolved)}, sort_keys=True).encode()).hexdigest()
    return {"name": spec.name, "sha256": total, "spec_sha256": spec_sha, "files": listed,
            "unresolved": sorted(unresolved), "model_file": str(path)}
