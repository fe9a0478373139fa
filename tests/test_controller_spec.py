"""ControllerSpec: serialisable, builds the controller that runs; the certificate records the
spec and the policy file's SHA-256, and `es-impedance yumi` reuses a certificate only when
both match."""

from __future__ import annotations

import json

import numpy as np
import pytest

import es_impedance as es
import verify
from es_impedance._files import file_sha256
from es_impedance.egm.certificate_gate import certificate_gate, read_gate_certificate
from verify.__main__ import main


def _policy():
    return es.ESPolicy(3, (8, 8), (4,), seed=0, eta_init=80.0, eta_bounds=(1e-3, 500.0), d_min=8.0)


@pytest.fixture(scope="module")
def robot():
    return es.load_robot("yumi_right")


def test_spec_round_trips_through_json_and_builds_the_same_controller(robot):
    p, R = robot.forward_kinematics(robot.q_home)
    spec = es.ControllerSpec(robot="yumi_right", goal_position=p + [0.0, 0.05, -0.05], goal_rotation=R, rate=250.0,
                             rot_stiffness=6.0, joint_damping=0.2, posture={"stiffness": 2.0},
                             joint_limits={"margin": 0.3, "stiffness": 20.0}, torque_limits="robot")
    again = es.ControllerSpec.from_json(spec.to_json())
    assert again == spec and again.to_dict() == spec.to_dict()
    assert json.loads(spec.to_json())["goal_position"] == pytest.approx((p + [0.0, 0.05, -0.05]).tolist())
    pol = _policy()
    c = spec.build(pol, robot=robot)
    direct = es.control.controller.CartesianESController(
        robot, pol, goal=(p + [0.0, 0.05, -0.05], R), rot_stiffness=6.0, joint_damping=0.2,
        posture=es.control.controller.PostureTerm(2.0), joint_limits=es.control.controller.JointLimitTerm(0.3, 20.0),
        torque_limits="robot")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(robot.lower * 0.8, robot.upper * 0.8)
        qd = rng.standard_normal(7) * 0.1
        assert np.array_equal(c.torque(q, qd), direct.torque(q, qd))


def test_spec_rejects_bad_settings_naming_them():
    for kwargs, needle in (({"rate": 0.0}, "rate"), ({"rate": float("inf")}, "rate"),
                           ({"goal_position": (1.0, 2.0)}, "goal_position"),
                           ({"goal_rotation": np.ones((3, 3))}, "goal_rotation"),
                           ({"posture": {"stiff": 1.0}}, "posture"), ({"robot": 3}, "robot"),
                           ({"options": {"f": object()}}, "options"), ({"torque_limits": 5}, "torque_limits")):
        with pytest.raises(es.InvalidInputError, match=needle):
            es.ControllerSpec(**kwargs)
    with pytest.raises(es.InvalidInputError, match="unknown keys"):
        es.ControllerSpec.from_dict({"robot": "yumi_right", "goal": [0, 0, 0]})


def test_certify_controller_certifies_the_spec_and_records_it(robot):
    p, R = robot.forward_kinematics(robot.q_home)
    spec = es.ControllerSpec(robot="yumi_right", goal_position=p + [0.02, 0.0, -0.03], rate=250.0)
    cert = verify.certify_controller(_policy(), spec=spec, checks=["gravity_compensation", "joint_damping"])
    assert cert.ok and cert.spec == spec.to_dict() and cert.rate == 250.0
    assert np.allclose(cert.controller["goal_position"], spec.goal_position)
    back = verify.controller.ControllerCertificate.from_dict(cert.to_dict())
    assert back.to_dict() == cert.to_dict()
    assert {c.evidence for c in cert.checks.values()} == {"proof"}


def test_yumi_reuses_a_certificate_only_for_this_policy_file_and_this_spec(tmp_path, robot, capsys):
    ckpt, other, out = tmp_path / "p.safetensors", tmp_path / "q.safetensors", tmp_path / "cert.json"
    es.save_policy(_policy(), ckpt)
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=1), other)
    p, R = robot.forward_kinematics(robot.q_home)
    spec = es.ControllerSpec(robot="yumi_right", goal_position=p + [0.0, 0.05, -0.05], goal_rotation=R, rate=500.0)
    spec_path = tmp_path / "spec.json"
    spec_path.write_text(spec.to_json())
    assert main([str(ckpt), "--spec", str(spec_path), "--budget", "quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["policy_sha256"] == file_sha256(ckpt) and data["controller"]["spec"] == spec.to_dict()
    assert verify.Certificate.from_dict(data).to_dict() == data
    assert read_gate_certificate(str(out), str(ckpt), spec, "quick").ok
    moved = es.ControllerSpec(robot="yumi_right", goal_position=p + [0.0, 0.0, -0.05], goal_rotation=R, rate=500.0)
    with pytest.raises(verify.CertificateError, match="another controller spec .*goal_position"):
        read_gate_certificate(str(out), str(ckpt), moved, "quick")
    with pytest.raises(verify.CertificateError, match="another policy file"):
        read_gate_certificate(str(out), str(other), spec, "quick")
    with pytest.raises(verify.CertificateError, match="FAILED"):
        read_gate_certificate(dict(data, ok=False), str(ckpt), spec, "quick")
    capsys.readouterr()
    assert certificate_gate(str(ckpt), spec, "quick", False, certificate=str(out))  # matched: no re-certification
    text = capsys.readouterr()
    assert "passed for this policy" in text.out and "warning" in text.err  # controller checks are simulations
