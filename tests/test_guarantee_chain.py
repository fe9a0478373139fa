"""The guarantee chain policy file -> certificate -> controller that runs, attacked link by
link (tests/forged_artefacts.py): a certificate is about a canonical artefact, bound by
content, and read through one reader that re-derives what it can.

Why one module of this length: one test per link of the chain and per forgery, over the same
certified run (fixture ``certified_run``)."""

from __future__ import annotations

import copy
import dataclasses
import json
import shutil

import numpy as np
import pytest

import es_impedance as es
import verify
from es_impedance._files import file_sha256
from es_impedance.robots.content import robot_content
from verify.artefact import artefact_of, compare_to_canonical, rebuild

import forged_artefacts as fa


# ----------------------------------------------------------------------------- artefacts
def test_a_stock_policy_is_its_canonical_artefact_and_is_proved():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    cert = verify.certify(pi, budget="quick")
    assert cert.proved and cert.subject == "canonical"
    a = cert.artefact
    art = artefact_of(pi)
    assert a["params_sha256"] == art.params_sha256 and a["architecture_sha256"] == art.architecture_sha256
    assert a["object"]["canonical"] and a["object"]["agreement_states"] > 1000
    assert "canonical artefact" in cert.format()


def test_an_instance_patch_is_never_proved_and_is_named():
    pi = fa.patched_instance()
    cert = verify.certify(pi, budget="quick")
    assert not cert.proved and cert.subject == "object"
    assert all(c.evidence == "search" for c in cert.checks.values())
    diffs = cert.artefact["object"]["differences"]
    assert any("policy.action is set on the instance" in d for d in diffs), diffs
    assert "black box" in cert.describe_subject()
    # the patch is real: a unit mass started in the ball at 0.5 m/s gains energy
    x, v = pi.ball_center.copy(), 0.5 * fa.generic_direction(seed=3)
    e0 = float(pi.potential(x)) + 0.5 * v @ v
    for _ in range(200):
        v = v + 1e-3 * pi.action(x, v)
        x = x + 1e-3 * v
    assert float(pi.potential(x)) + 0.5 * v @ v > e0


def test_a_class_level_patch_is_seen(monkeypatch):
    orig = es.ESPolicy.damping
    monkeypatch.setattr(es.ESPolicy, "damping", lambda self, v: orig(self, v))
    pi = es.ESPolicy(3, (8, 8), (4,), seed=0)
    cmp = compare_to_canonical(pi, rebuild(artefact_of(pi)))
    assert not cmp.canonical and any("ESPolicy.damping is not the library's definition" in d for d in cmp.differences)


def test_a_lookalike_activation_is_not_builtin_and_never_proves_convexity():
    act = fa.lookalike_activation()
    assert act == es.smooth_relu(0.01)  # dataclass equality is fooled ...
    assert not act.builtin and not es.policy.activations.is_builtin_instance(act)  # ... the registry is not
    assert es.smooth_relu(0.01).builtin and es.softplus().builtin
    # the look-alike really is not convex far out
    y = np.array([2e5, 3e5, 4e5])
    assert act.g(y[1]) > 0.5 * (act.g(y[0]) + act.g(y[2]))
    pi = fa.lookalike_policy()
    cert = verify.certify(pi, budget="quick")
    facts = {f["name"]: f for f in cert.structural["facts"]}
    assert not facts["activation_builtin"]["ok"] and not facts["stock_structure"]["ok"]
    assert not cert.proved and cert.checks["convexity"].evidence == "search"
    with pytest.raises(es.InvalidInputError, match="not a genuine registered activation"):
        es.save_policy(pi, "/tmp/never_written.safetensors")


def test_edited_kernel_tables_are_a_difference():
    pi = fa.edited_kernel_tables()
    cmp = compare_to_canonical(pi, rebuild(artefact_of(pi)))
    assert not cmp.canonical and any("kernel's tables" in d for d in cmp.differences)
    assert not verify.certify(pi, budget="quick").proved


def test_a_swapped_compiled_action_is_a_difference():
    pi = fa.swapped_compiled_action()
    x, v = np.array([0.1, -0.2, 0.05]), np.array([0.3, 0.1, -0.2])
    assert not np.allclose(pi.action(x, v), pi.action_reference(x, v))  # the forgery acts
    cmp = compare_to_canonical(pi, rebuild(artefact_of(pi)), states=0)  # structure alone sees it
    assert not cmp.canonical and any("specialised for the policy's activation" in d for d in cmp.differences)
    assert not verify.certify(pi, budget="quick").proved


