"""Certificates you can trust: evidence (proof vs search), the stated domain, the domain
falsifier (local violations, C^1) and no false alarms on correct policies."""

from __future__ import annotations


import numpy as np
import pytest

import broken_policies as bp
import es_impedance as es
import verify
from networks import softplus_policy
from verify import falsifier

_CACHE: dict = {}
DEFAULT = verify.BUDGETS["default"]
#: the new searches only (the rest of certify is covered by test_certificate)
FALSIFIED = ("convexity", "gradient_continuity")


# the default budget for every check except the (slow, unrelated) passivity simulations
FIXTURE_BUDGET = DEFAULT.replace(passivity=10, ledger=1, trajectories=4)


def certified(fixture):
    if fixture not in _CACHE:
        _CACHE[fixture] = verify.certify(fixture(), budget=FIXTURE_BUDGET)
    return _CACHE[fixture]


class BlackBox:
    """The duck-typed protocol around any policy (hides that it is an ESPolicy). It keeps
    the optional ``centering`` (offset, value) of the protocol: the rounding scale of a
    re-centred potential V(x) = Psi(x + x*) - Psi(x*)."""

    def __init__(self, inner):
        self._p = inner
        self.dim = inner.dim
        if getattr(inner, "needs_centering", False):
            self.centering = inner.centering

    def potential(self, x):
        return self._p.potential(x)

    def potential_grad(self, x):
        return self._p.potential_grad(x)

    def damping(self, v):
        return self._p.damping(v)

    def action(self, x, v):
        return self._p.action(x, v)


# ----------------------------------------------------------------------------- local violations
@pytest.mark.parametrize("fixture, check", list(bp.LOCAL_BROKEN.items()), ids=[f.__name__ for f in bp.LOCAL_BROKEN])
def test_local_violations_fail_the_expected_check_at_the_default_budget(fixture, check):
    cert = certified(fixture)
    assert not cert.ok and check in cert.failed, cert.format()
    res = cert.checks[check]
    assert res.margin < 0 and res.message.startswith("FAILED") and res.evidence == "search"
    others = [n for n in cert.failed if n != check]
    assert others == [], f"only {check} may fail: {others}"
    assert "FAILED" in cert.status_line() and check in cert.status_line()


@pytest.mark.parametrize("fixture", [bp.near_dimple, bp.far_dimple], ids=["near", "far"])
def test_the_dimple_counterexample_lies_in_the_dimple(fixture):
    pol = fixture()
    ce = certified(fixture).checks["convexity"].counterexample
    assert ce["criterion"] == "domain_curvature" and ce["curvature_N_per_m"] < 0
    x = np.asarray(ce["x"])
    assert np.linalg.norm(x - pol.c) < pol.r  # refined into the non-convex rim
    assert np.linalg.norm(x) <= certified(fixture).domain["workspace_m"]


@pytest.mark.parametrize("fixture", [bp.near_dimple, bp.far_dimple], ids=["near", "far"])
def test_without_the_domain_search_the_dimples_pass(fixture):
    """The guard: the hypothesis searches alone miss both dimples, so the failure above is
    the new search's finding (set the covering to 0 and the test above fails)."""
    cert = verify.certify(fixture(), budget=DEFAULT.replace(cover=0), checks=("convexity",))
    assert cert.ok, cert.format()


def test_the_covering_alone_is_not_enough_for_the_near_dimple_the_refinement_finds_it():
    pol = bp.near_dimple()
    rng = np.random.default_rng(verify.check_seed(0, "convexity:domain"))
    cover_only = falsifier.falsify_curvature(pol.potential, 3, 1.5, DEFAULT.cover, 0, 0, rng)
    rng = np.random.default_rng(verify.check_seed(0, "convexity:domain"))
    refined = falsifier.falsify_curvature(pol.potential, 3, 1.5, DEFAULT.cover, DEFAULT.refine, DEFAULT.refine_steps, rng)
    assert refined["margin"] < 0 and refined["counterexample"]["phase"] == "refine"
    assert refined["margin"] < cover_only["margin"]


def test_plain_relu_fails_structurally_and_behaviourally_smooth_ones_pass():
    relu = certified(bp.plain_relu_icnn)
    facts = {f["name"]: f for f in relu.structural["facts"]}
    assert not facts["activation_c1"]["ok"] and facts["activation_c1"]["required"]
    res = relu.checks["gradient_continuity"]
    assert res.details["sub_margins"]["gradient_jump"] < 0  # the search found the jump itself
    ce = res.counterexample
    assert ce["segment_m"] < 1e-9 and ce["gradient_change_N"] > 0.1 * ce["initial_gradient_change_N"]
    # as a black box (no structural facts) the search alone fails it
    bb = verify.certify(BlackBox(bp.plain_relu_icnn()), checks=("gradient_continuity",))
    assert not bb.ok and bb.checks["gradient_continuity"].margin < 0
    for smooth in (es.ESPolicy(3, (24, 24), (12, 12), seed=0), softplus_policy(3, hidden=(24, 24))):
        c = verify.certify(BlackBox(smooth), checks=("gradient_continuity",))
        assert c.ok and c.checks["gradient_continuity"].margin > 0.5, c.format()


