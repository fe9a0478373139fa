"""certify(): catches every broken fixture naming the violated check, passes correctly
built policies (no false alarms over hypothesis-generated architectures and parameter
values), and its certificates are JSON round-trippable and reproducible."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import broken_policies as bp
import es_impedance as es
import verify
from verify import strategies as vst

_CACHE: dict = {}
# The default budget for every check except the (slow) passivity simulations, which get
# fewer examples here to keep the suite fast; test_properties covers the ledger itself.
FIXTURE_BUDGET = verify.BUDGETS["default"].replace(passivity=10, ledger=1, trajectories=4)


def certified(fixture):
    """certify() of a fresh fixture policy, once per fixture."""
    if fixture not in _CACHE:
        _CACHE[fixture] = verify.certify(fixture(), budget=FIXTURE_BUDGET)
    return _CACHE[fixture]


# ----------------------------------------------------------------------------- broken fixtures
@pytest.mark.parametrize("fixture, check", list(bp.BROKEN.items()), ids=[f.__name__ for f in bp.BROKEN])
def test_certify_fails_each_broken_fixture_naming_the_check(fixture, check):
    cert = certified(fixture)
    assert not cert.ok
    assert check in cert.failed
    result = cert.checks[check]
    assert not result.passed and result.message.startswith("FAILED")
    assert result.counterexample is not None
    assert check in cert.format() and "FAIL" in cert.format()


@pytest.mark.parametrize(
    "fixture, check, fact",
    [
        (bp.negative_z_weight, "convexity", "z_weights_nonnegative"),
        (bp.square_activation, "convexity", "activation_declared_icnn"),
        (bp.uncentred_biases, "minimum_at_goal", "centring_consistent"),
        (bp.semidefinite_damping, "damping_positive_definite", "damping_d_min_positive"),
    ],
    ids=["negative_z_weight", "square_activation", "uncentred_biases", "semidefinite_damping"],
)
def test_structural_failures_fail_their_check_with_the_reason_and_behaviour_agrees(fixture, check, fact):
    cert = certified(fixture)
    facts = {f["name"]: f for f in cert.structural["facts"]}
    assert not facts[fact]["ok"] and facts[fact]["check"] == check
    result = cert.checks[check]
    assert any(fact in reason for reason in result.details["failure_reasons"])
    assert fact in result.message
    # behavioural evidence on its own, not only the structural flag
    assert result.margin < 0


def test_behavioural_only_fixtures_pass_structurally():
    for fixture in (bp.indefinite_damping_at_speed, bp.non_gradient_action):
        cert = certified(fixture)
        assert cert.structural["ok"]
    assert certified(bp.indefinite_damping_at_speed).checks["damping_positive_definite"].counterexample["|v|"] > 2e3
    assert "passivity" in certified(bp.non_gradient_action).failed  # it injects energy


def test_pending_policy_is_rejected_with_the_reason():
    pi = es.ESPolicy(2, (4,), (4,), icnn_bias=True, recenter="manual")
    cert = verify.certify(pi, budget="quick")
    assert not cert.ok and "minimum_at_goal" in cert.failed
    assert "pending" in cert.checks["minimum_at_goal"].message
    assert "NotCenteredError" in cert.checks["action_structure"].message


# ----------------------------------------------------------------------------- correct policies
def test_default_paper_sized_policy_passes_with_default_budget():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    t0 = time.perf_counter()
    cert = verify.certify(pi)
    print(f"\ncertify(ESPolicy(3, (24, 24), (12, 12))) default budget: {time.perf_counter() - t0:.2f} s")
    assert cert.ok, cert.format()
    assert set(cert.checks) == set(verify.CHECK_NAMES)
    assert cert.structural["ok"] and all(m >= 0 for m in cert.margins.values())


def test_hand_written_policy_passes_without_structural_facts():
    cert = verify.certify(bp.spring_damper())
    assert cert.ok, cert.format()
    assert cert.structural is None and "search evidence only" in str(cert)
    # a black box that passes is searched, never proved
    assert not cert.proved and {c.evidence for c in cert.checks.values()} == {"search"}
    assert cert.status_line().startswith("PASSED (searched: ") and "|x| <= 1.5 m" in cert.status_line()


@settings(max_examples=10, suppress_health_check=[HealthCheck.nested_given, HealthCheck.too_slow])
@given(vst.es_policies(dims=(1, 3), icnn_widths=(1, 10), damping_widths=(1, 6), biased=None,
                       activation_names=("smooth_relu", "softplus")), st.integers(0, 1000))
def test_certify_passes_every_correctly_built_policy(pi, seed):
    cert = verify.certify(pi, seed=seed, budget="quick")
    assert cert.ok, cert.format()


def test_certify_never_changes_the_policy():
    pi = es.ESPolicy(2, (6,), (4,), icnn_bias=True, seed=4, recenter="manual")
    theta = pi.get_params()
    theta[: pi.potential_net.num_params] += 0.1
    pi.set_params(theta)
    pi.recenter()
    before = (pi.get_params(), pi.centering.offset.copy(), pi.centering.value, pi.centering.status)
    verify.certify(pi, budget="quick")
    after = (pi.get_params(), pi.centering.offset, pi.centering.value, pi.centering.status)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
    assert before[2:] == after[2:]


# ----------------------------------------------------------------------------- serialisation
def test_certificate_json_round_trip_and_strict_json():
    cert = certified(bp.semidefinite_damping)
    text = cert.to_json()
    data = json.loads(text)  # strict JSON: no NaN / Infinity tokens
    assert "NaN" not in text and "Infinity" not in text
    assert data["ok"] is False and data["worst_counterexample"]["check"] in cert.failed
    again = verify.Certificate.from_json(text)
    assert again == cert
    assert again.to_json() == text


def test_certificate_is_reproducible_for_a_seed():
    pi = es.ESPolicy(2, (6, 6), (4,), seed=1)
    a = verify.certify(pi, seed=7, budget="quick").to_dict(include_timings=False)
    b = verify.certify(pi, seed=7, budget="quick").to_dict(include_timings=False)
    c = verify.certify(pi, seed=8, budget="quick").to_dict(include_timings=False)
    assert a == b
    assert a["checks"]["convexity"]["counterexample"] != c["checks"]["convexity"]["counterexample"]


def test_certificate_text_names_every_check():
    text = str(certified(bp.non_gradient_action))
    for name in verify.CHECK_NAMES:
        assert name in text
    assert "FAILED" in text and "worst counterexample" in text


def test_certify_validates_its_arguments():
    pi = bp.spring_damper()
    with pytest.raises(ValueError, match="budget"):
        verify.certify(pi, budget="huge")
    with pytest.raises(ValueError, match="checks"):
        verify.certify(pi, checks=("convexity", "stability"))
    with pytest.raises(ValueError, match="length_scale"):
        verify.certify(pi, length_scale=0.0)
    cert = verify.certify(pi, checks=("convexity",), budget="quick")
    assert list(cert.checks) == ["convexity"] and cert.ok


def test_object_without_the_protocol_is_a_type_error_naming_the_missing_attributes():
    with pytest.raises(TypeError, match="missing attributes: dim, potential, potential_grad, damping, action"):
        verify.certify(object(), budget="quick")

    class Half:
        dim = 2

        def potential(self, x):
            return x[..., 0]

    with pytest.raises(TypeError, match="missing attributes: potential_grad, damping, action"):
        verify.certify(Half(), budget="quick")


def test_policy_with_the_protocol_that_raises_fails_every_check():
    class Broken:
        dim = "two"
        potential = potential_grad = damping = action = staticmethod(lambda *a: None)

    cert = verify.certify(Broken(), budget="quick")
    assert not cert.ok and set(cert.failed) == set(verify.CHECK_NAMES)
    assert "policy.dim" in cert.checks["convexity"].message


def test_certify_loads_a_policy_file_given_its_path(tmp_path):
    path = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(2, (6,), (4,), seed=0), path)
    cert = verify.certify(str(path), budget="quick")
    assert cert.ok and cert.proved and cert.policy["type"] == "ESPolicy"
    assert cert.policy_sha256 == verify.file_sha256(path) and len(cert.policy_sha256) == 64
    with pytest.raises(es.PolicyFileError):
        verify.certify(tmp_path / "missing.safetensors")