def test_a_subclass_is_certified_as_an_object():
    class Quiet(es.ESPolicy):
        pass

    pi = Quiet(3, (8, 8), (4,), seed=0)
    cert = verify.certify(pi, budget="quick")
    assert cert.ok and not cert.proved and cert.subject == "object"



def test_a_class_level_patch_that_borrows_the_librarys_module_name_is_seen(monkeypatch):
    """A patched class method is judged by its qualified name too, not only its module: a
    wrapper whose __module__ is set to the library's is still not ESPolicy's own
    definition. Fails when only the module is compared."""
    orig = es.ESPolicy.damping

    def damping(self, v):
        return orig(self, v)

    damping.__module__ = es.ESPolicy.__module__
    monkeypatch.setattr(es.ESPolicy, "damping", damping)
    pi = es.ESPolicy(3, (8, 8), (4,), seed=0)
    cmp = compare_to_canonical(pi, rebuild(artefact_of(pi)), states=0)
    assert not cmp.canonical
    assert any("ESPolicy.damping is not the library's definition" in d for d in cmp.differences), cmp.differences


def test_a_nan_where_the_canonical_policy_is_finite_is_a_behavioural_difference():
    """The behavioural comparison counts a NaN (here the potential beyond 1 m) as an
    infinite difference, independently of the structural one (the subclass). Fails when
    NaN differences are dropped (np.max of them is NaN, which no tolerance exceeds)."""

    class Holey(es.ESPolicy):
        def potential(self, x):
            x = np.asarray(x, dtype=np.float64)
            out = np.array(super().potential(x), dtype=np.float64)
            return np.where(np.linalg.norm(x, axis=-1) > 1.0, np.nan, out)

    pi = Holey(3, (8, 8), (4,), seed=0)
    cmp = compare_to_canonical(pi, rebuild(artefact_of(pi)))
    assert any(d.startswith("potential differs from the canonical policy") for d in cmp.differences), cmp.differences
    assert cmp.max_relative_difference == np.inf
    assert not any(d.startswith(("potential_grad differs", "action differs", "damping differs"))
                   for d in cmp.differences)


@pytest.mark.parametrize("field", ["g", "torch_g", "dcp"])
def test_a_lookalike_that_replaces_any_one_function_is_not_builtin(field):
    """Every function of a built-in activation (numpy value, the torch twin, the convex
    program form locate_minimum uses) must be the factory's own code: replacing any one of
    them with a wrapper makes it a look-alike, though it compares equal. Fails when a
    function field is left out of the comparison."""
    real = es.smooth_relu(0.01)
    assert getattr(real, field) is not None

    def wrapper(y, f=getattr(real, field)):
        return f(y)

    fake = dataclasses.replace(real, **{field: wrapper})
    assert fake == real
    assert not es.policy.activations.is_builtin_instance(fake) and not fake.builtin
    assert es.policy.activations.is_builtin_instance(dataclasses.replace(real))

# ----------------------------------------------------------------------------- tolerances
def test_a_declared_centring_does_not_widen_any_tolerance():
    spoof = fa.SpoofedCentering(declare=True)
    plain = fa.SpoofedCentering(declare=False)
    for box in (spoof, plain):
        cert = verify.certify(box, budget="quick")
        assert not cert.ok, cert.format()
        assert not cert.checks["minimum_at_goal"].passed  # V(0) = 5000 J
        assert not cert.checks["action_structure"].passed  # the curl force
    # the curl force does positive work around a closed loop: it is not a gradient
    n = fa.generic_direction(seed=11)
    a = np.cross(n, fa.generic_direction(seed=5))
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    t = np.linspace(0.0, 2 * np.pi, 4001)
    loop = 0.1 * (np.outer(np.cos(t), a) + np.outer(np.sin(t), b))  # radius 0.1 m
    f = spoof._curl(loop)
    work = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(loop, axis=0)))
    assert abs(work) > 1e-3


