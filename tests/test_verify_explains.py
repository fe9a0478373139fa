"""The verifier explains itself: a blow-up reads as a blow-up with the numbers that explain
it, one vocabulary (PROVED / PASSED / FAILED / ERROR / N/A) on every report line,
``--require-proof`` applies to the policy's conditions, and progress goes to stderr."""

from __future__ import annotations

import json
import math
import re
import warnings

import pytest

import es_impedance as es
import verify
from es_impedance.control.controller import CartesianESController
from es_impedance.control.law import default_rot_damping
from es_impedance.control.spec import DEFAULTS
from es_impedance.exceptions import SampledDataWarning
from verify.__main__ import main
from verify.results import STATUSES

import own_arms

#: words of the old vocabularies that must not appear in a report
OLD_WORDS = re.compile(r"\b(PASS|OK|Ok|ok|FAIL|ERR|diag|DIAG)\b|OK \(searched")


def spring() -> es.ESPolicy:
    return es.ESPolicy(3, eta_init=400.0, eta_bounds=(1e-3, 1e3), d_min=30.0)


def _check_lines(report: str) -> list[str]:
    """The summary line of every check in a report (status word first)."""
    names = set(verify.CHECK_NAMES) | set(verify.CONTROLLER_CHECK_NAMES)
    return [ln.strip() for ln in report.splitlines() if len(ln.split()) > 1 and ln.split()[1] in names]


def _assert_one_vocabulary(report: str) -> None:
    lines = _check_lines(report)
    assert lines, report
    for ln in lines:
        assert ln.split()[0] in STATUSES, ln
    bad = OLD_WORDS.search(report)
    assert bad is None, (bad.group(0), report[max(bad.start() - 200, 0):bad.end() + 200])


