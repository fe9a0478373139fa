"""``python -m verify CHECKPOINT --robot ARM [--rate HZ]``: policy and controller checks
in one certificate and one exit status."""

import json

import es_impedance as es
from verify.__main__ import main


def _stiff_policy():
    return es.ESPolicy(3, (8, 8), (4,), eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)


def test_robot_section_passes_and_joins_the_json(tmp_path, capsys):
    ckpt, out = tmp_path / "p.safetensors", tmp_path / "c.json"
    es.save_policy(_stiff_policy(), ckpt)
    assert main([str(ckpt), "--robot", "yumi_right", "--rate", "250", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["ok"] is True and report["controller"]["rate_hz"] == 250.0
    assert "Controller certificate" in capsys.readouterr().out


def test_controller_failure_fails_the_run(tmp_path, capsys):
    """The untrained default policy (S = 0.1 N/m) passes the policy checks but cannot hold
    the arm near its goal: free-motion convergence fails, so the exit status is 1."""
    ckpt, out = tmp_path / "soft.safetensors", tmp_path / "c.json"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,)), ckpt)
    assert main([str(ckpt), "--robot", "yumi_left", "--json", str(out)]) == 1
    report = json.loads(out.read_text())
    assert report["ok"] is False
    assert report["controller"]["checks"]["free_motion_convergence"]["passed"] is False


def test_wrong_dimension_and_unknown_robot_are_bad_input(tmp_path, capsys):
    ckpt = tmp_path / "p2.safetensors"
    es.save_policy(es.ESPolicy(2, (4,), (3,)), ckpt)
    assert main([str(ckpt), "--robot", "yumi_right"]) == 2
    assert "dim 3" in capsys.readouterr().err
    ckpt3 = tmp_path / "p3.safetensors"
    es.save_policy(_stiff_policy(), ckpt3)
    assert main([str(ckpt3), "--robot", "ur5"]) == 2
    assert "known robots" in capsys.readouterr().err