def test_a_recentred_black_box_measures_its_own_rounding_scale():
    """A genuinely re-centred potential hidden behind a black box is judged by a rounding
    scale measured from its own evaluations (never a declared one): no false alarm."""
    from verify.probe import Probe

    from networks import softplus_policy

    sp = softplus_policy(3, seed=1, hidden=(16, 16))

    class Box:
        dim = 3
        potential, potential_grad = sp.potential, sp.potential_grad
        damping, action = sp.damping, sp.action

    p = Probe(Box())
    psi_star = abs(float(sp.centering.value))
    assert 0.05 * psi_star <= p.energy_offset <= 20 * psi_star
    assert Probe(sp).energy_offset == pytest.approx(psi_star)
    cert = verify.certify(Box(), budget="quick")
    assert cert.ok and not cert.proved, cert.format()



def test_a_noisy_black_box_widens_no_tolerance_beyond_its_own_energy():
    """The measured rounding scale of a black box is capped at 100 times its largest
    energy at unit distance: a potential with 1 mJ of noise (0.5 J at 1 m) measures a
    residual of ~1e-3 J at 1e-9 m, which uncapped would be E0 ~ 1e-3 / eps = 4.5e12 J and
    widen every energy tolerance by that. Fails when the cap is removed."""
    from verify.probe import measured_rounding_offset

    class Evaluations:  # what measured_rounding_offset evaluates: dim, V, G
        dim = 3

        @staticmethod
        def V(x):
            x = np.asarray(x, dtype=np.float64)
            return 0.5 * np.sum(x * x, axis=-1) + 1e-3 * np.sin(1e12 * np.sum(np.abs(x), axis=-1))

        @staticmethod
        def G(x):
            return np.asarray(x, dtype=np.float64)

    offset, e0 = measured_rounding_offset(Evaluations())
    assert offset == 0.0 and 0.0 < e0 <= 100.0 * 0.501

# ----------------------------------------------------------------------------- NaN-aware facts
def test_a_nan_z_weight_is_not_counted_as_nonnegative():
    pi = es.ESPolicy(3, (8, 8), (4,), seed=0)
    start = {r["name"]: r for r in pi.parameter_table()}["potential.Wz2"]["start"]
    pi._theta[start] = np.nan  # bypasses set_params' check, as a corrupted object would
    facts = {f["name"]: f for f in verify.structural_facts(pi)["facts"]}
    z = facts["z_weights_nonnegative"]
    assert not z["ok"] and z["values"]["nonfinite_count"] == 1 and "1 not finite" in z["detail"]
    assert not facts["artefact_rebuilds"]["ok"]


# ----------------------------------------------------------------------------- content bindings
@pytest.fixture(scope="module")
def certified_run(tmp_path_factory):
    """A policy file, a robot model file of our own (a copy of the YuMi MJCF) and the
    certificate `python -m verify --spec` writes for them (quick budget)."""
    from verify.__main__ import main

    d = tmp_path_factory.mktemp("chain")
    robot = d / "arm.xml"
    shutil.copy(es.robots.mjcf_path("yumi_right"), robot)
    ckpt = d / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    robot_spec = dataclasses.replace(es.robots.builtin_spec("yumi_right"), file=str(robot))
    arm = es.load_robot(robot_spec)
    p, R = arm.forward_kinematics(arm.q_home)
    spec = es.ControllerSpec(robot=robot_spec, goal_position=p + [0.0, 0.05, -0.05], goal_rotation=R, rate=500.0)
    (d / "spec.json").write_text(spec.to_json())
    out = d / "cert.json"
    assert main([str(ckpt), "--spec", str(d / "spec.json"), "--budget", "quick", "--json", str(out)]) == 0
    return {"dir": d, "ckpt": ckpt, "spec": spec, "cert": out, "robot": robot, "data": json.loads(out.read_text())}


def test_the_certificate_records_every_binding(certified_run):
    data, ckpt = certified_run["data"], certified_run["ckpt"]
    assert data["version"] == verify.certificate.CERTIFICATE_VERSION
    assert data["policy_sha256"] == file_sha256(ckpt) == data["artefact"]["policy_file_sha256"]
    assert data["artefact"]["subject"] == "canonical" and data["library_version"] == es.__version__
    binding = data["controller"]["binding"]
    assert binding["robot"]["sha256"] == robot_content(es.RobotSpec.from_dict(certified_run["spec"].robot))["sha256"]
    assert binding["robot"]["files"][0]["name"] == "arm.xml"
    cert = verify.Certificate.from_dict(data)
    assert cert.to_dict() == data
    assert cert.verify_against(ckpt, certified_run["spec"]) == []


