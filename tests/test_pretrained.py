"""The pretrained deliverables in pretrained/ are what the manifest says, load, and certify."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

import es_impedance as es
import verify

ROOT = Path(__file__).resolve().parents[1] / "pretrained"
MANIFEST = json.loads((ROOT / "manifest.json").read_text())
POLICIES = sorted(p for p in MANIFEST["sha256"] if p.endswith(".safetensors"))


def test_every_file_matches_the_manifest_and_nothing_is_unlisted():
    listed = set(MANIFEST["sha256"])
    present = {str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file()} - {"manifest.json", "README.md"}
    assert present == listed
    for rel, digest in MANIFEST["sha256"].items():
        assert hashlib.sha256((ROOT / rel).read_bytes()).hexdigest() == digest, rel
    assert len(POLICIES) == 10


@pytest.mark.parametrize("rel", POLICIES)
def test_every_deliverable_loads_and_matches_its_run(rel):
    pol = es.load_policy(ROOT / rel)
    run = json.loads((ROOT / rel).parent.joinpath("run.json").read_text())
    summary = json.loads((ROOT / rel).parent.joinpath("summary.json").read_text())
    task = run["config"]["task"]
    assert task == summary["task"] == rel.split("/")[0]
    assert pol.dim == (2 if task == "block2d" else 3)


@pytest.mark.parametrize("rel", [p for p in POLICIES if "/s0/" in p])
def test_the_seed_0_deliverables_certify_proved(rel):
    cert = verify.certify(str(ROOT / rel), budget="quick")
    assert cert.ok and cert.proved and cert.subject == "canonical", cert.format()
