"""The cross-entropy method (es_impedance/learn/cem.py): elite update, improvement on a
simple problem, determinism, rejection with a redraw budget, exact state round trip, and
the evaluation backends (local; Ray when installed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEM, CEMConfig, LocalBackend, make_backend, make_policy, make_task, train


def sphere(thetas, target):
    return -np.sum((thetas - target) ** 2, axis=1)


def run(cem, target, iterations):
    for _ in range(iterations):
        th, _, _ = cem.ask()
        cem.tell(th, sphere(th, target))
    return cem


def test_defaults_are_the_papers():
    c = CEMConfig()
    assert (c.num_samples, c.num_elites, c.init_std, c.iterations) == (15, 3, 0.2, 100)
    assert c.reject_initial_action and c.std_ddof == 1


def test_tell_uses_the_best_elites():
    cem = CEM(np.zeros(3), CEMConfig(num_samples=5, num_elites=2), seed=0)
    th = np.arange(15, dtype=float).reshape(5, 3)
    scores = np.array([1.0, 5.0, 3.0, 4.0, 0.0])
    elite = cem.tell(th, scores)
    assert list(elite) == [1, 3]
    assert np.allclose(cem.mean, th[[1, 3]].mean(axis=0))
    assert np.allclose(cem.std, th[[1, 3]].std(axis=0, ddof=1))
    mle = CEM(np.zeros(3), CEMConfig(num_samples=5, num_elites=2, std_ddof=0), seed=0)
    mle.tell(th, scores)
    assert np.allclose(mle.std, th[[1, 3]].std(axis=0))
    assert cem.iteration == 1


def test_improves_on_a_simple_problem():
    target = np.linspace(-1, 1, 4)
    start = np.zeros(4)
    cem = run(CEM(start, CEMConfig(init_std=1.0), seed=0), target, 40)
    assert np.linalg.norm(cem.mean - target) < 0.3 * np.linalg.norm(start - target)
    # selecting the worst instead of the best must move away: the test can fail
    bad = CEM(start, CEMConfig(init_std=1.0), seed=0)
    for _ in range(40):
        th, _, _ = bad.ask()
        bad.tell(th, -sphere(th, target))
    assert np.linalg.norm(bad.mean - target) > np.linalg.norm(start - target)


def test_min_std_floor():
    cem = run(CEM(np.zeros(4), CEMConfig(min_std=0.01), seed=0), np.ones(4), 60)
    assert np.all(cem.std >= 0.01)


def test_deterministic_given_seed():
    a = run(CEM(np.zeros(5), seed=3), np.ones(5), 5)
    b = run(CEM(np.zeros(5), seed=3), np.ones(5), 5)
    c = run(CEM(np.zeros(5), seed=4), np.ones(5), 5)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.std, b.std)
    assert not np.allclose(a.mean, c.mean)


def test_rejection_redraws_and_respects_budget():
    cem = CEM(np.zeros(2), CEMConfig(num_samples=15, init_std=1.0), seed=0)
    th, redraws, still = cem.ask(lambda t: t[:, 0] < 0.0)
    assert np.all(th[:, 0] < 0.0) and redraws > 0 and still == 0
    capped = CEM(np.zeros(2), CEMConfig(num_samples=15, init_std=1.0, max_redraws=3), seed=0)
    th, redraws, still = capped.ask(lambda t: np.zeros(len(t), dtype=bool))
    assert redraws == 3 and still == 15
    with pytest.raises(InvalidInputError, match="accept"):
        cem.ask(lambda t: np.ones(3))


def test_state_round_trip_continues_the_same_stream():
    cem = run(CEM(np.zeros(6), seed=7), np.ones(6), 3)
    arrays, meta = cem.state()
    meta = json.loads(json.dumps(meta))  # survives JSON
    clone = CEM.from_state(arrays, meta)
    assert clone.iteration == 3
    for _ in range(3):
        a, _, _ = cem.ask()
        b, _, _ = clone.ask()
        assert np.array_equal(a, b)
        cem.tell(a, sphere(a, np.ones(6)))
        clone.tell(b, sphere(b, np.ones(6)))
    assert np.array_equal(cem.mean, clone.mean)
    with pytest.raises(InvalidInputError, match="CEM state"):
        CEM.from_state(arrays, {**meta, "rng_state": "garbage"})


def test_config_validation():
    for kwargs, name in [({"num_elites": 20}, "num_elites"), ({"num_samples": 0}, "num_samples"),
                         ({"init_std": 0.0}, "init_std"), ({"min_std": -1.0}, "min_std"),
                         ({"std_ddof": 2}, "std_ddof"), ({"num_elites": 1}, "std_ddof"),
                         ({"reject_initial_action": 1}, "reject_initial_action")]:
        with pytest.raises(InvalidInputError, match=name):
            CEMConfig(**kwargs)
    with pytest.raises(InvalidInputError, match="seed"):
        CEM(np.zeros(2), seed=-1)
    with pytest.raises(InvalidInputError, match="mean"):
        CEM(np.array([np.nan]))
    cem = CEM(np.zeros(2))
    with pytest.raises(InvalidInputError, match="scores"):
        cem.tell(np.zeros((15, 2)), np.zeros(3))


def test_every_block_sample_is_a_stable_policy():
    """CEM samples far from the initial policy are still valid ES policies: the closed
    loop stays bounded and the rejection test screens only the actuator limit."""
    env, pi = make_task("block2d"), make_policy("block2d", 0)
    cem = CEM(pi.get_params(), CEMConfig(init_std=0.7), seed=0)
    th, redraws, still = cem.ask(lambda t: env.initial_action_within_limits(pi, t))
    res = env.rollout_population(pi, th)
    assert np.all(np.isfinite(res.returns)) and redraws > 0 and still == 0
    assert np.all(np.abs(res.initial_action) <= 5.0)


def test_local_backend_and_factory():
    pi = make_policy("block2d", 1)
    th = pi.get_params() + 0.1 * np.random.default_rng(0).standard_normal((3, pi.num_params))
    with make_backend("local", "block2d") as backend:
        assert isinstance(backend, LocalBackend)
        res = backend.evaluate(th, 0)
    assert np.array_equal(res.returns, make_task("block2d").rollout_population(pi, th).returns)
    with pytest.raises(InvalidInputError, match="backend"):
        make_backend("dask", "block2d")
    with pytest.raises(InvalidInputError, match="task"):
        make_task("cartpole")
    with pytest.raises(InvalidInputError, match="task_kwargs"):
        make_task("block2d", {"gravity": True})


@pytest.mark.slow
def test_ray_backend_matches_local(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (optional extra: pip install 'es_impedance[ray]')")
    from es_impedance.learn import RayBackend

    kwargs = {"initial_joint_noise": 0.02, "horizon": 10}
    pi = make_policy("peg", 0)
    th = pi.get_params() + 0.1 * np.random.default_rng(0).standard_normal((5, pi.num_params))
    local = LocalBackend("peg", kwargs).evaluate(th, 123)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with RayBackend("peg", kwargs, num_workers=2) as backend:  # joins the running local cluster
            remote = backend.evaluate(th, 123)
        with pytest.raises(InvalidInputError, match="num_workers"):
            RayBackend("block2d", num_workers=3, wait_s=0.5)  # refuses instead of hanging
        with RayBackend("block2d", num_workers=2) as block:
            ray_run = train(tmp_path / "ray", "block2d", seed=2, iterations=2, backend=block)
        assert ray.is_initialized()  # the backends did not own the cluster
    finally:
        ray.shutdown()
    assert np.array_equal(remote.returns, local.returns)
    assert np.array_equal(remote.final_error, local.final_error)
    assert np.array_equal(remote.success, local.success)
    local_run = train(tmp_path / "local", "block2d", seed=2, iterations=2)
    strip = [{k: v for k, v in r.items() if k not in ("wall_s", "elapsed_s")} for r in local_run.rows]
    assert strip == [{k: v for k, v in r.items() if k not in ("wall_s", "elapsed_s")} for r in ray_run.rows]
    assert np.array_equal(ray_run.final_params, local_run.final_params)


class _PartlyUncentrable:
    """Broken fixture: a block policy family whose potential minimum cannot be located
    (MinimumError, as a failed convex solve) for parameter rows with theta[0] < 0."""

    def __init__(self) -> None:
        self.inner = make_policy("block2d", 0)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def population_centering(self, thetas):
        from es_impedance.exceptions import MinimumError

        thetas = np.atleast_2d(thetas)
        if np.any(thetas[:, 0] < 0.0):
            raise MinimumError("locate_minimum (minimise Psi): solver CLARABEL failed (fixture)")
        return self.inner.population_centering(thetas)


def test_samples_whose_minimum_cannot_be_located_are_redrawn_not_fatal():
    """A CEM sample that cannot be centred is never rolled out: it is redrawn like a sample
    over the actuator limits (train no longer aborts on the first failed solve); without
    the rejection test the failure still raises (nothing is rolled out uncentred)."""
    from es_impedance.exceptions import MinimumError

    fixture = _PartlyUncentrable()
    mean = fixture.get_params()
    mean[0] = 0.05  # about a third of the draws at std 0.1 have theta[0] < 0
    cem = CEMConfig(num_samples=6, num_elites=2, init_std=0.1, iterations=2)
    res = train(None, "block2d", 0, cem=cem, policy=fixture, init_mean=mean, threads=1,
                task_kwargs={"horizon": 20})
    assert sum(r["redraws"] for r in res.rows) > 0 and all(r["still_rejected"] == 0 for r in res.rows)
    with pytest.raises(MinimumError):
        train(None, "block2d", 0, cem=CEMConfig(num_samples=6, num_elites=2, init_std=0.1, iterations=2,
                                                reject_initial_action=False),
              policy=fixture, init_mean=mean, threads=1, task_kwargs={"horizon": 20})
