"""The check registry is the single source: a check added by ONE module (tests/plugins/
checks_dummy.py) appears in the check names, the budget, the certificate, ``proved``, the
JSON round trip, the certificate reader and the command line."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import es_impedance as es
import verify
from verify import registry

import broken_policies as bp

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = "plugins.checks_dummy"


@pytest.fixture
def dummy():
    mod = importlib.reload(registry.load_plugin(PLUGIN))  # (re-)registers its check
    try:
        yield mod.NAME
    finally:
        registry.unregister("policy", mod.NAME)


def test_names_budget_and_proof_needs_are_derived_from_the_registry(dummy):
    assert dummy in verify.CHECK_NAMES and dummy in registry.check_names("policy")
    assert verify.certificate.PROOF_NEEDS[dummy] == ("damping_d_min_positive",)
    assert verify.BUDGETS["quick"].dummy_examples == 1 and verify.Budget().dummy_examples == 3
    assert verify.BUDGETS["thorough"].dummy_examples == 30
    spec = {c.name: c for c in registry.checks("policy")}[dummy]
    assert spec.budget == ("dummy_examples",) and spec.kind == "condition" and spec.module == PLUGIN


def test_a_check_from_one_module_joins_the_certificate_and_its_proof(dummy):
    cert = verify.certify(es.ESPolicy(3, (8, 8), (4,), seed=0), budget="quick")
    assert dummy in cert.checks and cert.checks[dummy].evidence == "proof" and cert.proved
    assert cert.checks[dummy].details["proof"] == ["stock_structure", "damping_d_min_positive"]
    back = verify.Certificate.from_dict(json.loads(cert.to_json()))
    assert back.to_dict() == cert.to_dict() and back.proved
    # a black box passes it by search only; a semi-definite damping fails it (the check can fail)
    assert verify.certify(bp.spring_damper(3), budget="quick", checks=(dummy,)).checks[dummy].evidence == "search"
    bad = verify.certify(bp.semidefinite_damping(), budget="quick")
    assert not bad.checks[dummy].passed and f"{dummy}" in bad.failed


def test_the_reader_requires_every_registered_condition(dummy, tmp_path):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    cert = verify.certify(str(ckpt), budget="quick")
    assert dummy in cert.checks
    registry.unregister("policy", dummy)
    with pytest.raises(verify.CertificateError, match=f"unknown check.*{dummy}"):
        verify.read_certificate(cert.to_dict(), policy_path=ckpt)
    importlib.reload(registry.load_plugin(PLUGIN))
    assert verify.read_certificate(cert.to_dict(), policy_path=ckpt).ok
    data = cert.to_dict()
    del data["checks"][dummy]
    with pytest.raises(verify.CertificateError, match=f"'{dummy}' was not checked"):
        verify.read_certificate(data, policy_path=ckpt)



SEARCHED_ONLY = "searched_only_probe"


@pytest.fixture
def searched_only():
    """A policy condition registered with proof_needs=None: never proved, searched only."""
    from verify.results import CheckResult

    @registry.register("policy", SEARCHED_ONLY, proof_needs=None, margin_meaning="1 (dimensionless)", order=210)
    def check_searched_only(ctx) -> CheckResult:
        return CheckResult(SEARCHED_ONLY, True, 1.0, evaluations=1, message="OK: searched")

    try:
        yield SEARCHED_ONLY
    finally:
        registry.unregister("policy", SEARCHED_ONLY)


def test_a_proof_claim_for_a_check_that_is_never_proved_is_refused(searched_only, tmp_path):
    """A check registered without proof_needs can only be searched: a certificate that
    claims "proof" for it (and "proved" for the whole) is refused when read, although the
    file's structure supports every other proof. Fails when a check without proof_needs
    counts as provable from no facts. (The built-in policy checks all have proof_needs, so
    only a check added by a module like this one reaches it.)"""
    assert searched_only not in registry.proof_needs("policy")
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    cert = verify.certify(str(ckpt), budget="quick")
    assert cert.checks[searched_only].evidence == "search" and not cert.proved
    assert verify.read_certificate(cert.to_dict(), policy_path=ckpt).ok
    data = cert.to_dict()
    data["checks"][searched_only]["evidence"] = "proof"
    data["proved"] = True  # consistent with the forged checks: every condition now claims a proof
    with pytest.raises(verify.CertificateError, match=f"checks.{searched_only} claims a proof"):
        verify.read_certificate(data, policy_path=ckpt)

def test_the_command_line_loads_plugins_from_the_environment(tmp_path):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    env = dict(os.environ, VERIFY_PLUGINS=PLUGIN,
               PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "c.json"
    proc = subprocess.run([sys.executable, "-m", "verify", str(ckpt), "--budget", "quick", "--json", str(out)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "dummy_damping_at_rest" in proc.stdout and "result: PROVED" in proc.stdout
    assert "dummy_damping_at_rest" in json.loads(out.read_text())["checks"]


def test_registration_refuses_what_it_cannot_derive():
    with pytest.raises(ValueError, match="not registered"):
        registry.register("policy", "needs_a_field", budget=("no_such_field",))
    with pytest.raises(ValueError, match="already registered with other values"):
        registry.budget_field("batch", 65, 32, unit="size")
    with pytest.raises(ValueError, match="kind"):
        registry.register("policy", "odd", kind="maybe")
    with pytest.raises(ValueError, match="unknown field"):
        verify.Budget(no_such_field=1)


def test_unregistering_a_plugin_check_removes_its_budget_fields(dummy):
    """A plugin's check unregistered takes its own budget fields with it, so a certificate
    made without the plugin is not judged against a field it cannot have (the reader would
    say "dummy_examples None < 1"). Fails when unregister leaves the fields registered."""
    assert "dummy_examples" in registry.budget_fields()
    registry.unregister("policy", dummy)
    assert "dummy_examples" not in registry.budget_fields()
    assert "convexity" in registry.budget_fields()  # the built-in checks' fields stay
    assert not hasattr(verify.Budget(), "dummy_examples")