# ----------------------------------------------------------------------------- no false alarms
CORRECT = {
    "stiff": lambda: es.ESPolicy(3, (24, 24), (12, 12), seed=1, eta_init=2000.0, eta_bounds=(1e-3, 1e4)),
    "soft": lambda: es.ESPolicy(3, (24, 24), (12, 12), seed=2, eta_init=1e-3, eta_bounds=(1e-4, 1e4)),
    "biased_recentred": lambda: es.ESPolicy(3, (16, 16), (8,), icnn_bias=True, seed=3),
    "softplus": lambda: softplus_policy(3, seed=1),
    **{f"dim{d}": (lambda d=d: es.ESPolicy(d, (16, 16), (8,), seed=10 + d)) for d in range(1, 7)},
}


@pytest.mark.parametrize("name", sorted(CORRECT))
def test_correct_policies_pass_the_domain_searches_at_the_default_budget(name):
    pol = CORRECT[name]()
    cert = verify.certify(pol, checks=FALSIFIED, seed=5)
    assert cert.ok and cert.proved, cert.format()
    blind = verify.certify(BlackBox(pol), checks=FALSIFIED, seed=6)
    assert blind.ok and not blind.proved, blind.format()


# ----------------------------------------------------------------------------- evidence
def test_an_esp_policy_is_proved_and_a_black_box_that_passes_is_searched():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    cert = verify.certify(pi, budget="quick")
    assert cert.ok and cert.proved and cert.status_line() == "PROVED"
    assert {c.evidence for c in cert.checks.values()} == {"proof"}
    assert all("stock_structure" in c.details["proof"] for c in cert.checks.values())
    sd = verify.certify(bp.spring_damper(3), budget="quick")
    assert sd.ok and not sd.proved
    line = sd.status_line()
    assert line.startswith(f"PASSED (searched: {sd.evaluations} evaluations over |x| <= 1.5 m, |v| <= 1e+04 m/s, seed 0")
    assert sd.evaluations > 10_000


def test_a_subclass_that_changes_the_law_is_not_proved_even_where_it_passes():
    cert = verify.certify(bp.non_gradient_action(), budget="quick")
    assert not cert.ok and not cert.proved
    facts = {f["name"]: f for f in cert.structural["facts"]}
    assert not facts["stock_structure"]["ok"] and not facts["stock_structure"]["required"]
    assert all(c.evidence == "search" for c in cert.checks.values())


def test_proved_needs_every_condition_proved_not_some():
    """A stock ESPolicy with a user activation (the smooth ReLU under another name): every
    check passes, the two that do not rest on the activation are proved from structure, the
    rest only searched (not a built-in activation), so the certificate passes and is NOT proved,
    also after a JSON round trip. Fails when ``proved`` means "any condition proved"."""
    cert = verify.certify(bp.user_activation_policy(), budget="quick")
    evidence = {name: c.evidence for name, c in cert.checks.items()}
    assert cert.ok and all(c.passed for c in cert.checks.values()), cert.format()
    assert evidence["convexity"] == evidence["gradient_continuity"] == "search", evidence
    proved = {name for name, e in evidence.items() if e == "proof"}
    # some are proved: those that do not rest on the activation's declarations (a user
    # activation's declarations are not the registered mathematics)
    assert proved == {"damping_positive_definite", "action_structure"}, evidence
    assert not cert.proved
    assert not verify.Certificate.from_dict(cert.to_dict()).proved


def test_a_structural_failure_withdraws_the_proof():
    cert = verify.certify(bp.negative_z_weight(), budget="quick")
    assert cert.checks["convexity"].evidence == "search" and not cert.checks["convexity"].passed
    assert not cert.proved


# ----------------------------------------------------------------------------- domain
def test_the_stated_domain_bounds_the_search_and_is_in_the_json():
    pol = bp.far_dimple()  # 1.2 m away: outside a 0.5 m workspace
    cert = verify.certify(pol, workspace=0.5, max_speed=2.0, checks=FALSIFIED)
    assert cert.ok  # the violation lies outside the stated domain
    assert cert.domain == {"workspace_m": 0.5, "max_speed_m_per_s": 2.0, "source": "given"}
    assert "|x| <= 0.5 m, |v| <= 2 m/s" in cert.status_line()
    assert verify.Certificate.from_dict(cert.to_dict()).to_dict() == cert.to_dict()
    for bad in ({"workspace": 0.0}, {"workspace": float("nan")}, {"max_speed": -1.0}, {"workspace": "1"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            verify.certify(pol, **bad)


def test_robot_sets_the_workspace_to_the_arms_reach():
    robot = es.load_robot("yumi_right")
    reach = verify.arm_reach(robot)
    rng = np.random.default_rng(0)
    P = np.array([robot.forward_kinematics(rng.uniform(robot.lower, robot.upper))[0] for _ in range(400)])
    spread = max(np.linalg.norm(P - p, axis=1).max() for p in P)
    assert spread <= reach <= 2.0  # a bound on every error between reachable tool positions
    cert = verify.certify(bp.spring_damper(3), robot="yumi_right", checks=("gradient_continuity",))
    assert cert.domain["workspace_m"] == pytest.approx(reach) and "yumi_right" in cert.domain["source"]


# ----------------------------------------------------------------------------- core
def test_seeds_come_from_check_names_and_budgets_from_named_fields():
    seeds = {verify.check_seed(0, n) for n in verify.CHECK_NAMES}
    assert len(seeds) == len(verify.CHECK_NAMES)
    assert verify.check_seed(0, "convexity") != verify.check_seed(1, "convexity")
    with pytest.raises(TypeError):
        verify.Budget(8, 6, 6)  # named fields only
    with pytest.raises(ValueError, match="Budget.cover"):
        verify.Budget(cover=-1)


