"""Energy-shaping skills from demonstrations (es_impedance.learn.demonstrations):
derivatives, data, the batched torch models against the policies they stand for, the fit
(recovers a known policy; every fitted ES policy certifies PROVED), the metrics and the
``es-impedance fit-demos`` command.

Why one module of this length: it tests one package; its sections follow its modules and share fixtures."""

import glob
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import es_impedance as es
import verify
from es_impedance.cli import main as cli_main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import demonstrations as dm
from es_impedance.learn.baselines.nf import NFPolicy
from es_impedance.policy.torch_reference import TorchESPolicy

ROOT = Path(__file__).resolve().parent.parent
torch.set_num_threads(1)


# ------------------------------------------------------------------------------ derivatives
def test_finite_differences_exact_on_quadratic_paths_with_uneven_stamps():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.005, 0.02, 200))
    a, b, c = np.array([0.1, -0.2]), np.array([0.3, 0.05]), np.array([-0.7, 0.4])
    x = a + b * t[:, None] + c * t[:, None] ** 2
    vel, acc = dm.finite_differences(t, x, smoothing=0.03)
    np.testing.assert_allclose(vel, b + 2 * c * t[:, None], atol=1e-9)
    np.testing.assert_allclose(acc, np.broadcast_to(2 * c, acc.shape), atol=1e-8)


def test_finite_differences_of_a_sine_within_the_stated_smoothing_error():
    t = np.linspace(0.0, 2.0, 401)
    w = 2 * np.pi
    x = np.sin(w * t)[:, None]
    vel, acc = dm.finite_differences(t, x)  # smoothing: 2 sample intervals (10 ms)
    inner = slice(10, -10)
    np.testing.assert_allclose(vel[inner, 0], w * np.cos(w * t[inner]), atol=0.02 * w)
    np.testing.assert_allclose(acc[inner, 0], -w * w * np.sin(w * t[inner]), atol=0.03 * w * w)


@pytest.mark.parametrize("t, x, smoothing, message", [
    ([0.0, 0.1, 0.1, 0.3], np.zeros((4, 2)), None, "strictly increasing"),
    ([0.0, 0.1, 0.2, 0.3], np.zeros((3, 2)), None, "one row per time stamp"),
    ([0.0, 0.1, np.nan, 0.3], np.zeros((4, 2)), None, "finite"),
    ([0.0, 0.1, 0.2, 0.3], [[0, 0], [1, np.inf], [0, 0], [0, 0]], None, "finite"),
    ([0.0, 0.1, 0.2, 0.3], np.zeros((4, 2)), 0.01, "fewer than 3 samples"),
    ([0.0, 0.1, 0.2, 0.3], np.zeros((4, 2)), -1.0, "smoothing"),
    ([0.0, 0.1], np.zeros((2, 2)), None, "at least 3"),
    (["a", "b", "c"], np.zeros((3, 2)), None, "real numbers"),
])
def test_finite_differences_refuse_bad_input_naming_it(t, x, smoothing, message):
    with pytest.raises(InvalidInputError, match=message):
        dm.finite_differences(t, x, smoothing)


def test_demonstration_checks_its_arrays():
    t = np.linspace(0, 1, 5)
    z = np.zeros((5, 2))
    with pytest.raises(InvalidInputError, match="velocity: expected shape"):
        dm.Demonstration(t, z, np.zeros((5, 3)), z)
    with pytest.raises(InvalidInputError, match="force: expected shape"):
        dm.Demonstration(t, z, z, z, force=np.zeros(5))
    with pytest.raises(InvalidInputError, match="acceleration: expected finite"):
        dm.Demonstration(t, z, z, np.full((5, 2), np.nan))
    d = dm.Demonstration(t, z, z, z)
    with pytest.raises(ValueError):
        d.position[0, 0] = 1.0  # read-only
    assert len(d.subsample(2)) == 3 and len(d.subsample(3)) == 3  # every 3rd and the last