@pytest.fixture(scope="module")
def blown_up():
    """The UR5e-like arm without armature at the nominal gains (c dt / m = 2.3 on the last
    wrist at 1 kHz), built anyway: its closed loop diverges within ~60 steps."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        robot = es.load_robot(str(own_arms.DATA / "ur5e_like.urdf"), tool_frame="tool0", home=own_arms.UR5E_HOME)
        nominal = dict(rot_damping=default_rot_damping(robot, DEFAULTS.rot_stiffness), joint_damping=0.1)
        ctrl = CartesianESController(robot, spring(), strict=False, **nominal)
    return verify.certify_controller(ctrl, budget="quick", checks=("discrete_time", "free_motion_convergence"))


def test_a_diverging_closed_loop_is_reported_as_a_blow_up_with_its_numbers(blown_up):
    """The failure says "diverged after N control steps at 1000 Hz" and names the wrist
    joint, its effective inertia, the damping and c dt / m; no "(units? deg?)", no
    "1.80e+308"; the margins are finite and small; details flag the divergence; the rate
    scan labels its analytic estimates as estimates. Fails when a diverged run is an
    ERROR (the controller's state check quoted) or a -max-float margin again."""
    cert = blown_up
    assert not cert.ok and cert.failed == ["discrete_time"]  # a failed diagnostic reports, does not decide
    text = cert.format()
    assert "units? deg?" not in text and "e+308" not in text and "ERROR" not in text
    for name in ("discrete_time", "free_motion_convergence"):
        r = cert.checks[name]
        assert r.status == "FAILED" and not r.raised, r.message
        assert math.isfinite(r.margin) and -1e6 < r.margin < 0, (name, r.margin)
        div = r.details["diverged"]
        assert 0 < div["steps"] < 1000 and div["rate"] == 1000.0
        assert div["sampled_data"]["joint"] == "joint6" and div["sampled_data"]["c_dt_over_m"] > 2.0
        assert re.search(r"the closed loop diverged after \d+ control steps at 1000 Hz", r.message), r.message
        for word in ("'joint6'", "effective inertia 0.000292 kg m^2", "sees damping", "c dt / m = 2.28",
                     "needs rate >="):
            assert word in r.message, (word, r.message)
        assert f"diverged after {div['steps']} steps at 1000 Hz" in r.summary()
    scan = cert.checks["discrete_time"].details["scan"]
    assert all(math.isfinite(m) and m > -1e6 for m in scan["margins_J"]), scan["margins_J"]
    assert "analytic estimates only" in text and "the simulation decides" in text
    assert "the simulated rates decide" in cert.checks["discrete_time"].message
    assert "sampled-data condition at 1000 Hz (joint space, every gain): b + a / 2 = 2.29" in text
    raw = cert.to_json()
    assert "inf" not in raw.replace("info", "") and "e+308" not in raw
    back = verify.ControllerCertificate.from_dict(json.loads(raw))
    assert back.checks["discrete_time"].summary() == cert.checks["discrete_time"].summary()
    _assert_one_vocabulary(text)


@pytest.fixture(scope="module")
def not_applicable():
    """A YuMi controller without rate limits or tank (set_goal jumps, no torque limits): the
    moving-goal checks do not apply."""

    return verify.certify_controller(spring(), "yumi_right", budget="quick",
                                     controller_kwargs={"options": {"rate_limits": False}},
                                     checks=("gravity_compensation", "tank_ledger", "tank_nonnegative",
                                             "goal_speed_limit"))


def test_checks_that_do_not_apply_read_NA(not_applicable):
    """tank_ledger, tank_nonnegative and goal_speed_limit on a controller without a tank
    or goal speed limit are N/A (line, message, round trip), count as passed, never as
    proved. Fails when N/A shows as PASS/PASSED again."""
    cert = not_applicable
    assert cert.ok and not cert.proved
    text = cert.format()
    for name in ("tank_ledger", "tank_nonnegative", "goal_speed_limit"):
        r = cert.checks[name]
        assert r.status == "N/A" and r.passed and not r.applicable
        assert r.summary().startswith(f"N/A     {name}"), r.summary()
        assert r.report_message().startswith("N/A: "), r.report_message()
        back = verify.ControllerCertificate.from_dict(json.loads(cert.to_json())).checks[name]
        assert back.status == "N/A"
    assert cert.checks["gravity_compensation"].status == "PROVED"
    assert re.search(r"^    N/A     tank_ledger ", text, re.M) and "N/A: set_goal jumps" in text
    assert "Controller certificate: PASSED (searched and simulated)" in text
    _assert_one_vocabulary(text)


def test_the_default_controller_checks_its_goal_speed_limit():
    """The default controller (rate-limited goals, no tank): goal_speed_limit is checked
    and PASSES; tank_ledger and tank_nonnegative are N/A because there is no tank."""
    cert = verify.certify_controller(spring(), "yumi_right", budget="quick",
                                     checks=("tank_ledger", "tank_nonnegative", "goal_speed_limit"))
    assert cert.ok
    assert cert.checks["goal_speed_limit"].status == "PASSED" and cert.checks["goal_speed_limit"].applicable
    for name in ("tank_ledger", "tank_nonnegative"):
        assert cert.checks[name].status == "N/A" and "no tank" in cert.checks[name].report_message()


def test_policy_report_uses_the_one_vocabulary():
    """A policy certificate (a PROVED stock policy and a FAILED, ERROR-free black box):
    every check line starts with a status word, and no PASS/OK/ok/FAIL/ERR/diag remains.
    Fails when a summary prints the old "PASS"/"FAIL" words or facts print "ok"."""
    cert = verify.certify(spring(), budget="quick", checks=("convexity", "minimum_at_goal"))
    assert cert.proved and all(c.status == "PROVED" for c in cert.checks.values())
    text = cert.format(verbose=True)
    assert "PROVED  convexity" in text and "structure" in text
    _assert_one_vocabulary(text)

    class Searched:  # a black box: its conditions are searched, never proved
        dim = 3

        def __init__(self):
            self.inner = spring()

        def __getattr__(self, name):
            return getattr(self.inner, name)

    cert = verify.certify(Searched(), budget="quick", checks=("convexity", "minimum_at_goal"))
    assert cert.ok and not cert.proved
    text = cert.format(verbose=True)
    assert re.search(r"^    PASSED  convexity +searched ", text, re.M), text
    _assert_one_vocabulary(text)


def _masked(text: str) -> str:
    return re.sub(r"\d+\.\d+ s", "T s", text)


def test_progress_lines_go_to_stderr_and_leave_stdout_unchanged(tmp_path, capsys):
    """``python -m verify P``: one line on stderr as each check starts and ends (name,
    status, seconds); stdout carries none of them and equals the --quiet run's (timings
    masked); --quiet prints nothing on stderr. Fails when progress goes to stdout."""
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(spring(), ckpt)
    assert main([str(ckpt), "--budget", "quick"]) == 0
    out, err = capsys.readouterr()
    assert main([str(ckpt), "--budget", "quick", "--quiet"]) == 0
    quiet_out, quiet_err = capsys.readouterr()
    assert quiet_err == "" and "verify: policy" not in out
    assert _masked(out) == _masked(quiet_out)
    lines = err.splitlines()
    for i, name in enumerate(verify.CHECK_NAMES, 1):
        n = len(verify.CHECK_NAMES)
        assert any(ln.startswith(f"verify: policy {i}/{n} {name} ...") for ln in lines), (name, err)
        assert any(re.match(rf"verify: policy {i}/{n} {name} searched: PASSED in \d+\.\d s \(\d+\.\d s elapsed\)$", ln)
                   for ln in lines), (name, err)


@pytest.mark.slow
def test_require_proof_with_a_robot_passes_on_a_proved_policy(tmp_path, capsys):
    """``--require-proof --robot yumi_right`` on a stock policy whose conditions are all
    PROVED and whose controller passes (searched and simulated): exit 0, controller
    progress lines on stderr. A black-box-only proof is not asked of the controller. Fails
    when --require-proof asks the simulated controller conditions to be proved (it could
    never pass)."""
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(spring(), ckpt)
    code = main([str(ckpt), "--robot", "yumi_right", "--budget", "quick", "--require-proof"])
    out, err = capsys.readouterr()
    assert code == 0, out[-3000:] + err[-3000:]
    assert "--require-proof" not in err
    assert "result: PASSED (policy PROVED; controller conditions searched/simulated" in out
    n = len(verify.CONTROLLER_CHECK_NAMES)
    assert re.search(rf"^verify: controller {n}/{n} \w+ (PASSED|PROVED|N/A) in ", err, re.M), err
    assert "verify: controller" not in out


@pytest.mark.slow
def test_the_yumi_gate_passes_the_verifier_progress_on_to_stderr(tmp_path, capsys):
    """The deployment gate certifies in its own process: the verifier's progress lines
    reach stderr while it runs ("certifying: verify: ..."), stdout keeps only the gate's
    result line. Fails when the gate captures them silently until the end again."""
    from es_impedance.egm.certificate_gate import certificate_gate

    ckpt = tmp_path / "p.safetensors"
    es.save_policy(spring(), ckpt)
    spec = es.ControllerSpec(robot="yumi_right", rate=500.0)
    assert certificate_gate(str(ckpt), spec, "quick", False)
    out, err = capsys.readouterr()
    assert "certificate: ok (quick budget" in out and "verify:" not in out
    n = len(verify.CONTROLLER_CHECK_NAMES)
    assert re.search(r"^certifying: verify: policy 1/\d+ \w+ \.\.\. ", err, re.M), err
    assert re.search(rf"^certifying: verify: controller {n}/{n} \w+ ", err, re.M), err