def test_the_reader_accepts_the_genuine_certificate(certified_run):
    cert = verify.read_certificate(certified_run["cert"], policy_path=certified_run["ckpt"],
                                   spec=certified_run["spec"], budget="quick")
    assert cert.ok and cert.subject == "canonical"


def _rejected(data, run, match, budget="quick", policy=None):
    with pytest.raises(verify.CertificateError, match=match):
        verify.read_certificate(data, policy_path=policy or run["ckpt"], spec=run["spec"], budget=budget)


def test_forged_and_broken_certificates_are_rejected_with_one_line(certified_run, tmp_path):
    run, data = certified_run, certified_run["data"]
    other = tmp_path / "other.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=5), other)
    swapped = copy.deepcopy(data)
    swapped["policy_sha256"] = swapped["artefact"]["policy_file_sha256"] = file_sha256(other)
    _rejected(swapped, run, "parameter digest differs", policy=other)
    _rejected(data, run, "another policy file", policy=other)
    _rejected({"ok": True, "policy_sha256": data["policy_sha256"], "controller": {"spec": run["spec"].to_dict()}},
              run, "no 'version' field")
    bad = copy.deepcopy(data)
    bad["controller"]["ok"] = False
    _rejected(bad, run, "controller section FAILED")
    bad = copy.deepcopy(data)
    bad["version"] = 999
    _rejected(bad, run, "version 999")
    _rejected(data, run, "below the 'thorough' budget", budget="thorough")
    bad = copy.deepcopy(data)
    bad["controller"]["spec"] = [1, 2, 3]
    _rejected(bad, run, r"controller\.spec: expected")
    bad = copy.deepcopy(data)
    bad["checks"]["passivity"]["passed"] = "true"
    _rejected(bad, run, r"checks\.passivity\.passed: expected bool")
    bad = copy.deepcopy(data)
    bad["checks"]["passivity"]["passed"] = False
    _rejected(bad, run, "passivity' FAILED")
    bad = copy.deepcopy(data)
    del bad["checks"]["convexity"]
    _rejected(bad, run, "'convexity' was not checked")
    bad = copy.deepcopy(data)
    bad["proved"] = not bad["proved"]
    _rejected(bad, run, "'proved' does not follow")
    bad = copy.deepcopy(data)
    next(f for f in bad["structural"]["facts"] if f["name"] == "damping_d_min_positive")["ok"] = False
    _rejected(bad, run, "recorded failed but re-derived ok")
    bad = copy.deepcopy(data)
    bad["extra"] = 1
    _rejected(bad, run, "unknown field")
    _rejected("[" * 100000 + "]" * 100000, run, "nested deeper")
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe{}")
    _rejected(str(p), run, "not UTF-8")
    p.write_text("{not json")
    _rejected(str(p), run, "not JSON")


def test_recorded_facts_must_be_the_files_own(certified_run):
    """Every structural fact is re-derived from the policy file: a recorded fact that the
    file does not reproduce (here stock_structure edited to false) is refused."""
    run, data = certified_run, certified_run["data"]
    bad = copy.deepcopy(data)
    next(f for f in bad["structural"]["facts"] if f["name"] == "stock_structure")["ok"] = False
    _rejected(bad, run, "stock_structure")


def test_a_changed_robot_file_invalidates_its_certificate(certified_run, tmp_path):
    run = certified_run
    moved = tmp_path / "moved"
    shutil.copytree(run["dir"], moved)
    spec = dataclasses.replace(run["spec"], robot=dict(run["spec"].robot, file=str(moved / "arm.xml")))
    data = copy.deepcopy(run["data"])
    data["controller"]["spec"] = spec.to_dict()
    cert = verify.Certificate.from_dict(data)
    assert [p for p in cert.verify_against(moved / "p.safetensors", spec) if "robot" in p] == []  # same content
    text = (moved / "arm.xml").read_text()
    import re

    tripled = re.sub(r'mass="([0-9.eE+-]+)"', lambda m: f'mass="{3 * float(m.group(1))!r}"', text)
    assert tripled != text
    (moved / "arm.xml").write_text(tripled)
    problems = cert.verify_against(moved / "p.safetensors", spec)
    assert any("robot model's content differs" in p and "arm.xml" in p for p in problems), problems