# ------------------------------------------------------------------------------ data
def test_lasa_loader_shapes_units_and_protocol_lengths():
    assert len(dm.LASA_SHAPES) == 26 and len(set(dm.LASA_SHAPES)) == 26
    demos = dm.load_lasa("Angle")
    assert len(demos) == 7 and all(len(d) == 1000 for d in demos)
    for d in demos:
        np.testing.assert_allclose(d.position[-1], 0.0, atol=1e-12)  # goal at the origin
        assert 0.02 < np.abs(d.position).max() < 0.06  # about 48 mm, in m
        assert d.velocity.shape == d.position.shape
    speed = np.linalg.norm(demos[0].velocity, axis=1)
    assert speed[0] < 0.01 * speed.max()  # demonstration 0 starts from rest (some others do not)
    classic = dm.load_lasa("GShape", demos=(0, 1, 2), subsample=10)
    assert [len(d) for d in classic] == [101] * 3 and classic[0].name == "GShape[0]"
    np.testing.assert_array_equal(classic[1].position, dm.load_lasa("GShape", demos=(1,))[0].position[list(range(0, 1000, 10)) + [999]])


@pytest.mark.parametrize("kwargs, message", [
    (dict(shape="Angel"), "shape: expected one of the LASA shapes"),
    (dict(shape="Angle", demos=(7,)), "demos: expected a non-empty list of indices in 0 .. 6"),
    (dict(shape="Angle", demos=()), "demos"),
    (dict(shape="Angle", subsample=0), "subsample: expected an integer >= 1"),
])
def test_lasa_loader_refuses_bad_arguments(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        dm.load_lasa(**kwargs)


def _write_csv(path, t, x, header="t,x,y"):
    lines = [header] + [",".join(f"{v:.9g}" for v in (ti, *xi)) for ti, xi in zip(t, x)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("text, message", [
    ("", "is empty"),
    ("time,x,y\n0,0,0\n", "line 1: expected the header t,x,y or t,x,y,z"),
    ("t,x,y\n0,0,0\n0.1,0,0\n0.2,1\n", "line 4: expected 3 values, got 2"),
    ("t,x,y\n0,0,0\n0.1,zero,0\n0.2,0,0\n", "line 3: expected numbers"),
    ("t,x,y\n0,0,0\n0.1,nan,0\n0.2,0,0\n", "line 3: expected finite numbers"),
    ("t,x,y\n0,0,0\n0.1,0,0\n", "expected at least 3 samples"),
    ("t,x,y\n0,0,0\n0.2,0,0\n0.1,0,0\n", "strictly increasing"),
])
def test_csv_reader_names_the_file_and_the_line(tmp_path, text, message):
    p = tmp_path / "rec.csv"
    p.write_text(text)
    with pytest.raises(InvalidInputError) as info:
        dm.read_demonstration_csv(p)
    assert str(p) in str(info.value) and message in str(info.value), str(info.value)


def test_csv_reader_reads_2d_and_3d(tmp_path):
    t = np.linspace(0, 1, 50)
    x2 = np.c_[t ** 2, -t]
    d2 = dm.read_demonstration_csv(_write_csv(tmp_path / "a.csv", t, x2))
    np.testing.assert_allclose(d2.position, x2, atol=1e-8)
    np.testing.assert_allclose(d2.velocity[5:-5], np.c_[2 * t, -np.ones_like(t)][5:-5], atol=1e-6)
    d3 = dm.read_demonstration_csv(_write_csv(tmp_path / "b.csv", t, np.c_[x2, t], header="t, x, y, z"))
    assert d3.dim == 3
    with pytest.raises(InvalidInputError, match="csv: expected a file path"):
        dm.read_demonstration_csv(3)
    with pytest.raises(InvalidInputError, match="cannot read"):
        dm.read_demonstration_csv(tmp_path / "missing.csv")


# ------------------------------------------------------------------------------ torch models
@pytest.mark.parametrize("dim, icnn, damping", [(2, (16, 16), (8, 8)), (3, (8, 6, 4), (5,)), (1, (4,), (3, 3))])
def test_torch_population_equals_the_policy_and_the_torch_reference(dim, icnn, damping):
    rng = np.random.default_rng(dim)
    pols = [es.ESPolicy(dim, icnn, damping, seed=s, smoothing=0.05) for s in range(3)]
    for p in pols:  # exercise every regime of the smooth ReLU and of the damping
        th = p.get_params()
        p.set_params(th + 0.3 * rng.normal(size=th.shape))
    model = dm.TorchESPopulation(pols[0])
    theta = torch.tensor(np.stack([p.get_params() for p in pols]))
    x, v = rng.normal(size=(3, 7, dim)) * 0.4, rng.normal(size=(3, 7, dim)) * 0.4
    w = model.prepare(theta)
    u = model.action(w, torch.tensor(x), torch.tensor(v)).numpy()
    for i, p in enumerate(pols):
        np.testing.assert_allclose(u[i], p.action(x[i], v[i]), rtol=1e-11, atol=1e-13)
        ref = TorchESPolicy.from_policy(p)
        np.testing.assert_allclose(u[i], ref.action(torch.tensor(x[i]), torch.tensor(v[i])).detach().numpy(),
                                   rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(model.damping_matrix(w, None, torch.tensor(v))[i].numpy(), p.damping(v[i]),
                                   rtol=1e-12, atol=1e-14)
    assert model.to_policy(theta[1].numpy()).config() == pols[1].config()


def test_torch_population_refuses_what_it_does_not_model():
    with pytest.raises(InvalidInputError, match="unbiased ICNN with the smooth ReLU"):
        dm.TorchESPopulation(es.ESPolicy(2, (4,), (3,), icnn_bias=True))
    with pytest.raises(InvalidInputError, match="expected an ESPolicy"):
        dm.TorchESPopulation(NFPolicy(2))


def test_torch_nf_population_equals_the_nf_policy():
    rng = np.random.default_rng(1)
    pols = [NFPolicy(2, seed=s, stiffness=2.0, damping=0.7) for s in range(2)]
    model = dm.TorchNFPopulation(pols[0])
    theta = torch.tensor(np.stack([p.get_params() for p in pols]))
    x, v = rng.normal(size=(2, 5, 2)), rng.normal(size=(2, 5, 2))
    u = model.action(model.prepare(theta), torch.tensor(x), torch.tensor(v)).numpy()
    for i, p in enumerate(pols):
        np.testing.assert_allclose(u[i], p.action(x[i], v[i]), rtol=1e-10, atol=1e-12)


def test_torch_rollout_equals_numpy_simulate():
    rng = np.random.default_rng(2)
    pols = [es.ESPolicy(2, (8, 8), (4, 4), seed=s) for s in range(2)]
    model = dm.TorchESPopulation(pols[0])
    theta = torch.tensor(np.stack([p.get_params() for p in pols]))
    t = np.cumsum(np.r_[0.0, rng.uniform(0.01, 0.05, 30)])
    x0, v0 = rng.normal(size=(2, 3, 2)) * 0.2, rng.normal(size=(2, 3, 2)) * 0.1
    dts = torch.tensor(np.tile(np.diff(t), (2, 3, 1)))
    xs, vs = dm.torch_rollout(model, model.prepare(theta), torch.tensor(x0), torch.tensor(v0), dts, 3, 1.7)
    for i, p in enumerate(pols):
        xn, vn = dm.simulate(p, x0[i], v0[i], t, mass=1.7, substeps=3)
        np.testing.assert_allclose(xs[i].numpy(), xn, atol=1e-12)
        np.testing.assert_allclose(vs[i].numpy(), vn, atol=1e-12)


def test_simulate_takes_the_damping_implicitly():
    """A strongly damped policy (D ~ 500 N s/m, m = 1 kg) at h = 25 ms: explicit Euler would
    multiply v by 1 - h D / m ~ -11.5 per step; the implicit step damps it at once (the block then
    creeps at v ~ -grad V_d / D)."""
    pol = es.ESPolicy(2, (8, 8), (4, 4), seed=4)
    th = pol.get_params()
    b = next(r for r in pol.parameter_table() if r["name"] == "damping.diag.b2")
    th[b["start"]:b["stop"]] = np.sqrt(500.0)
    pol.set_params(th)
    t = np.linspace(0, 1, 41)
    xs, vs = dm.simulate(pol, [[0.3, -0.2]], [[0.5, 0.4]], t, mass=1.0, substeps=1)
    speed = np.linalg.norm(vs[0], axis=1)
    assert np.isfinite(xs).all() and speed[1:].max() < 0.1 * speed[0]


# ------------------------------------------------------------------------------ the fit
def _known_policy():
    """A known ES policy with a curved field: S = diag(1.5, 0.4) N/m, the ICNN of seed 11,
    anisotropic velocity-dependent damping."""
    pol = es.ESPolicy(2, (16, 16), (8, 8), seed=11)
    th = pol.get_params()
    for r in pol.parameter_table():
        if r["name"] == "eta":
            th[r["start"]:r["stop"]] = [1.5, 0.4]
        if r["name"] == "damping.diag.b2":
            th[r["start"]:r["stop"]] = [1.2, 0.8]
    pol.set_params(th)
    return pol


def _own_rollouts(pol, starts, v0, mass=1.0, n=31, duration=3.0):
    """The policy's own rollouts as demonstrations, with the exact accelerations u / m."""
    t = np.linspace(0.0, duration, n)
    xs, vs = dm.simulate(pol, starts, v0, t, mass=mass, substeps=10)
    return [dm.Demonstration(t, x, v, pol.action(x, v) / mass) for x, v in zip(xs, vs)], t


def _path_errors(pol, fit_pol, starts, v0, t, mass=1.0):
    """(mean, max) position error between the two policies' rollouts, relative to the paths' extent."""
    a, _ = dm.simulate(pol, starts, v0, t, mass=mass)
    b, _ = dm.simulate(fit_pol, starts, v0, t, mass=mass)
    scale = np.abs(a).max()
    return float(np.linalg.norm(a - b, axis=-1).mean() / scale), float(np.abs(a - b).max() / scale)


def test_fit_recovers_a_known_es_policy_from_its_own_rollouts():
    """Eight rollouts of a known ES policy (random starts and initial velocities, so that
    positions and velocities vary independently, 31 samples over 3 s), fitted by regression
    and then trajectory matching ("both"). Tolerances: the fitted policy's rollouts from the
    demonstrated states stay within 1 % of the paths' extent of the known policy's on average
    and 3 % at worst (over time and paths), and from 4 starts it never saw within 4 % on
    average; the trajectory
    phase lowers the trajectory loss of the regression's result. (The fit integrates with 2
    steps per sample interval, the check with 10: part of the error is that difference.)"""
    pol = _known_policy()
    rng = np.random.default_rng(0)
    starts, v0 = rng.uniform(-0.4, 0.4, (8, 2)), rng.normal(0.0, 0.3, (8, 2))
    demos, t = _own_rollouts(pol, starts, v0, mass=1.3)
    fit = dm.fit_demonstrations(demos, dm.FitConfig(method="both", regression_steps=800, rollout_steps=20, mass=1.3),
                                goal=np.zeros(2))
    assert fit.regression_loss < 3e-3
    first = next(h[2] for h in fit.history if h[0] == "rollout")
    assert fit.rollout_loss < 0.9 * first
    mean, worst = _path_errors(pol, fit.policy, starts, v0, t, mass=1.3)
    assert mean < 0.01 and worst < 0.03, (mean, worst)
    fresh = rng.uniform(-0.4, 0.4, (4, 2))
    mean, worst = _path_errors(pol, fit.policy, fresh, np.zeros_like(fresh), t, mass=1.3)
    assert mean < 0.04, (mean, worst)


def test_a_fit_beats_its_own_initialisation_and_keeps_its_best():
    demos = dm.load_lasa("Line", demos=(0, 1), subsample=20)
    fit = dm.fit_demonstrations(demos, dm.FitConfig(method="rollout", rollout_steps=10))
    losses = [h[2] for h in fit.history if h[0] == "rollout"]
    assert fit.rollout_loss <= min(losses) + 1e-15 and fit.rollout_loss < losses[0]
    wild = dm.fit_demonstrations(demos, dm.FitConfig(method="rollout", rollout_steps=3, learning_rate=1e8))
    first = [h[2] for h in wild.history][0]
    assert max(h[2] for h in wild.history) > 10 * first  # the steps went wild ...
    assert wild.rollout_loss == first and np.isfinite(wild.policy.get_params()).all()  # ... the best is kept


def test_a_member_whose_loss_is_not_finite_is_reset_and_the_others_go_on(monkeypatch):
    """Member 0's rollout is made non-finite at Adam step 1: its next rollout is evaluated at
    its best parameters (those of step 0), not at the failed ones; member 1 is untouched."""
    sets = [dm.load_lasa("Line", (0,), 20), dm.load_lasa("Sine", (0,), 20)]
    cfg = dm.FitConfig(method="rollout", rollout_steps=6)
    clean = dm.fit_many(sets, cfg)
    real, stiffness = dm.torch_rollout, []

    def poisoned(model, w, *args, **kwargs):
        xs, vs = real(model, w, *args, **kwargs)
        stiffness.append(w["S"][0].detach().clone())
        if len(stiffness) == 2:
            xs = xs.clone()
            xs[0] = float("nan")
        return xs, vs

    monkeypatch.setattr(dm.fit, "torch_rollout", poisoned)  # where fit_many looks it up
    hit = dm.fit_many(sets, cfg)
    assert len(stiffness) == 7
    assert torch.equal(stiffness[2], stiffness[0]) and not torch.equal(stiffness[1], stiffness[0])
    np.testing.assert_array_equal(hit[1].policy.get_params(), clean[1].policy.get_params())
    assert np.isfinite(hit[0].policy.get_params()).all() and np.isfinite(hit[0].rollout_loss)


def _certify_all(fits):
    return [verify.certify(f.policy, seed=0, budget="quick") for f in fits]


@pytest.mark.slow
def test_every_fitted_es_policy_certifies_proved():
    """Whatever the data (LASA shapes, noise, a 3-D recording) and the family (es, linear),
    the fitted policy is an ESPolicy and its certificate is PROVED; the NF baseline, fitted
    the same way, is not proved (the check tells the two apart)."""
    rng = np.random.default_rng(5)
    t = np.linspace(0, 2, 41)
    noise = [dm.Demonstration.from_positions(t, np.cumsum(rng.normal(size=(41, 2)), axis=0) * 0.01)]
    three = [dm.Demonstration.from_positions(t, np.c_[np.cos(t), np.sin(t), t] * 0.1)]
    sets = [dm.load_lasa("Angle", (0, 1), 20), noise]
    fits = []
    for family in ("es", "linear"):
        cfg = dm.FitConfig(family=family, method="both", regression_steps=5, rollout_steps=3)
        fits += dm.fit_many(sets, cfg) + [dm.fit_demonstrations(three, cfg)]
    for f, cert in zip(fits, _certify_all(fits)):
        assert isinstance(f.policy, es.ESPolicy)
        assert cert.proved, (f.config.family, cert)
    nf = dm.fit_demonstrations(sets[0], dm.FitConfig(family="nf", rollout_steps=2))
    assert isinstance(nf.policy, NFPolicy)
    assert not verify.certify(nf.policy, seed=0, budget="quick").proved


def test_the_linear_floor_is_a_linear_spring_damper():
    fit = dm.fit_demonstrations(dm.load_lasa("Sine", (0,), 20), dm.FitConfig(family="linear", rollout_steps=5))
    pol = fit.policy
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=(20, 2)) * 0.05, rng.normal(size=(20, 2)) * 0.05
    np.testing.assert_allclose(pol.potential_grad(x), pol.stiffness * x, atol=1e-15)  # Psi = 0
    D = pol.damping(v)
    np.testing.assert_allclose(D, np.broadcast_to(D[0], D.shape), atol=1e-15)  # constant D
    assert np.linalg.eigvalsh(D[0]).min() > 0


def test_fit_many_fits_each_set_as_if_alone():
    sets = [dm.load_lasa("Line", (0,), 20), dm.load_lasa("Angle", (0, 1), 20)]
    cfg = dm.FitConfig(method="both", regression_steps=10, rollout_steps=5)
    both = dm.fit_many(sets, cfg)
    for s, f in zip(sets, both):
        alone = dm.fit_demonstrations(s, cfg)
        np.testing.assert_allclose(f.policy.get_params(), alone.policy.get_params(), rtol=1e-7, atol=1e-9)


def test_a_demonstration_with_forces_fits_the_forces():
    """Demonstrations that record the commanded force are fitted on the force: the (here
    zeroed) accelerations and the plant damping do not enter."""
    pol = _known_policy()
    rng = np.random.default_rng(1)
    starts, v0 = rng.uniform(-0.4, 0.4, (6, 2)), rng.normal(0.0, 0.3, (6, 2))
    demos, t = _own_rollouts(pol, starts, v0)
    forced = [dm.Demonstration(d.t, d.position, d.velocity, np.zeros_like(d.acceleration),
                               pol.action(d.position, d.velocity)) for d in demos]
    cfg = dm.FitConfig(method="regression", regression_steps=300, plant_damping=2.0)
    fit = dm.fit_demonstrations(forced, cfg, goal=np.zeros(2))
    assert fit.regression_loss < 0.05  # the force is fitted
    wrong = dm.fit_demonstrations([dm.Demonstration(d.t, d.position, d.velocity, d.acceleration) for d in forced],
                                  cfg, goal=np.zeros(2))
    assert wrong.regression_loss > 10 * fit.regression_loss  # without the force: m a + b v = 2 v, another law


def test_the_force_limit_clips_the_model():
    pol = _known_policy()
    t = np.linspace(0, 1, 11)
    free, _ = dm.simulate(pol, [[0.4, 0.3]], [[0.0, 0.0]], t)
    lim, vl = dm.simulate(pol, [[0.4, 0.3]], [[0.0, 0.0]], t, force_limit=0.05, substeps=1)
    assert np.abs(vl[0, 1] - vl[0, 0]).max() <= 0.05 * 0.1 + 1e-15  # |dv| <= h * limit / m per axis
    assert np.abs(free - lim).max() > 1e-3
    with pytest.raises(InvalidInputError, match="force_limit"):
        dm.simulate(pol, [[0.4, 0.3]], [[0.0, 0.0]], t, force_limit=0.0)
    with pytest.raises(InvalidInputError, match="plant_damping"):
        dm.simulate(pol, [[0.4, 0.3]], [[0.0, 0.0]], t, plant_damping=-1.0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(family="gp"), "family: expected one of"),
    (dict(method="magic"), "method: expected one of"),
    (dict(mass=0.0), "mass: expected a finite number > 0 \\(kg\\)"),
    (dict(mass=float("nan")), "mass"),
    (dict(smoothing=-0.01), "smoothing"),
    (dict(icnn_hidden=()), "icnn_hidden"),
    (dict(icnn_hidden=(16, 0)), "icnn_hidden"),
    (dict(rollout_steps=-1), "rollout_steps: expected an integer >= 0"),
    (dict(substeps=0), "substeps: expected an integer >= 1"),
    (dict(eta_bounds=(5.0, 1.0)), "eta_bounds"),
    (dict(velocity_weight=-1.0), "velocity_weight"),
    (dict(learning_rate=True), "learning_rate"),
    (dict(plant_damping=-0.5), "plant_damping"),
    (dict(force_limit=0.0), "force_limit"),
])
def test_fit_config_refuses_bad_settings(kwargs, message):
    with pytest.raises(InvalidInputError, match=message):
        dm.FitConfig(**kwargs)


