"""The soundness of the checks themselves: passivity is the inequality (not only
the power identity), every search states its coverage and a local falsifier climbs each
condition's residual, the discrete-time rate scan uses several perturbed starts per rate
(any rate accepted), and the four false alarms are gone.

Why one module of this length: one test per soundness property of the checks, over the same
broken fixtures."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import broken_policies as bp
import es_impedance as es
import verify
from es_impedance.control.controller import CartesianESController
from verify import falsifier, search_coverage as cov
from verify.__main__ import main as verify_main
from verify.controller import certify_controller, check_discrete_time, perturbed_starts

DEFAULT = verify.BUDGETS["default"]
#: the default budget with short passivity simulations (the ledger is not what these test)
FAST_LEDGER = DEFAULT.replace(passivity=10, ledger=1, trajectories=4)
_CACHE: dict = {}


def certified(fixture, checks=None, budget=DEFAULT):
    key = (fixture, checks, budget)
    if key not in _CACHE:
        _CACHE[key] = verify.certify(fixture(), budget=budget, checks=checks)
    return _CACHE[key]


# ============================================================================ 5: passivity is the inequality
def test_negative_damping_in_a_cone_fails_passivity_though_the_identity_holds():
    cert = certified(bp.damping_cone, ("passivity",), FAST_LEDGER)
    res = cert.checks["passivity"]
    assert not res.passed and not cert.ok, cert.format()
    sub = res.details["sub_margins"]
    assert sub["power_identity"] >= 0  # dV/dt = v.f - v.D.v holds: the law is consistent
    assert sub["power_inequality"] < -0.1 and sub["dissipation_nonnegative"] < 0  # but dV/dt > v.f
    assert sub["domain_power_inequality"] < 0
    ce = res.counterexample
    pol = bp.damping_cone()
    v = np.asarray(ce["v"])
    assert math.degrees(math.acos(v @ pol.axis / np.linalg.norm(v))) <= pol.half_angle_deg  # inside the cone


def test_the_pointwise_inequality_alone_fails_the_cone_without_the_domain_search():
    """The hypothesis search's new criteria (not only the falsifier) see the 30 deg cone."""
    r = verify.check_passivity(bp.damping_cone(), examples=10, ledger_examples=0)
    assert not r.passed
    assert r.details["sub_margins"]["power_identity"] >= 0
    assert r.details["sub_margins"]["power_inequality"] < -0.1
    assert r.details["worst_criterion"] in ("power_inequality", "dissipation_nonnegative")


def test_the_ledger_inequality_sees_negative_dissipation_that_the_ledger_identity_counts_away():
    r = verify.check_passivity(bp.NegativeDampingCone(60.0), examples=0, ledger_examples=2, trajectories=4)
    sub = r.details["sub_margins"]
    assert sub["ledger"] >= 0  # H(t) - H(0) + W(t) = 0: W counts the negative v.D.v as "dissipated"
    assert sub["ledger_inequality"] < -1e-3 and not r.passed
    ce = r.counterexample
    assert ce["criterion"] == "ledger_inequality" and ce["policy_dissipation"] < 0
    assert ce["stored_plus_environment_dissipation_gain"] > ce["integration_error_bound"]


def test_correct_policies_keep_positive_inequality_margins():
    for pol in (es.ESPolicy(3, (24, 24), (12, 12), seed=0), bp.spring_damper(3)):
        r = verify.check_passivity(pol, examples=6, ledger_examples=1, trajectories=4)
        assert r.passed, r.message
        sub = r.details["sub_margins"]
        assert sub["power_inequality"] > 0 and sub["dissipation_nonnegative"] > 0 and sub["ledger_inequality"] > 0