def test_a_changed_robotspec_field_invalidates_the_certificate(certified_run):
    """The robot content binds the RobotSpec fields as well as the files: the same model
    file with another tool offset has another digest, and the certificate's binding names
    the changed fields. Fails when the fields are left out of the total digest."""
    run = certified_run
    robot = es.RobotSpec.from_dict(run["spec"].robot)
    moved_tool = dataclasses.replace(robot, tool_pos=(0.0, 0.0, 0.05))
    was, now = robot_content(robot), robot_content(moved_tool)
    assert [f["sha256"] for f in was["files"]] == [f["sha256"] for f in now["files"]]
    assert was["spec_sha256"] != now["spec_sha256"] and was["sha256"] != now["sha256"]
    cert = verify.Certificate.from_dict(run["data"])
    cert.controller.binding = run["data"]["controller"]["binding"]
    assert verify.binding.binding_problems(cert, robot=robot) == []
    problems = verify.binding.binding_problems(cert, robot=moved_tool)
    assert problems == ["the robot model's content differs from the one certified (RobotSpec fields changed)"]


def test_the_robot_content_follows_nested_includes_and_their_assets(tmp_path):
    """Every file of an MJCF model is bound: an include inside an included file, and the
    mesh it references (under the main file's meshdir), are followed and listed. Fails
    when an included file is hashed without following its own references."""
    from es_impedance.robots.content import model_files

    (tmp_path / "parts").mkdir()
    (tmp_path / "meshes").mkdir()
    (tmp_path / "main.xml").write_text('<mujoco model="m"><compiler meshdir="meshes"/>'
                                       '<include file="parts/a.xml"/></mujoco>')
    (tmp_path / "parts" / "a.xml").write_text('<mujocoinclude><include file="parts/b.xml"/>'
                                              '<asset><mesh name="m" file="m.stl"/></asset></mujocoinclude>')
    (tmp_path / "parts" / "b.xml").write_text('<mujocoinclude><worldbody/></mujocoinclude>')
    (tmp_path / "meshes" / "m.stl").write_bytes(b"solid m\nendsolid m\n")
    files, unresolved = model_files(tmp_path / "main.xml")
    names = [str(f.relative_to(tmp_path.resolve())) for f in files]
    assert names == ["main.xml", "parts/a.xml", "parts/b.xml", "meshes/m.stl"] and unresolved == []


def test_the_robot_content_hashes_the_meshes_a_urdf_references(tmp_path):
    """A URDF's meshes are bound too: a relative and a file:// reference are followed and
    listed after the URDF, a package:// reference is reported unresolved. Fails when the
    URDF's mesh references are not hashed."""
    from es_impedance.robots.content import model_files

    base = tmp_path.resolve()
    (base / "meshes").mkdir()
    (base / "meshes" / "link.stl").write_bytes(b"solid l\nendsolid l\n")
    (base / "abs.stl").write_bytes(b"solid a\nendsolid a\n")
    (base / "arm.urdf").write_text(
        '<robot name="r"><link name="a"><visual><geometry><mesh filename="meshes/link.stl"/></geometry></visual>'
        f'<collision><geometry><mesh filename="file://{base / "abs.stl"}"/></geometry></collision></link>'
        '<link name="b"><visual><geometry><mesh filename="package://pkg/gone.stl"/></geometry></visual></link></robot>')
    files, unresolved = model_files(base / "arm.urdf")
    assert [str(f.relative_to(base)) for f in files] == ["arm.urdf", "meshes/link.stl", "abs.stl"]
    assert unresolved == ["package://pkg/gone.stl"]


def test_a_certificate_about_an_object_is_refused_for_a_policy_file(certified_run):
    """A certificate whose artefact is marked "object" (made for an object, not for the
    canonical artefact of a file) is not accepted for the policy file, though every digest
    matches. Fails when the binding does not look at the artefact's subject."""
    run, data = certified_run, certified_run["data"]
    bad = copy.deepcopy(data)
    assert bad["artefact"]["subject"] == "canonical"
    bad["artefact"]["subject"] = "object"
    _rejected(bad, run, "about an object, not the canonical artefact")