def test_fit_refuses_bad_demonstration_sets():
    a = dm.load_lasa("Angle", (0,), 10)
    t = np.linspace(0, 1, 11)
    d3 = dm.Demonstration.from_positions(t, np.c_[t, t, t])
    with pytest.raises(InvalidInputError, match="demo_sets: expected a non-empty list"):
        dm.fit_many([])
    with pytest.raises(InvalidInputError, match=r"demo_sets\[1\]\[0\]: expected dimension 2"):
        dm.fit_many([a, [d3]])
    with pytest.raises(InvalidInputError, match=r"demo_sets\[0\]\[1\]: expected a Demonstration"):
        dm.fit_many([[a[0], "demo"]])
    with pytest.raises(InvalidInputError, match=r"goals\[0\]: expected shape \(2,\)"):
        dm.fit_many([a], goals=[np.zeros(3)])
    with pytest.raises(InvalidInputError, match="goals: expected 1 goals"):
        dm.fit_many([a], goals=[np.zeros(2), np.zeros(2)])
    still = [dm.Demonstration(t, np.zeros((11, 2)), np.zeros((11, 2)), np.zeros((11, 2)))]
    with pytest.raises(InvalidInputError, match="all zero"):
        dm.fit_demonstrations(still)
    with pytest.raises(InvalidInputError, match="config: expected a FitConfig"):
        dm.fit_demonstrations(a, config={"family": "es"})


