"""``python -m verify CHECKPOINT --robot ARM [--rate HZ]``: policy and controller checks
in one certificate and one exit status."""

import json

import pytest

import es_impedance as es
import verify
from verify.__main__ import main


def _stiff_policy():
    return es.ESPolicy(3, (8, 8), (4,), eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)


@pytest.mark.slow
def test_robot_section_passes_and_joins_the_json(tmp_path, capsys):
    ckpt, out = tmp_path / "p.safetensors", tmp_path / "c.json"
    es.save_policy(_stiff_policy(), ckpt)
    assert main([str(ckpt), "--robot", "yumi_right", "--rate", "250", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["ok"] is True and report["controller"]["rate_hz"] == 250.0
    assert "Controller certificate" in capsys.readouterr().out


@pytest.mark.slow
def test_a_fresh_soft_policy_certifies_on_the_arm_and_the_json_round_trips(tmp_path, capsys):
    """The untrained default policy (S = 0.1 N/m) is provably stable: free-motion convergence
    is a diagnostic (the tool is still far from the goal after 3 s, and that is reported),
    so the run exits 0 and the one JSON reads back into the same Certificate."""
    ckpt, out = tmp_path / "soft.safetensors", tmp_path / "c.json"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,)), ckpt)
    assert main([str(ckpt), "--robot", "yumi_left", "--budget", "quick", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "diagnostics" in text and "predicted slowest time constant" in text
    data = json.loads(out.read_text())
    fm = data["controller"]["checks"]["free_motion_convergence"]
    assert data["ok"] is True and fm["kind"] == "diagnostic" and fm["passed"] is True
    assert fm["details"]["final_position_error_m"] > 0.01  # soft: not converged, and not a failure
    assert fm["details"]["predicted"]["time_constant_s"] > 3.0
    cert = verify.Certificate.from_dict(data)
    assert cert.to_dict() == data and cert.ok and cert.controller.robot == "yumi_left"
    assert cert.policy_proved and not cert.proved  # closed-loop checks are simulations
    assert cert.status_line().startswith("PASSED (policy PROVED; controller conditions searched/simulated: ")
    assert "closed_loop_ledger" in cert.status_line() and "gravity_compensation" not in cert.status_line()
    assert data["controller"]["spec"]["robot"] == "yumi_left"
    assert data["domain"]["source"].startswith("reach of yumi_left")
    # --require-proof applies to the policy's conditions (all PROVED here); the controller's
    # closed-loop conditions are simulations by nature and must pass
    assert main([str(ckpt), "--robot", "yumi_left", "--budget", "quick", "--require-proof"]) == 0


def test_wrong_dimension_and_unknown_robot_are_bad_input(tmp_path, capsys):
    ckpt = tmp_path / "p2.safetensors"
    es.save_policy(es.ESPolicy(2, (4,), (3,)), ckpt)
    assert main([str(ckpt), "--robot", "yumi_right"]) == 2
    assert "dim 3" in capsys.readouterr().err
    ckpt3 = tmp_path / "p3.safetensors"
    es.save_policy(_stiff_policy(), ckpt3)
    assert main([str(ckpt3), "--robot", "ur5"]) == 2
    assert "known robots" in capsys.readouterr().err


def test_arguments_are_checked_before_any_check_runs(tmp_path, capsys):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(_stiff_policy(), ckpt)
    for argv, needle in (
        (["--robot", "yumi_rigth"], "unknown robot 'yumi_rigth'"),
        (["--robot", "yumi_right", "--rate", "0"], "--rate"),
        (["--velocity-scale", "1e308"], "--velocity-scale"),
        (["--workspace", "-1"], "--workspace"),
        (["--rate", "250"], "only used with --robot"),
        (["--json", str(tmp_path / "no" / "c.json")], "does not exist"),
        (["--spec", str(tmp_path / "nope.json")], "--spec"),
    ):
        code = None
        try:
            code = main([str(ckpt), *argv])
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr()
        assert code == 2, argv
        assert needle in err.err and err.err.count("\n") == 1, (argv, err.err)
        assert "Certificate" not in err.out  # nothing was certified
