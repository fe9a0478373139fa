"""The architecture as a test: every module of es_impedance belongs to one layer, and no
module imports a later layer (policy -> control -> closedloop / envs / robots -> learn /
egm -> cli); es_impedance never imports verify except the deployment gate (egm/app.py and
egm/certificate_gate.py, through verify's public API); importing the package loads no heavy
dependency."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "es_impedance"

#: layer of each top-level part of es_impedance (lower imports nothing higher)
LAYERS = {
    "exceptions": 0, "_validation": 0, "_files": 0,
    "policy": 1,
    "robots": 2,
    "control": 3,
    "closedloop": 4, "envs": 4,
    "learn": 5, "egm": 5,
    "cli": 6, "__init__": 6,
}
#: the only modules of es_impedance allowed to import verify (its public API)
VERIFY_GATE = {"es_impedance.egm.app", "es_impedance.egm.certificate_gate"}


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path):
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == "es_impedance":  # from the package root: the names imported decide
                names = [f"{target}.{a.name}" for a in node.names if a.name != "__version__"]
            else:
                names = [target]
            yield node.lineno, target, names
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, [a.name]


def test_every_part_of_the_package_has_a_layer():
    parts = {p.stem if p.is_file() else p.name for p in PKG.iterdir()
             if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))}
    assert parts <= set(LAYERS), sorted(parts - set(LAYERS))


def test_no_module_imports_a_later_layer_or_verify():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        mod = _module(path)
        mine = LAYERS[_part(mod)]
        for line, target, names in _imports(path):
            if target == "verify" or target.startswith("verify."):
                if mod not in VERIFY_GATE:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
                continue
            if not target.startswith("es_impedance"):
                continue
            for name in names:
                part = _part(name) if name != "es_impedance" else "__init__"
                if part in LAYERS and name.split(".")[0] == "es_impedance" and LAYERS[part] > mine \
                        and _part(mod) != "__init__":
                    bad.append(f"{path.relative_to(ROOT)}:{line} ({_part(mod)}, layer {mine}) imports {name} "
                               f"(layer {LAYERS[part]})")
                    break
    assert not bad, "\n".join(bad)


def test_importing_the_package_loads_no_heavy_dependency():
    code = ("import sys, es_impedance as es; heavy = [m for m in ('cvxpy', 'safetensors', 'torch', 'pinocchio', "
            "'mujoco', 'matplotlib', 'verify') if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"import es_impedance loaded {out.stdout.strip()}"
