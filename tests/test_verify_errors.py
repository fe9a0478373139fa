"""A check whose code raised never PASSES: it is an ERROR with the exception's one-line
cause, and the certificate (and ``python -m verify``'s exit status) fails, diagnostics
included. Before, a diagnostic that raised ZeroDivisionError was printed and the run
still exited 0 (PASSED)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import es_impedance as es
import verify

ROOT = Path(__file__).resolve().parent.parent


class DividesByZero(es.ESPolicy):
    """A black-box policy whose action raises ZeroDivisionError once the tool moves."""

    def action(self, x, v):
        if np.any(np.abs(np.asarray(v)) > 0.0):
            raise ZeroDivisionError("float division by zero")
        return super().action(x, v)

    def action_reference(self, x, v):  # the controller's numpy law calls this one
        return self.action(x, v)


def spring() -> es.ESPolicy:
    return es.ESPolicy(3, eta_init=400.0, eta_bounds=(1e-3, 1e3), d_min=30.0)


def test_a_diagnostic_whose_policy_raised_fails_the_controller_certificate():
    """Only the free-motion diagnostic is run, and its simulation raises inside the
    policy: the certificate is not ok, the check is listed as failed, its message is one
    line naming ZeroDivisionError and where it was raised. Fails when a raised diagnostic
    counts as reported-only again."""
    cert = verify.certify_controller(DividesByZero(3, eta_init=400.0, eta_bounds=(1e-3, 1e3), d_min=30.0),
                                     "yumi_right", checks=("free_motion_convergence",), budget="quick")
    res = cert.checks["free_motion_convergence"]
    assert res.kind == "diagnostic" and res.raised and not res.passed
    assert not cert.ok and cert.failed == ["free_motion_convergence"]
    assert res.message.startswith("ERROR: the check raised ZeroDivisionError: float division by zero (at ")
    assert "\n" not in res.message and "test_verify_errors.py" in res.message
    text = cert.format()
    assert "FAILED (free_motion_convergence)" in text and "ERROR   free_motion_convergence" in text
    assert verify.ControllerCertificate.from_dict(json.loads(cert.to_json())).ok is False
    # the same diagnostic with a policy that does not raise passes
    assert verify.certify_controller(spring(), "yumi_right", checks=("free_motion_convergence",), budget="quick").ok


def test_the_command_line_exits_1_when_a_check_raises(tmp_path):
    """``python -m verify P`` with a plugin policy diagnostic that divides by zero: exit 1,
    the line "ERROR  raising_policy_diagnostic" with the one-line cause, result FAILED. Fails
    when the policy runner lets the check's result pass (or crashes with a traceback)."""
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(spring(), ckpt)
    env = dict(os.environ, VERIFY_PLUGINS="plugins.checks_raising",
               PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "verify", str(ckpt), "--budget", "quick"], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert "result: FAILED (raising_policy_diagnostic)" in proc.stdout
    line = next(ln for ln in proc.stdout.splitlines() if "ERROR: the check raised" in ln)
    assert "ZeroDivisionError: float division by zero (at checks_raising.py:" in line
    assert "ERROR   raising_policy_diagnostic" in proc.stdout


@pytest.mark.slow
def test_the_command_line_with_a_robot_exits_1_when_a_controller_check_raises(tmp_path):
    """``python -m verify P --robot ARM`` with a controller diagnostic that divides by zero:
    exit 1 and the check named in the failed list (the issue's exit 0 with "PASSED")."""
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(spring(), ckpt)
    env = dict(os.environ, VERIFY_PLUGINS="plugins.checks_raising",
               PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "verify", str(ckpt), "--budget", "quick", "--robot", "yumi_right"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=900)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "controller.raising_controller_diagnostic" in proc.stdout
    assert "ZeroDivisionError: float division by zero (at checks_raising.py:" in proc.stdout
