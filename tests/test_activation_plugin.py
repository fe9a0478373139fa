"""The activation registry is the single source: a compiled activation added by ONE module
(tests/plugins/activation_half_squareplus.py) is registered, rebuilt from its config, served
by the compiled fast path (specialised for it, equal to the numpy reference), runs the
compiled Cartesian law, saves and loads, and is certified by verify with search evidence
(a plugin's declarations are checked, never trusted for a proof). Registration refuses what
it cannot serve; a compiled twin that lies is caught."""

from __future__ import annotations

import importlib
import math
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import es_impedance as es
import verify
from es_impedance.policy import kernel
from es_impedance.policy.activations import (ActivationKernel, activation_from_config, activation_kernel,
                                             builtin_names, is_builtin_instance, is_registered_instance,
                                             register_activation, registered, registered_names,
                                             unregister_activation)
from es_impedance.policy.specialise import specialise

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = "plugins.activation_half_squareplus"


@pytest.fixture(scope="module")
def plugin():
    mod = importlib.reload(importlib.import_module(PLUGIN))  # (re-)registers its activation
    try:
        yield mod
    finally:
        unregister_activation(mod.NAME)


def plugin_policy(mod, seed=0, **kw) -> es.ESPolicy:
    pi = es.ESPolicy(3, (16, 16), (8, 8), seed=seed, activation=mod.half_squareplus(0.05), **kw)
    pi.set_params(pi.get_params() + 0.3 * np.random.default_rng(seed).normal(size=pi.num_params))
    return pi


def test_one_module_registers_a_compiled_activation(plugin):
    act = plugin.half_squareplus(0.05)
    assert plugin.NAME in registered_names() and plugin.NAME not in builtin_names()
    entry = registered(plugin.NAME)
    assert entry.kernel is plugin.KERNEL and activation_kernel(act.kernel) is plugin.KERNEL and not entry.builtin
    back = activation_from_config(act.to_config())
    assert is_registered_instance(back) and back == act and not is_builtin_instance(back) and not back.builtin
    # the compiled twin equals the numpy functions it is registered with
    y = np.concatenate([np.linspace(-3, 3, 601), [0.0, 1e-300, 1e-8, 0.05, 1e3, 1e150, -1e150]])
    c = plugin.KERNEL.constant_for(act.params)
    for compiled, numpy_fn in ((plugin.value, act.g), (plugin.slope, act.dg), (plugin.curvature, act.d2g)):
        got = np.array([compiled(float(a), c) for a in y])
        assert np.allclose(got, numpy_fn(y), rtol=1e-14, atol=0.0)
    assert verify.check_activation(act).passed  # its declarations hold behaviourally


def test_the_compiled_fast_path_is_specialised_for_it_and_equals_the_numpy_reference(plugin):
    pi = plugin_policy(plugin)
    assert pi.uses_kernel
    single = pi.compiled(kernel.action_single)
    assert single is specialise(kernel.action_single, plugin.KERNEL) and single is not kernel.action_single
    assert plugin.value.py_func.__module__.rsplit(".", 1)[-1] in single.py_func.__qualname__
    rng = np.random.default_rng(1)
    x, v = rng.normal(scale=0.2, size=(200, 3)), rng.normal(scale=0.5, size=(200, 3))
    assert np.allclose(pi.action(x, v), pi.action_reference(x, v), rtol=1e-12, atol=1e-14)
    for i in range(5):
        assert np.allclose(pi.action(x[i], v[i]), pi.action_reference(x[i], v[i]), rtol=1e-12, atol=1e-14)
    thetas = pi.get_params() + 0.1 * rng.normal(size=(4, pi.num_params))
    xs, vs = x[:8].reshape(4, 2, 3), v[:8].reshape(4, 2, 3)
    assert np.allclose(pi.population_action(thetas, xs, vs), pi.population_action_reference(thetas, xs, vs),
                       rtol=1e-12, atol=1e-14)
    # it really is this activation: the smooth ReLU with the same parameters acts differently
    other = es.ESPolicy(3, (16, 16), (8, 8), seed=0)
    other.set_params(pi.get_params())
    assert not np.allclose(other.action(x, v), pi.action(x, v))


@pytest.mark.slow
def test_the_compiled_cartesian_law_runs_specialised_for_it(plugin):
    from es_impedance.control.controller import CartesianESController
    from es_impedance.robots import load_robot

    arm = load_robot("yumi_right")
    c = CartesianESController(arm, plugin_policy(plugin, seed=2))
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, qd = rng.uniform(arm.lower, arm.upper), rng.normal(scale=0.5, size=arm.nq)
        assert np.allclose(c.torque(q, qd), c.torque_reference(q, qd), rtol=1e-12, atol=1e-12)
    c.set_goal(c.goal_position + np.array([0.02, 0.0, 0.0]))
    tau = c.update(arm.q_home, np.zeros(arm.nq), 1e-3)  # the compiled goal step, specialised too
    assert np.isfinite(tau).all()