# ------------------------------------------------------------------------------ metrics
def test_swept_error_area_and_dtw_on_known_geometry():
    x = np.linspace(0.0, 1.0, 11)
    ref = np.c_[x, np.zeros_like(x)]
    assert dm.swept_error_area(ref, ref) == 0.0 and dm.dtw_distance(ref, ref) == 0.0
    shifted = ref + [0.0, 0.2]
    assert dm.swept_error_area(ref, shifted) == pytest.approx(0.2)  # a 1 x 0.2 strip
    assert dm.dtw_distance(ref, shifted) == pytest.approx(0.2)
    # DTW ignores timing, the swept area does not: the same (curved) path, traversed late
    arc = np.c_[np.cos(np.linspace(0, np.pi / 2, 21)), np.sin(np.linspace(0, np.pi / 2, 21))]
    waiting = np.r_[np.repeat(arc[:1], 5, axis=0), arc]
    assert dm.dtw_distance(arc, waiting) == 0.0
    late = waiting[:len(arc)]
    assert dm.swept_error_area(arc, late) > 0.05 and dm.swept_error_area(arc, arc) == 0.0
    crossing = np.c_[x, 0.2 - 0.4 * x]  # a bow tie: both triangles count
    assert dm.swept_error_area(ref, crossing) == pytest.approx(0.1)
    wedge = np.c_[x, 0.2 * x]  # a triangle of area 0.1, exact for the quadrilateral sum
    assert dm.swept_error_area(ref, wedge) == pytest.approx(0.1)
    with pytest.raises(InvalidInputError, match="two \\(n, 2\\) paths of equal length"):
        dm.swept_error_area(ref, ref[:-1])