def test_more_forged_certificates_are_rejected_with_one_line(certified_run):
    """Each field the reader judges, forged on its own: the artefact's copy of the file
    digest, a passed condition with a negative margin, a budget field left out (it is not
    "enough"), a failed controller condition under an ok controller section. Each fails
    when that one comparison is dropped or loosened."""
    run, data = certified_run, certified_run["data"]
    bad = copy.deepcopy(data)
    bad["artefact"]["policy_file_sha256"] = "0" * 64
    _rejected(bad, run, "another policy file")
    bad = copy.deepcopy(data)
    bad["checks"]["passivity"]["margin"] = -1e-3
    _rejected(bad, run, "policy condition 'passivity' FAILED")
    bad = copy.deepcopy(data)
    del bad["budget"]["passivity"]
    _rejected(bad, run, r"below the 'quick' budget asked \(passivity None < ")
    ctrl = [n for n, c in data["controller"]["checks"].items() if c["kind"] == "condition"]
    assert "discrete_time" in ctrl
    bad = copy.deepcopy(data)
    bad["controller"]["checks"]["discrete_time"]["passed"] = False  # margin still >= 0, ok still true
    _rejected(bad, run, "controller condition 'discrete_time' FAILED")
    bad = copy.deepcopy(data)
    bad["controller"]["checks"]["discrete_time"]["margin"] = -0.5
    _rejected(bad, run, "controller condition 'discrete_time' FAILED")


def test_a_controller_condition_recorded_as_a_diagnostic_is_refused(certified_run):
    """A controller condition relabelled "diagnostic" with its failure (passed false, a
    negative margin) under an ok section is judged as the condition it is registered as,
    as the policy's conditions are. Was accepted: the reader skipped every controller
    check not recorded as a condition (found by an injected fault)."""
    run, data = certified_run, certified_run["data"]
    bad = copy.deepcopy(data)
    c = bad["controller"]["checks"]["discrete_time"]
    c["kind"], c["passed"], c["margin"] = "diagnostic", False, -0.5
    _rejected(bad, run, r"controller\.checks\.discrete_time: recorded as a diagnostic, but it is a condition")



@pytest.mark.slow
def test_yumi_gate_never_uses_a_forged_certificate(certified_run, tmp_path, capsys):
    from es_impedance.egm.certificate_gate import certificate_gate

    run, data = certified_run, certified_run["data"]
    forged = tmp_path / "forged.json"
    bad = copy.deepcopy(data)
    bad["controller"]["spec"] = [1, 2, 3]
    forged.write_text(json.dumps(bad))
    capsys.readouterr()
    ok = certificate_gate(str(run["ckpt"]), run["spec"], "quick", False, certificate=str(forged))
    err = capsys.readouterr().err
    assert "certificate not used: controller.spec: expected" in err and "Traceback" not in err
    assert ok  # the fresh certification of the genuine policy passed
    capsys.readouterr()
    assert certificate_gate(str(run["ckpt"]), run["spec"], "quick", False, certificate=str(run["cert"]))
    out = capsys.readouterr().out
    assert "re-derived in" in out


@pytest.mark.slow
def test_yumi_refuses_a_failing_policy_behind_a_swapped_certificate(certified_run, tmp_path, capsys):
    """The attack of the issue, end to end: a genuine certificate of a good policy, its
    policy_sha256 swapped to a stiff policy whose own certificate fails (discrete_time at
    the EGM rate). The gate does not use it, certifies the stiff policy afresh, and refuses
    to start (exit 3)."""
    from es_impedance import cli

    stiff, cert = tmp_path / "stiff.safetensors", tmp_path / "cert.json"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0, eta_init=3e4, eta_bounds=(1e-3, 1e7)), stiff)
    forged = copy.deepcopy(certified_run["data"])
    forged["policy_sha256"] = forged["artefact"]["policy_file_sha256"] = file_sha256(stiff)
    cert.write_text(json.dumps(forged))
    capsys.readouterr()
    code = cli.main(["yumi", "--loopback", "--robot-port", "0", "--certify-budget", "quick", "--seconds", "0.3",
                     "--policy", str(stiff), "--certificate", str(cert)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "certificate not used: its architecture digest differs" in err and "parameter digest differs" in err
    assert "discrete_time" in err
    assert "Traceback" not in err
