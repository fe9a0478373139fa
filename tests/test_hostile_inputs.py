"""Small hostile-input items of issue 10 (point 8) and the tests that bite in verify:
each test fails on the mutation or broken fixture named in its docstring."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import save_file

import broken_policies as bp
from es_impedance._files import array_sha256
import es_impedance as es
import es_impedance.policy.files as esio
import verify


# ------------------------------------------------------------------ verify: passivity identity
def test_power_identity_catches_a_policy_that_applies_0999_D_while_reporting_D():
    """Fails when the identity's tolerance is loosened 1e6x or the v.D.v term is dropped
    from the residual (only gross violations were tested before)."""
    r = verify.check_passivity(bp.slightly_weak_damping(), examples=6, ledger_examples=0)
    assert not r.passed
    assert r.details["sub_margins"]["power_identity"] < 0


def test_power_identity_holds_with_margin_for_a_correct_policy():
    r = verify.check_passivity(es.ESPolicy(2, (8, 8), (6, 6), seed=0), examples=6, ledger_examples=0)
    assert r.passed and r.details["sub_margins"]["power_identity"] > 0


# ------------------------------------------------------------------ policy files
def _header_and_tensors(path):
    with safe_open(str(path), framework="numpy") as f:
        return json.loads(f.metadata()[esio.METADATA_KEY]), {k: f.get_tensor(k) for k in f.keys()}


def test_a_theta_of_shape_n_by_1_is_rejected(tmp_path):
    """(N, 1) theta with a matching checksum: the same numbers, the wrong tensor shape."""
    path = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(2, (8, 8), (6, 6), seed=0), path)
    header, tensors = _header_and_tensors(path)
    theta = tensors["theta"].reshape(-1, 1)
    header["sha256"]["theta"] = array_sha256(theta)
    save_file({"theta": theta}, str(path), metadata={esio.METADATA_KEY: json.dumps(header)})
    with pytest.raises(es.PolicyFileError, match=r"tensor 'theta': expected shape \(\d+,\), got \(\d+, 1\)"):
        es.load_policy(path)


@pytest.mark.parametrize("field, literal", [("num_params", "1" + "0" * 400), ("eps", "1e400"),
                                            ("eps", "-" + "9" * 30)])
def test_numbers_that_overflow_float64_are_a_policy_file_error(tmp_path, field, literal):
    """A JSON integer of 1e400 raised OverflowError (so `python -m verify` exited 1,
    "check failed", instead of 2); 1e400 as a float parsed to inf."""
    path = tmp_path / "p.safetensors"
    es.save_policy(es.ESPolicy(2, (8, 8), (6, 6), seed=0), path)
    header, tensors = _header_and_tensors(path)
    text = json.dumps(header)
    if field == "num_params":
        text = text.replace(f'"num_params": {header["num_params"]}', f'"num_params": {literal}')
    else:
        text = text.replace(f'"eps": {json.dumps(header["config"]["eps"])}', f'"eps": {literal}')
    assert literal in text
    save_file(tensors, str(path), metadata={esio.METADATA_KEY: text})
    with pytest.raises(es.PolicyFileError, match="out of range|overflows"):
        es.load_policy(path)
    done = subprocess.run([sys.executable, "-m", "verify", str(path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr


def test_output_files_follow_the_umask(tmp_path):
    """save_policy made every file 0600 (mkstemp) regardless of the umask."""
    old = os.umask(0o022)
    try:
        es.save_policy(es.ESPolicy(2, (8, 8), (6, 6), seed=0), tmp_path / "a.safetensors")
        os.umask(0o077)
        es.save_policy(es.ESPolicy(2, (8, 8), (6, 6), seed=0), tmp_path / "b.safetensors")
    finally:
        os.umask(old)
    assert (tmp_path / "a.safetensors").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.safetensors").stat().st_mode & 0o777 == 0o600
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# ------------------------------------------------------------------ policy objects
def test_centering_offset_is_a_snapshot_not_the_live_array():
    """Mutating pi.centering.offset moved the equilibrium while the status said centred."""
    pi = es.ESPolicy(2, (16, 16), (8, 8), icnn_bias=True, seed=0)
    theta = pi.get_params()
    base = pi.layout["potential"].offset
    for b in pi.potential_net.layout.blocks:
        if b.name.startswith("b"):
            theta[base + b.offset: base + b.stop] = 0.3
    pi.set_params(theta)
    assert pi.centering.status == "centred"
    before = pi.action(np.zeros(2), np.zeros(2))
    off = pi.centering.offset.copy()
    pi.centering.offset[:] += 1.0
    assert np.array_equal(pi.centering.offset, off)
    assert np.array_equal(pi.action(np.zeros(2), np.zeros(2)), before)


@pytest.mark.parametrize("bad", [np.array([1 + 1j, 2.0]), np.array(["1", "2"]), np.array([True, False]),
                                 [1.0, True], ["1", 2.0], [[0.1, 0.2], [0.3, 1j]]],
                         ids=["complex", "strings", "bools", "list-bool", "list-str", "nested-complex"])
def test_complex_string_and_bool_states_are_refused(bad):
    pi = es.ESPolicy(2, (8, 8), (6, 6), seed=0)
    for call in (lambda: pi.action(bad, np.zeros(2)), lambda: pi.action(np.zeros(2), bad), lambda: pi.potential(bad),
                 lambda: pi.potential_grad(bad), lambda: pi.damping(bad)):
        with pytest.raises(es.InvalidInputError, match="expected real numbers"):
            call()
    assert np.isfinite(pi.action([0.1, 0.2], (0, 0))).all()  # ints and floats, lists and tuples still work


def test_population_action_with_zero_policies_is_a_clear_error():
    pi = es.ESPolicy(2, (8, 8), (6, 6), seed=0)
    with pytest.raises(es.InvalidInputError, match=r"thetas: expected at least one parameter vector"):
        pi.population_action(np.zeros((0, pi.num_params)), np.zeros((0, 2)), np.zeros((0, 2)))