def test_reproduction_metrics_units_and_checks():
    demos = dm.load_lasa("Line", (0,), 10)
    d = demos[0]
    m = dm.reproduction_metrics(demos, [d.position + [0.001, 0.0]], [d.velocity], np.zeros(2), scale=1000)
    assert m.velocity_rmse == 0.0 and m.final_distance == pytest.approx(1.0)  # 1 mm
    assert 0.5 < m.dtw <= 1.0 + 1e-12  # the warping may pair points along the (nearly straight) path
    assert m.sea == pytest.approx(dm.swept_error_area(d.position * 1000, d.position * 1000 + [1.0, 0.0]))
    with pytest.raises(InvalidInputError, match="expected 1 reproductions"):
        dm.reproduction_metrics(demos, [], [], np.zeros(2))


# ------------------------------------------------------------------------------ the command
def _cli(argv, capsys):
    rc = cli_main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.slow
def test_cli_fits_a_lasa_shape_and_writes_policy_certificate_figure_summary(tmp_path, capsys):
    out = tmp_path / "angle"
    rc, stdout, _ = _cli(["fit-demos", "--lasa", "Angle", "--out", str(out), "--rollout-steps", "3",
                          "--certify-budget", "quick"], capsys)
    assert rc == 0, stdout
    for f in ("Angle.safetensors", "Angle.certificate.json", "Angle.png", "summary.json"):
        assert (out / f).stat().st_size > 0, f
    pol = es.load_policy(out / "Angle.safetensors")
    cert = json.loads((out / "Angle.certificate.json").read_text())
    assert verify.Certificate.from_dict(cert).proved and verify.certify(pol, budget="quick").proved
    summary = json.loads((out / "summary.json").read_text())
    (skill,) = summary["skills"]
    assert skill["name"] == "Angle" and skill["demonstrations"] == ["Angle[0]", "Angle[1]", "Angle[2]"]
    assert skill["certificate"]["proved"] and skill["metrics_unit"] == "mm" and skill["metrics"]["sea"] > 0
    assert "certificate PROVED" in stdout