# ============================================================================ 6: coverage
def test_every_searched_check_states_its_coverage_in_plain_json_and_in_the_report():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    cert = verify.certify(pi, budget="quick")
    b = verify.BUDGETS["quick"]
    assert cert.proved
    samples = {"convexity": b.cover, "minimum_at_goal": b.cover_minimum, "damping_positive_definite": b.cover_damping,
               "action_structure": b.cover_action, "passivity": b.cover_passivity}
    for name, c in cert.checks.items():
        cv = c.details["coverage"]
        assert json.loads(json.dumps(cv, allow_nan=False)) == cv
        assert isinstance(cv["statement"], str) and "95 %" in cv["statement"], name
        assert c.coverage_statement() == cv["statement"]
        assert f"coverage: {cv['statement']}" in cert.format()
        if name in samples:
            first = cv["parts"][0]
            assert first["samples"] == samples[name] and first["uniform"] == samples[name] // 2
            assert first["volume_fraction_95"] == pytest.approx(1 - 0.05 ** (1 / (samples[name] // 2)))
            radius = cert.domain["max_speed_m_per_s"] if name == "damping_positive_definite" else cert.domain["workspace_m"]
            assert first["radius"] == radius
    seg = cert.checks["gradient_continuity"].details["coverage"]["parts"][0]
    assert seg["segments"] == b.continuity and seg["sphere_radius_95"] > 0
    back = verify.Certificate.from_dict(cert.to_dict())
    assert back.to_dict() == cert.to_dict()


def test_the_coverage_probabilities_agree_with_monte_carlo():
    rng = np.random.default_rng(0)
    mix = cov.BallMixture(3, 1.5)
    X = mix.sample(rng, 2_000_000)
    half = 1_000_000
    for r, d in ((0.06, 0.3), (0.2, 1.2), (0.02, 0.05), (0.3, 0.1)):
        centre = np.array([d, 0.0, 0.0])
        inside = np.linalg.norm(X - centre, axis=1) <= r
        n = 2000
        mc = 1 - (1 - inside[:half].mean()) ** (n // 2) * (1 - inside[half:].mean()) ** (n // 2)
        assert cov.ball_hit_probability(mix, n, r, [d])[0] == pytest.approx(mc, abs=0.02)
    # the radius stated for 95 % is where the probability crosses 95 %
    r95 = cov.ball_radius_95(mix, 24000, 0.3)
    worst = cov.ball_hit_probability(mix, 24000, r95, np.linspace(0, 0.3, 16)).min()
    assert 0.95 <= worst and cov.ball_hit_probability(mix, 24000, 0.9 * r95, [0.3])[0] < 0.95
    theta = cov.cone_half_angle_95(3, 65536)
    assert (1 - math.cos(theta)) / 2 == pytest.approx(cov.fraction_95(65536), rel=1e-6)


def test_the_jump_surface_area_agrees_with_monte_carlo():
    """Crofton: n segments (uniform starts in the unit ball of R^3, uniform directions,
    length L) cross a surface of the stated 95 % area with probability 95 %. Measured on a
    flat disk of that area through the centre. Fails when the mean |cos| of a random
    direction is wrong (e.g. without its 1/sqrt(pi): the stated area is 1.8x too small and
    the disk is crossed with probability ~0.82)."""
    n, L, N = 1000, 0.05, 1_000_000
    area = cov.surface_area_95(3, 1.0, n, L)
    rho = math.sqrt(area / math.pi)
    assert rho < 0.9
    rng = np.random.default_rng(0)
    e = rng.standard_normal((N, 3))
    x0 = e / np.linalg.norm(e, axis=1, keepdims=True) * rng.uniform(0.0, 1.0, N)[:, None] ** (1.0 / 3.0)
    u = rng.standard_normal((N, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x1 = x0 + L * u
    crosses = x0[:, 2] * x1[:, 2] < 0
    s = x0[:, 2] / np.where(crosses, x0[:, 2] - x1[:, 2], 1.0)  # where the segment meets z = 0
    at = x0[:, :2] + s[:, None] * (x1[:, :2] - x0[:, :2])
    q = np.mean(crosses & (np.linalg.norm(at, axis=1) <= rho))
    assert 1.0 - (1.0 - q) ** n == pytest.approx(0.95, abs=0.015)


def test_the_one_dimensional_jump_statement_counts_only_uniform_starts():
    """In 1-D the segment statement gives the probability that a jump at any one point is
    crossed. Measured at a point far out (0.9 R), where the log-radial starts are sparse,
    with the mixture's own samples: it is at least the stated one. Fails when the
    statement counts the log-radial segments as if they were uniformly placed."""
    import re

    mix, n, L = cov.BallMixture(1, 1.0), 200, 0.01
    text = cov.segment_coverage(mix, n, L, (L, L), unit="m")["statement"]
    stated = float(re.search(r"crossed with probability >= ([0-9.eE+-]+) %", text).group(1)) / 100.0
    N = 2_000_000
    x0 = mix.sample(np.random.default_rng(0), N)[:, 0]
    x1 = x0 + L * np.where(np.random.default_rng(1).uniform(size=N) < 0.5, -1.0, 1.0)
    c = 0.9
    hit = (np.minimum(x0, x1) <= c) & (c <= np.maximum(x0, x1))
    n_u, n_l = mix.split(n)
    q_u, q_l = hit[:N // 2].mean(), hit[N // 2:].mean()
    measured = 1.0 - (1.0 - q_u) ** n_u * (1.0 - q_l) ** n_l
    assert 0.2 < stated <= measured + 0.02, (stated, measured)


def test_the_generic_falsifier_climbs_from_the_worst_samples_and_from_random_starts():
    """A narrow well (radius 2 mm, 0.4 m out) that the covering only grazes: the local
    search climbs into it from the covering's worst samples; with no refinement and no
    restarts the margin stays at the covering's."""
    centre = 0.4 * bp.generic_direction(3, 1)

    def objective(P):
        return np.linalg.norm(P - centre, axis=-1) / 0.05 - 0.04  # < 0 only within 2 mm

    mix = cov.BallMixture(3, 1.5)

    def project(P):
        return falsifier.clip_ball(P, 1.5)

    def step(P):
        return np.full_like(P, 0.05)

    plain = falsifier.falsify(objective, mix.sample, project, step, np.random.default_rng(3), cover=3000)
    climbed = falsifier.falsify(objective, mix.sample, project, step, np.random.default_rng(3), cover=3000,
                                refine=4, restarts=2, iterations=60)
    assert plain["margin"] > 0 and plain["phase"] == "cover"
    assert climbed["margin"] < 0 and climbed["phase"] in ("refine", "restart")
    assert climbed["refined"] == 4 and climbed["restarts"] == 2



def test_the_local_search_adapts_its_steps_and_converges_on_a_smooth_bowl():
    """The (1+lambda)-ES grows its step on success and shrinks it on failure: from four
    starts 0.62 m from the minimum of |P - c| with unit steps, 60 iterations end within
    0.1 mm of it (measured: <= 0.06 mm). Fails when the adaptation is reversed (success
    shrinks the step, failure grows it: the search stalls at up to 16 cm)."""
    c = np.array([0.3, -0.2, 0.5])

    def objective(P):
        return np.linalg.norm(P - c, axis=-1)

    P, m, evals = falsifier.local_search(objective, np.zeros((4, 3)), np.ones((4, 3)), lambda P: P,
                                         np.random.default_rng(0), 60)
    assert evals == 4 + 60 * 4 * 12
    assert np.all(m < 1e-4), m
    assert np.allclose(m, objective(P)) and np.all(np.linalg.norm(P - c, axis=-1) < 1e-4)

#: fixture -> (caught at the default budget?, the check)
SMALL_REGION_CAUGHT = {
    bp.curl_ball: True,
    bp.damping_cone_1deg: True,
    bp.small_dimple: False,
    bp.gradient_jump_sphere: False,
}


@pytest.mark.parametrize("fixture", list(bp.SMALL_REGION), ids=[f.__name__ for f in bp.SMALL_REGION])
def test_small_region_black_boxes_are_caught_or_the_coverage_says_they_can_be_missed(fixture):
    check = bp.SMALL_REGION[fixture]
    cert = certified(fixture, (check,))
    res = cert.checks[check]
    pol = fixture()
    if SMALL_REGION_CAUGHT[fixture]:
        assert not res.passed and res.margin < 0 and check in cert.failed, cert.format()
        assert res.details["worst_criterion"].startswith("domain_")  # found by the domain search
        if isinstance(pol, bp.CurlBall):
            assert np.linalg.norm(np.asarray(res.counterexample["x"]) - pol.c) < pol.r
            # consistent with the statement: a ball of 6 cm within 30 cm is inside the 95 % guarantee
            within = [b for b in res.details["coverage"]["parts"][0]["balls_95"] if b["within"] >= 0.3]
            assert within[0]["radius"] <= pol.r
        else:
            v = np.asarray(res.counterexample["v"])
            assert math.degrees(math.acos(v @ pol.axis / np.linalg.norm(v))) <= pol.half_angle_deg
            assert res.details["coverage"]["parts"][1]["cone_half_angle_95_deg"] <= pol.half_angle_deg
        return
    # not found at this budget: the certificate must say that a region this small can be missed
    assert res.passed, cert.format()
    part = res.details["coverage"]["parts"][0]
    if check == "gradient_continuity":
        assert part["sphere_radius_95"] > pol.r  # a 1 cm jump sphere is below what 95 % covers
        assert f"a sphere of radius >= {100 * part['sphere_radius_95']:.3g} cm" in res.details["coverage"]["statement"]
    else:
        dist = float(np.linalg.norm(pol.c))
        stated = min(b["radius"] for b in part["balls_95"] if b["within"] >= dist)
        assert stated > pol.r  # the 1 cm dimple 30 cm out is smaller than the ball guaranteed
        assert f">= {100 * stated:.3g} cm centred within 30 cm of the goal" in res.details["coverage"]["statement"]


@pytest.mark.parametrize("fixture, budget_field", [(bp.curl_ball, "cover_action")], ids=["curl_ball"])
def test_without_the_domain_search_the_small_regions_pass(fixture, budget_field):
    """The guard: the hypothesis search alone misses the curl ball (so its failure above is
    the domain search's finding). The 1 deg damping cone is left out: 3840 hypothesis
    velocities hit a cone that narrow with probability ~25 %, and which ones are drawn
    depends on the target phase's scores, whose last bits vary with numpy's SIMD paths
    from one process state to another."""
    check = bp.SMALL_REGION[fixture]
    cert = verify.certify(fixture(), budget=DEFAULT.replace(**{budget_field: 0}), checks=(check,))
    assert cert.ok, cert.format()


def test_a_curl_ball_fails_passivity_through_the_domain_search_of_the_power_inequality():
    cert = certified(bp.curl_ball, ("passivity",), FAST_LEDGER)
    res = cert.checks["passivity"]
    assert not res.passed and res.details["worst_criterion"] == "domain_power_inequality", cert.format()
    ce = res.counterexample
    pol = bp.curl_ball()
    assert np.linalg.norm(np.asarray(ce["x"]) - pol.c) < pol.r and ce["dV/dt - v.f"] > 0  # energy injected there
    blind = verify.certify(bp.curl_ball(), budget=FAST_LEDGER.replace(cover_passivity=0),
                           checks=("passivity",))
    assert blind.ok, blind.format()  # the hypothesis states and the ledgers miss the ball


def test_a_negative_pocket_fails_minimum_at_goal_through_the_domain_search():
    cert = certified(bp.negative_pocket, ("minimum_at_goal",))
    res = cert.checks["minimum_at_goal"]
    assert not res.passed and res.details["worst_criterion"] == "domain_positivity", cert.format()
    pol = bp.negative_pocket()
    assert res.counterexample["V(x)"] < 0 and np.linalg.norm(np.asarray(res.counterexample["x"]) - pol.c) < pol.r
    blind = verify.certify(bp.negative_pocket(), budget=DEFAULT.replace(cover_minimum=0),
                           checks=("minimum_at_goal",))
    assert blind.ok, blind.format()


def test_the_small_region_fixtures_are_what_they_claim():
    x = np.random.default_rng(0).standard_normal((64, 3)) * 0.5
    v = np.random.default_rng(1).standard_normal((64, 3))
    stock = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    curl = bp.curl_ball()
    far = x[np.linalg.norm(x - curl.c, axis=1) > curl.r]
    assert np.allclose(curl.action(far, v[:len(far)]), stock.action(far, v[:len(far)]), rtol=1e-12, atol=1e-12)
    assert not np.allclose(curl.action(curl.c + 0.02, v[:1]), stock.action(curl.c + 0.02, v[:1]))
    dimple = bp.small_dimple()
    e = (dimple.c / np.linalg.norm(dimple.c))
    a, h = dimple.c + math.sqrt(0.6) * dimple.r * e, 1e-4
    kappa = (dimple.potential(a + h * e) + dimple.potential(a - h * e) - 2 * dimple.potential(a)) / h ** 2
    assert kappa < 0 and float(dimple.potential(a)) > 0
    jump = bp.gradient_jump_sphere()
    e = bp.generic_direction(3, 2)
    inner, outer = jump.potential_grad(jump.c + (jump.r - 1e-9) * e), jump.potential_grad(jump.c + (jump.r + 1e-9) * e)
    assert np.linalg.norm(inner - outer) == pytest.approx(1.0, rel=1e-3)
    for c in (bp.damping_cone(), bp.damping_cone_1deg()):
        on, off = c.axis * 3.0, -c.axis * 3.0
        assert on @ c.damping(on) @ on < 0 < off @ c.damping(off) @ off
        tilt = np.cos(np.radians(1.05 * c.half_angle_deg))  # just outside the cone: dissipative
        w = tilt * c.axis + math.sqrt(1 - tilt ** 2) * np.cross(c.axis, bp.generic_direction(3, 4)) / np.linalg.norm(
            np.cross(c.axis, bp.generic_direction(3, 4)))
        assert w @ c.damping(w) @ w > 0
        assert np.abs(c.axis).min() > 0.1  # a generic direction, not an axis


# ============================================================================ 7: the rate scan
def _stiff_times_three() -> es.ESPolicy:
    """The issue's stiff policy: Psi's input weights Wx multiplied by 3 (certified
    stiffness about 3.2e4 N/m)."""
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0)
    theta = pi.get_params()
    for r in pi.parameter_table():
        if r["name"].startswith("potential.Wx"):
            theta[r["start"]:r["stop"]] *= 3.0
    pi.set_params(theta)
    return pi


@pytest.fixture(scope="module")
def stiff_controller():
    return CartesianESController(es.load_robot("yumi_right"), _stiff_times_three())


@pytest.mark.parametrize("rate", [20.0, 25.0])
def test_the_stiff_policy_fails_discrete_time_at_20_and_25_hz(stiff_controller, rate):
    pi = stiff_controller.policy
    assert verify.certified_bounds(pi).stiffness_max == pytest.approx(3.2e4, rel=0.05)
    cert = certify_controller(pi, rate=rate, checks=["discrete_time"], scan=False)
    res = cert.checks["discrete_time"]
    assert not cert.ok and not res.passed and res.margin < -1e-2, res.message
    n = DEFAULT.rate_starts
    assert n >= 3 and res.details["starts"] == n and f"worst of {n} perturbed starts" in res.message
    # the single sampling-stress start of before holds there: the perturbed starts find the break
    one = certify_controller(pi, rate=rate, checks=["discrete_time"], scan=False,
                             budget=DEFAULT.replace(rate_starts=1))
    assert one.ok, one.checks["discrete_time"].message
    # the same through the function, with its own seed
    assert not check_discrete_time(stiff_controller, rate=rate, scan=False).passed


@pytest.mark.slow
def test_rates_below_20_hz_are_scanned_and_reported_with_estimates():
    cert = certify_controller(_stiff_times_three(), rate=10.0, checks=["discrete_time"])
    res = cert.checks["discrete_time"]
    scan = res.details["scan"]
    assert scan["rates_hz"][0] == 10.0 and scan["stated_rate_hz"] == 10.0 and scan["min_rate_hz"] == 10.0
    assert not res.passed and res.margin == scan["stated_margin_J"] == scan["margins_J"][0]
    assert "certified-bound estimates" in res.message and "Colgate" in res.message
    assert all(r > 10.0 for r in scan["rates_hz"][1:])  # it looked upwards for a rate that holds
    assert f"rate scan ({DEFAULT.rate_starts} perturbed starts per rate, simulated)" in cert.format()


def test_a_soft_policy_holds_below_20_hz_and_the_scan_starts_at_the_stated_rate():
    robot = es.load_robot("yumi_right")
    c = CartesianESController(robot, es.ESPolicy(3, (8, 8), (4,), seed=0, d_min=5.0))
    res = check_discrete_time(c, rate=8.0, duration=0.6, starts=2)
    assert res.passed, res.message
    scan = res.details["scan"]
    assert scan["rates_hz"] == [8.0] and scan["lowest_holding_rate_hz"] == 8.0 and scan["breaking_rate_hz"] is None
    assert "simulated: lowest rate holding 8 Hz" in res.message


def test_the_perturbed_starts_are_seeded_and_differ():
    c = CartesianESController(es.load_robot("yumi_right"), es.ESPolicy(3, (8, 8), (4,), seed=0))
    a, b = perturbed_starts(c, seed=0, count=4), perturbed_starts(c, seed=0, count=4)
    assert [w for _, _, w in perturbed_starts(c, seed=0, count=3)] == [w for _, _, w in a[:3]]
    assert all(np.array_equal(x[1], y[1]) and np.array_equal(x[0], y[0]) for x, y in zip(a, b))
    speeds = [w["tool_speed_m_per_s"] for _, _, w in a]
    assert speeds == [0.2, 0.5, 0.3, 0.1] and a[2][2]["pose"] == "offset"
    assert len({tuple(np.round(qd, 12)) for _, qd, _ in a}) == 4


# ============================================================================ 8: false alarms
def test_a_tiny_d_min_is_no_false_alarm_and_semidefinite_damping_still_fails():
    cert = verify.certify(es.ESPolicy(3, (24, 24), (12, 12), seed=0, d_min=1e-12), checks=("damping_positive_definite",))
    assert cert.ok and cert.proved, cert.format()
    bad = verify.certify(bp.semidefinite_damping(), checks=("damping_positive_definite",), budget="quick")
    assert not bad.ok and bad.checks["damping_positive_definite"].margin < 0


def test_a_sharp_c1_activation_is_judged_against_its_lipschitz_bound():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0, smoothing=1e-14)
    cert = verify.certify(pi, checks=("gradient_continuity",))
    res = cert.checks["gradient_continuity"]
    assert cert.ok and cert.proved, cert.format()
    L = verify.checks_policy.certified_gradient_lipschitz(pi)
    assert L == pytest.approx(verify.certified_bounds(pi).stiffness_max) and L > 1e13
    assert res.details["falsifier"]["lipschitz_certified"] == L and "certified Lipschitz bound" in res.message
    # plain ReLU (not C^1) still fails, with or without a certified bound
    relu = verify.certify(bp.plain_relu_icnn(), checks=("gradient_continuity",))
    assert not relu.ok and relu.checks["gradient_continuity"].details["sub_margins"]["gradient_jump"] < 0


def test_a_huge_smoothing_does_not_overflow_the_activation_check():
    pi = es.ESPolicy(3, (24, 24), (12, 12), seed=0, smoothing=1e200)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning inside the check is a failure
        act = verify.check_activation(pi.potential_net.activation)
        cert = verify.certify(pi, budget="quick")
    assert act.passed, act.message
    assert cert.ok and cert.proved, cert.format()


@pytest.mark.parametrize("kwargs, name", [({"workspace": 1e-300}, "workspace"), ({"workspace": 1e13}, "workspace"),
                                          ({"max_speed": 1e-10}, "max_speed"), ({"max_speed": 1e300}, "max_speed")])
def test_degenerate_domains_are_refused(kwargs, name):
    with pytest.raises(es.InvalidInputError, match=f"{name}: expected a number in \\[1e-09, 1e\\+12\\]"):
        verify.certify(bp.spring_damper(3), **kwargs)
    with pytest.raises(ValueError, match=name):
        verify.Domain(**kwargs)


def test_the_cli_refuses_a_degenerate_workspace_with_exit_2(tmp_path, capsys):
    ckpt = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(3, (8, 8), (4,), seed=0), ckpt)
    assert verify_main([str(ckpt), "--workspace", "1e-300", "--budget", "quick"]) == 2
    captured = capsys.readouterr()
    assert "workspace: expected a number in [1e-09, 1e+12] m" in captured.err and "PROVED" not in captured.out
    assert verify_main([str(ckpt), "--max-speed", "1e-10", "--budget", "quick"]) == 2
    assert "max_speed" in capsys.readouterr().err