def test_it_saves_loads_and_is_certified_with_search_evidence(plugin, tmp_path):
    pi = plugin_policy(plugin)
    path = tmp_path / "p.safetensors"
    es.save_policy(pi, path)
    back = es.load_policy(path)
    assert back.potential_net.activation == pi.potential_net.activation and back.uses_kernel
    x, v = np.array([0.1, -0.05, 0.02]), np.array([0.2, 0.1, -0.3])
    assert np.array_equal(back.action(x, v), pi.action(x, v))
    cert = verify.certify(pi, budget="quick")
    assert cert.ok and cert.subject == "canonical", str(cert)
    assert not cert.proved  # a plugin's declarations prove nothing ...
    for name in ("convexity", "gradient_continuity"):
        assert cert.checks[name].evidence == "search"  # ... so these keep search evidence
    facts = {f["name"]: f for f in cert.structural["facts"]}
    assert not facts["activation_builtin"]["ok"] and facts["stock_structure"]["ok"]
    assert "genuine registered activation" in facts["stock_structure"]["detail"]


def test_the_command_line_certifies_a_file_with_the_plugin_loaded(plugin, tmp_path):
    path = tmp_path / "p.safetensors"
    es.save_policy(plugin_policy(plugin), path)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("VERIFY_PLUGINS", None)
    cmd = [sys.executable, "-m", "verify", str(path), "--budget", "quick", "--json", str(tmp_path / "c.json")]
    without = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert without.returncode != 0 and "unknown name 'half_squareplus'" in without.stdout + without.stderr
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(env, VERIFY_PLUGINS=PLUGIN), cwd=tmp_path,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["checks"]["convexity"]["passed"] and data["checks"]["convexity"]["evidence"] == "search"


# ----------------------------------------------------------------------------- what registration refuses
def test_registration_refuses_what_it_cannot_serve(plugin):
    with pytest.raises(es.InvalidInputError, match="already registered"):
        register_activation("smooth_relu", plugin.half_squareplus, plugin.KERNEL)
    with pytest.raises(es.InvalidInputError, match="reserved for the library's own"):
        register_activation("claims_builtin", plugin.half_squareplus, plugin.KERNEL, builtin=True)
    with pytest.raises(es.InvalidInputError, match="numba-compiled"):
        ActivationKernel(lambda a, c: a, plugin.slope, plugin.curvature)
    with pytest.raises(es.InvalidInputError, match="kernel expected an ActivationKernel"):
        register_activation("no_kernel_object", plugin.half_squareplus, kernel="half_squareplus")
    with pytest.raises(es.InvalidInputError, match="built-in and cannot be unregistered"):
        unregister_activation("softplus")
    with pytest.raises(es.InvalidInputError, match="unknown name 'half_squareplusx'"):
        activation_from_config({"name": "half_squareplusx", "params": {}})
    with pytest.raises(es.InvalidInputError, match="not a registered activation with a compiled twin"):
        activation_kernel("half_squareplusx")


def test_an_unspecialised_kernel_raises_instead_of_falling_through():
    pi = es.ESPolicy(2, (4,), (3,), seed=0)
    theta, ints, floats = pi.kernel_tables
    out = np.empty(2)
    with pytest.raises(RuntimeError, match="activation placeholder"):
        kernel.action_single(theta, ints, floats, np.zeros(2), np.ones(2), np.ones(2), out)


@njit(cache=True, inline="always")
def _slope_one_percent_too_steep(a, b):
    if a <= 0.0:
        return 0.0
    return 1.01 * a / math.hypot(a, b)


def test_a_compiled_twin_that_disagrees_with_its_numpy_functions_is_not_certified(plugin):
    lying = ActivationKernel(plugin.value, _slope_one_percent_too_steep, plugin.curvature, constant=plugin._width)
    name = "half_squareplus_lying_slope"

    def factory(width=0.05):
        import dataclasses

        return dataclasses.replace(plugin.half_squareplus(width), name=name, kernel=name)

    register_activation(name, factory, lying)
    try:
        pi = es.ESPolicy(3, (16, 16), (8, 8), seed=0, activation=factory())
        pi.set_params(pi.get_params() + 0.3 * np.random.default_rng(0).normal(size=pi.num_params))
        assert pi.uses_kernel
        cert = verify.certify(pi, budget="quick")
        assert not cert.ok and "action_structure" in cert.failed, str(cert)
    finally:
        unregister_activation(name)