@pytest.mark.slow
def test_cli_fits_csv_recordings(tmp_path, capsys):
    files = sorted((ROOT / "examples" / "demos").glob("reach_*.csv"))
    assert len(files) >= 2
    out = tmp_path / "mine"
    rc, stdout, _ = _cli(["fit-demos", "--csv", *map(str, files), "--out", str(out), "--rollout-steps", "3",
                          "--certify-budget", "quick"], capsys)
    assert rc == 0, stdout
    summary = json.loads((out / "summary.json").read_text())
    (skill,) = summary["skills"]
    demos = [dm.read_demonstration_csv(f) for f in files]
    np.testing.assert_allclose(skill["goal_m"], np.mean([d.position[-1] for d in demos], axis=0))
    assert skill["metrics_unit"] == "mm" and skill["metrics"]["dtw"] > 0.01 and (out / "demos.png").stat().st_size > 0


def test_cli_takes_a_3d_csv_and_a_goal(tmp_path, capsys):
    t = np.linspace(0, 1.5, 40)
    f = _write_csv(tmp_path / "r.csv", t, np.c_[0.3 * np.cos(t), 0.2 * np.sin(t), 0.1 * t], header="t,x,y,z")
    out = tmp_path / "o"
    rc, _, _ = _cli(["fit-demos", "--csv", str(f), "--goal", "0.2", "0.2", "0.15", "--out", str(out),
                     "--rollout-steps", "2", "--certify-budget", "quick"], capsys)
    assert rc == 0
    assert json.loads((out / "summary.json").read_text())["skills"][0]["goal_m"] == [0.2, 0.2, 0.15]
    assert es.load_policy(out / "demos.safetensors").dim == 3


@pytest.mark.parametrize("make_args, message", [
    (lambda d: ["--lasa", "Angel"], "--lasa: expected 'all' or one of"),
    (lambda d: ["--lasa", "Angle", "--demos", "7"], "--demos: expected distinct indices in 0-6"),
    (lambda d: ["--lasa", "Angle", "--demos", "1", "1"], "--demos"),
    (lambda d: ["--lasa", "Angle", "--goal", "0", "0"], "--goal: only for --csv"),
    (lambda d: ["--lasa", "Angle", "--rollout-steps", "-1"], "--rollout-steps: expected an integer >= 0"),
    (lambda d: ["--lasa", "Angle", "--mass", "0"], "--mass: expected a finite number > 0"),
    (lambda d: ["--lasa", "Angle", "--mass", "nan"], "--mass"),
    (lambda d: ["--lasa", "Angle", "--subsample", "0"], "--subsample"),
    (lambda d: ["--csv", str(d / "good.csv"), str(d / "bad.csv")], "bad.csv' line 3: expected numbers"),
    (lambda d: ["--csv", str(d / "good.csv"), str(d / "missing.csv")], "cannot read"),
    (lambda d: ["--csv", str(d / "good.csv"), str(d / "three.csv")], "--csv: expected recordings of one dimension"),
    (lambda d: ["--csv", str(d / "good.csv"), "--goal", "0", "0", "0"], "--goal: expected 2 finite numbers"),
    (lambda d: ["--csv", str(d / "good.csv"), "--demos", "0"], "--demos: only for --lasa"),
    (lambda d: ["--csv", str(d / "good.csv"), "--derivative-smoothing", "-1"], "--derivative-smoothing"),
])
def test_cli_checks_every_argument_before_writing_anything(tmp_path, capsys, make_args, message):
    t = np.linspace(0, 1, 30)
    _write_csv(tmp_path / "good.csv", t, np.c_[t, t ** 2])
    (tmp_path / "bad.csv").write_text("t,x,y\n0,0,0\n0.1,x,0\n0.2,0,0\n")
    _write_csv(tmp_path / "three.csv", t, np.c_[t, t, t], header="t,x,y,z")
    out = tmp_path / "out"
    # the case's own arguments last: they override the tiny budget that would keep an accepted case short
    rc, stdout, err = _cli(["fit-demos", "--out", str(out), "--rollout-steps", "1", *make_args(tmp_path)], capsys)
    assert rc == 2 and not out.exists() and stdout == ""
    assert err.count("\n") == 1 and message in err, err


def test_cli_refuses_a_used_output_folder(tmp_path, capsys):
    out = tmp_path / "used"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    rc, _, err = _cli(["fit-demos", "--lasa", "Angle", "--out", str(out)], capsys)
    assert rc == 2 and "--out: expected an empty or absent folder" in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    rc, _, err = _cli(["fit-demos", "--lasa", "Angle", "--out", str(out / "keep.txt")], capsys)
    assert rc == 2 and "a file" in err


def test_cli_arguments_module_matches_the_library():
    import argparse

    from es_impedance.learn import cli_fit_demos

    ap = cli_fit_demos.add_fit_demos_arguments(argparse.ArgumentParser())
    method = next(a for a in ap._actions if a.dest == "method")
    family = next(a for a in ap._actions if a.dest == "family")
    assert set(method.choices) == set(dm.METHODS) and set(family.choices) <= set(dm.FAMILIES)


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    block = text[text.index("### Learn from demonstrations"):]
    block = block[block.index("```bash") + 7:block.index("```", block.index("```bash") + 7)]
    return [line.split("#")[0].split() for line in block.splitlines() if line.strip().startswith("es-impedance")]


def test_readme_learn_from_demonstrations_commands_are_the_tested_ones():
    cmds = _readme_commands()
    assert [c[:3] for c in cmds] == [["es-impedance", "fit-demos", "--lasa"], ["es-impedance", "fit-demos", "--csv"]]


@pytest.mark.slow
def test_readme_learn_from_demonstrations_commands_run(tmp_path, monkeypatch, capsys):
    """The two README commands as written, from the repository root, with their output folders
    moved under tmp_path and a small budget appended (argparse: the last value wins) so the test
    stays short: ``--rollout-steps 5 --certify-budget quick``. (As written they take about 5 min
    for the LASA shape and 2 min for the CSV recordings on one core.)"""
    monkeypatch.chdir(ROOT)
    for i, cmd in enumerate(_readme_commands()):
        argv = [p for a in cmd[1:] for p in (sorted(glob.glob(a)) if "*" in a else [a])]  # as the shell expands
        k = argv.index("--out")
        argv[k + 1] = str(tmp_path / f"run{i}")
        rc, stdout, err = _cli(argv + ["--rollout-steps", "5", "--certify-budget", "quick"], capsys)
        assert rc == 0, (cmd, err)
        assert "certificate PROVED" in stdout
