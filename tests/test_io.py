"""save_policy / load_policy: safetensors + JSON, round trips and every malformed file."""

from __future__ import annotations

import hashlib
import inspect
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

from es_impedance._files import array_sha256
import es_impedance as es
from networks import softplus_bowl, softplus_policy
import es_impedance.policy.files as esio
from es_impedance.exceptions import InvalidInputError, NotCenteredError, PolicyFileError


# ---------------------------------------------------------------------- policies
def biased_policy(dim=2, seed=0, recenter="auto") -> es.ESPolicy:
    pi = es.ESPolicy(dim, (16, 16), (8, 8), icnn_bias=True, seed=seed, recenter=recenter)
    theta = pi.get_params()
    rng = np.random.default_rng(seed + 10)
    base = pi.layout["potential"].offset
    for b in pi.potential_net.layout.blocks:
        if b.name.startswith("b"):
            theta[base + b.offset : base + b.stop] = 0.5 * rng.normal(size=b.size)
    theta[pi.layout["eta"].offset : pi.layout["eta"].stop] = rng.uniform(0.2, 3.0, size=dim)
    pi.set_params(theta)
    return pi




def states(dim, n=300, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, dim)), rng.normal(size=(n, dim))


def assert_same_behaviour(a: es.ESPolicy, b: es.ESPolicy):
    assert np.array_equal(a.get_params(), b.get_params())
    assert a.config() == b.config() and a.centering.status == b.centering.status
    assert np.array_equal(a.centering.offset, b.centering.offset) and a.centering.value == b.centering.value
    x, v = states(a.dim)
    assert np.array_equal(a.action(x, v), b.action(x, v))
    assert np.array_equal(a.action(x[0], v[0]), b.action(x[0], v[0]))
    assert np.array_equal(a.potential(x), b.potential(x))


# ---------------------------------------------------------------------- round trips
@pytest.mark.parametrize("make", [
    lambda: es.ESPolicy(2, seed=3),
    lambda: es.ESPolicy(3, (24, 24), (12, 12), seed=1, smoothing=0.05, eps=0.01, d_min=0.02,
                        eta_bounds=(0.01, 4.0)),
    lambda: biased_policy(2, 0),
    lambda: biased_policy(3, 1),
    lambda: softplus_policy(2, 0),
    lambda: softplus_policy(1, 1),
], ids=["unbiased-2", "unbiased-3-custom", "biased-2", "biased-3", "softplus-2", "softplus-1"])
def test_round_trip(make, tmp_path):
    pi = make()
    path = tmp_path / "p.safetensors"
    es.save_policy(pi, path)
    back = es.load_policy(path)
    assert type(back) is es.ESPolicy and back.recenter_mode == pi.recenter_mode
    assert_same_behaviour(pi, back)
    if pi.needs_centering:
        assert back.centering.status == "centred" and back.potential(np.zeros(pi.dim)) == 0.0


def test_str_path_parent_dirs_overwrite_and_no_leftovers(tmp_path):
    pi = biased_policy(2, 2)
    path = tmp_path / "a" / "b" / "policy.safetensors"
    es.save_policy(pi, str(path))
    es.save_policy(pi, path)  # overwrite
    assert sorted(p.name for p in path.parent.iterdir()) == ["policy.safetensors"]
    assert_same_behaviour(pi, es.load_policy(str(path)))


def test_pending_manual_policy_round_trips_pending(tmp_path):
    pi = biased_policy(2, 4, recenter="manual")
    assert pi.centering.status == "pending"
    es.save_policy(pi, tmp_path / "p.safetensors")
    back = es.load_policy(tmp_path / "p.safetensors")
    assert back.centering.status == "pending" and back.recenter_mode == "manual"
    with pytest.raises(NotCenteredError):
        back.action(np.zeros(2), np.zeros(2))
    assert np.array_equal(back.get_params(), pi.get_params())
    back.recenter()
    pi.recenter()
    assert_same_behaviour(pi, back)


def test_file_is_plain_safetensors_without_pickle(tmp_path):
    pi = biased_policy(2, 0)
    path = tmp_path / "p.safetensors"
    es.save_policy(pi, path)
    tensors = load_file(path)
    assert set(tensors) == {"theta", "centering_offset"}
    assert tensors["theta"].dtype == np.float64 and np.array_equal(tensors["theta"], pi.get_params())
    assert np.array_equal(tensors["centering_offset"], pi.centering.offset)
    # Structure: 8-byte header length, JSON header, raw little-endian tensor bytes - nothing else.
    blob = path.read_bytes()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n])
    data_end = max(v["data_offsets"][1] for k, v in header.items() if k != "__metadata__")
    assert len(blob) == 8 + n + data_end
    meta = json.loads(header["__metadata__"][esio.METADATA_KEY])
    assert meta["format"] == "es_impedance.policy" and meta["format_version"] == 1
    assert meta["class"] == "ESPolicy" and meta["library_version"] == es.__version__
    assert meta["config"] == pi.config() and meta["num_params"] == pi.num_params
    assert meta["centering"]["status"] == "centred"
    assert meta["centering"]["offset"] == pi.centering.offset.tolist()
    source = inspect.getsource(esio)
    for forbidden in ("import pickle", "torch.load", "allow_pickle", "np.load("):
        assert forbidden not in source


#: files written by the library before the package layout changed (main at 0bfca9b), with the
#: action and V_d it computed at X, V: they must load, act alike and save to the same bytes
FORMAT1_FILES = {
    "policy_format1_biased.safetensors": ([-0.8370714729068861, 0.5076483040819432], 0.12027541580078506),
    "policy_format1_plain.safetensors": ([-0.01225361197611096, 0.01602902583748386], 0.0008449999999999999),
}
X, V = np.array([0.12, -0.05]), np.array([0.3, -0.2])


@pytest.mark.parametrize("name", sorted(FORMAT1_FILES))
def test_files_written_before_load_act_alike_and_save_to_the_same_bytes(name, tmp_path):
    path = Path(__file__).parent / "data" / name
    pi = es.load_policy(path)
    u, vd = FORMAT1_FILES[name]
    assert np.allclose(pi.action(X, V), u, rtol=1e-12, atol=1e-15)
    assert float(pi.potential(X)) == pytest.approx(vd, rel=1e-12, abs=1e-15)
    again = tmp_path / "again.safetensors"
    es.save_policy(pi, again)
    if not pi.needs_centering:
        assert again.read_bytes() == path.read_bytes()
    else:  # the same file but for the solve time of the re-centring that loading repeats
        def header(p):
            with safe_open(str(p), framework="numpy") as fh:
                meta = json.loads(fh.metadata()[esio.METADATA_KEY])
            meta["centering"].pop("solve_time")
            meta["sha256"].pop("header")  # covers the solve time
            return meta
        assert header(again) == header(path)
        assert all(np.array_equal(a, b) for a, b in zip(load_file(again).values(), load_file(path).values()))


def test_refuses_to_save_what_it_cannot_rebuild(tmp_path):
    class Sub(es.ESPolicy):
        pass

    with pytest.raises(InvalidInputError, match="ESPolicy"):
        es.save_policy(Sub(2), tmp_path / "p.safetensors")
    with pytest.raises(InvalidInputError, match="ESPolicy"):
        es.save_policy(object(), tmp_path / "p.safetensors")
    with pytest.raises(InvalidInputError, match="path"):
        es.save_policy(es.ESPolicy(2), 42)
    with pytest.raises(PolicyFileError, match="directory"):
        es.save_policy(es.ESPolicy(2), tmp_path)
    assert not (tmp_path / "p.safetensors").exists()


# ---------------------------------------------------------------------- malformed files
def _read(path):
    with safe_open(str(path), framework="numpy") as f:
        meta = dict(f.metadata())
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return json.loads(meta[esio.METADATA_KEY]), tensors


def _write(path, header, tensors, rehash=True):
    if rehash and isinstance(header, dict) and isinstance(header.get("sha256"), dict):
        header["sha256"] = {k: array_sha256(v) for k, v in tensors.items() if v.dtype == np.float64}
        try:  # the header digest as the file format defines it (the edit under test then reaches its own check)
            header["sha256"]["header"] = _header_digest(header)
        except (TypeError, ValueError):
            pass
    text = header if isinstance(header, str) else json.dumps(header)
    save_file(tensors, str(path), metadata={esio.METADATA_KEY: text})


@pytest.fixture(scope="module")
def good_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    out = {}
    for name, pi in (("centred", biased_policy(2, 0)), ("plain", es.ESPolicy(2, seed=1))):
        es.save_policy(pi, d / f"{name}.safetensors")
        out[name] = d / f"{name}.safetensors"
    return out


def _set(path, value):
    def mutate(h, t):
        node = h
        for key in path[:-1]:
            node = node[key]
        if value is _DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return mutate


_DELETE = object()


def _tensor(name, fn):
    def mutate(h, t):
        if fn is _DELETE:
            del t[name]
        else:
            t[name] = fn(t[name])
    return mutate


def _extra(h, t):
    t["evil"] = np.zeros(3)


def _nan_theta(h, t):
    t["theta"] = t["theta"].copy()
    t["theta"][5] = np.nan


def _move_offset(h, t):
    t["centering_offset"] = t["centering_offset"] + 0.05
    h["centering"]["offset"] = t["centering_offset"].tolist()


def _offset_json_only(h, t):
    h["centering"]["offset"] = [o + 1e-3 for o in h["centering"]["offset"]]


def _shrink_icnn(h, t):
    h["config"]["icnn_hidden"] = [16, 15]


MALFORMED = {
    # (base file, mutation, rehash checksums, expected words in the message)
    "wrong format": ("centred", _set(["format"], "other.format"), True, "unknown format"),
    "newer version": ("centred", _set(["format_version"], 2), True, "format_version 2 (written by a newer"),
    "version not int": ("centred", _set(["format_version"], "1"), True, "unsupported format_version"),
    "wrong class": ("centred", _set(["class"], "NFPolicy"), True, "unknown class 'NFPolicy'"),
    "missing field": ("centred", _set(["num_params"], _DELETE), True, "missing ['num_params']"),
    "extra field": ("centred", _set(["surprise"], 1), True, "unexpected ['surprise']"),
    "num_params wrong": ("centred", _set(["num_params"], 591), True, "expected shape (591,)"),
    "num_params not int": ("centred", _set(["num_params"], 592.0), True, "num_params"),
    "config missing key": ("centred", _set(["config", "eps"], _DELETE), True, "missing ['eps']"),
    "config extra key": ("centred", _set(["config", "seed"], 0), True, "unexpected ['seed']"),
    "config dim float": ("centred", _set(["config", "dim"], 2.0), True, "config.dim"),
    "config bias str": ("centred", _set(["config", "icnn_bias"], "yes"), True, "config.icnn_bias"),
    "config bad smoothing": ("centred", _set(["config", "activation", "params", "smoothing"], -1.0), True,
                             "invalid config: smoothing"),
    "config unknown activation": ("centred", _set(["config", "activation", "name"], "swish"), True,
                                  "invalid config: activation: unknown name 'swish'"),
    "config bogus act param": ("centred", _set(["config", "activation", "params", "foo"], 1), True,
                               "invalid config"),
    "config eta reversed": ("centred", _set(["config", "eta_bounds"], [5.0, 0.001]), True, "eta_bounds"),
    "config recenter": ("centred", _set(["config", "recenter"], "sometimes"), True, "config.recenter"),
    "config inconsistent": ("centred", _shrink_icnn, True, "num_params is 592 but the config describes"),
    "config huge": ("centred", _set(["config", "icnn_hidden"], [10**6, 10**6]), True, "does not fit num_params"),
    "layout mismatch": ("centred", _set(["parameter_layout"], []), True, "parameter_layout"),
    "missing theta": ("centred", _tensor("theta", _DELETE), True, "missing ['theta']"),
    "missing offset": ("centred", _tensor("centering_offset", _DELETE), True, "missing ['centering_offset']"),
    "extra tensor": ("centred", _extra, True, "unexpected ['evil']"),
    "offset on plain": ("plain", lambda h, t: t.update(centering_offset=np.zeros(2)), True,
                        "unexpected ['centering_offset']"),
    "float32 theta": ("centred", _tensor("theta", lambda a: a.astype(np.float32)), True, "dtype float64, got float32"),
    "short theta": ("centred", _tensor("theta", lambda a: a[:-1]), True, "expected shape (592,), got (591,)"),
    # the same bytes in another shape: every stored digest (tensors and header) stays valid
    "theta column": ("centred", _tensor("theta", lambda a: a.reshape(-1, 1)), False,
                     "tensor 'theta': expected shape (592,), got (592, 1)"),
    "theta row": ("centred", _tensor("theta", lambda a: a.reshape(1, -1)), False,
                  "tensor 'theta': expected shape (592,), got (1, 592)"),
    "offset row": ("centred", _tensor("centering_offset", lambda a: a.reshape(1, -1)), False,
                   "tensor 'centering_offset': expected shape (2,), got (1, 2)"),
    "nan theta": ("centred", _nan_theta, True, "non-finite value nan at index 5"),
    "corrupted theta": ("centred", _tensor("theta", lambda a: a + 1e-9), False, "sha256"),
    "missing checksums": ("centred", _set(["sha256"], {}), False, "sha256"),
    "tampered offset": ("centred", _move_offset, True, "disagrees with the located minimum"),
    "offset json != tensor": ("centred", _offset_json_only, True, "does not equal the tensor"),
    "tampered value": ("centred", _set(["centering", "value"], 0.5), True, "centering.value 0.5 disagrees"),
    "not_needed on biased": ("centred", _set(["centering", "status"], "not_needed"), True,
                             "unexpected ['centering_offset']"),
    "not_needed on biased, clean": ("centred", lambda h, t: (
        t.pop("centering_offset"), h["centering"].update(status="not_needed", offset=None, value=None)),
        True, "'not_needed' but this potential has biases"),
    "centred on plain": ("plain", _set(["centering", "status"], "pending"), True, "needs no centring"),
    "unknown status": ("centred", _set(["centering", "status"], "maybe"), True, "centering.status"),
    "centering keys": ("centred", _set(["centering", "when"], 0), True, "centering: expected an object"),
    "solver not str": ("centred", _set(["centering", "solver"], 7), True, "centering.solver"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_policy_file(case, good_files, tmp_path):
    base, mutate, rehash, words = MALFORMED[case]
    header, tensors = _read(good_files[base])
    mutate(header, tensors)
    path = tmp_path / "bad.safetensors"
    _write(path, header, tensors, rehash=rehash)
    with pytest.raises(PolicyFileError) as info:
        es.load_policy(path)
    msg = str(info.value)
    assert str(path) in msg and words in msg, msg
    assert isinstance(info.value, ValueError)


def _header_digest(header):
    """The header digest as the file format defines it: SHA-256 of the sorted-key JSON of
    every header field but "sha256"."""
    rest = {k: v for k, v in header.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(rest, sort_keys=True, allow_nan=False).encode()).hexdigest()


#: header edits that pass every other check of load_policy: (base file, path, new value)
HEADER_EDITS = {
    "library_version": ("centred", ["library_version"], "0.0.1"),
    "centering solver": ("centred", ["centering", "solver"], "FORGED"),
    "activation smoothing": ("plain", ["config", "activation", "params", "smoothing"], 4.01),
}


@pytest.mark.parametrize("case", sorted(HEADER_EDITS))
def test_the_header_digest_refuses_an_edit_that_otherwise_validates(case, good_files, tmp_path):
    """A header field edited to a value that validates, the stored digests (tensors and
    header) kept: the header digest refuses the file; with the digest recomputed the same
    edit loads (so only the digest stood in its way). Fails when the header SHA-256 check
    is skipped (the rehashing helper above writes no header digest, so the malformed-file
    table never reaches it)."""
    base, path, value = HEADER_EDITS[case]
    header, tensors = _read(good_files[base])
    assert header["sha256"]["header"] == _header_digest(header)
    _set(path, value)(header, tensors)
    forged = tmp_path / "forged.safetensors"
    _write(forged, header, tensors, rehash=False)
    with pytest.raises(PolicyFileError, match="header does not match its sha256 checksum") as info:
        es.load_policy(forged)
    assert str(forged) in str(info.value)
    header["sha256"]["header"] = _header_digest(header)
    _write(forged, header, tensors, rehash=False)
    back = es.load_policy(forged)
    assert back.num_params == header["num_params"]


def test_a_stripped_header_digest_is_refused(good_files, tmp_path):
    """Deleting the header's own checksum (to dodge it) makes the file look like one written
    before header checksums existed: it is refused unless the caller opts in for a file it
    trusts (allow_legacy=True)."""
    header, tensors = _read(good_files["plain"])
    _set(["config", "activation", "params", "smoothing"], 4.01)(header, tensors)
    del header["sha256"]["header"]
    stripped = tmp_path / "stripped.safetensors"
    _write(stripped, header, tensors, rehash=False)
    with pytest.raises(PolicyFileError, match="carries no sha256 checksum"):
        es.load_policy(stripped)
    assert es.load_policy(stripped, allow_legacy=True).potential_net.activation.params["smoothing"] == 4.01


def test_unmodified_rewrite_still_loads(good_files, tmp_path):
    # The malformed cases above are faithful rewrites: without a mutation they load.
    for base in ("centred", "plain"):
        header, tensors = _read(good_files[base])
        _write(tmp_path / f"{base}.safetensors", header, tensors)
        assert_same_behaviour(es.load_policy(good_files[base]), es.load_policy(tmp_path / f"{base}.safetensors"))


@pytest.mark.parametrize("case", ["empty", "random", "truncated", "appended", "header only"])
def test_not_a_safetensors_file(case, good_files, tmp_path):
    blob = good_files["centred"].read_bytes()
    data = {
        "empty": b"",
        "random": np.random.default_rng(0).bytes(300),
        "truncated": blob[: len(blob) // 2],
        "appended": blob + b"\x00" * 8,
        "header only": blob[:8],
    }[case]
    path = tmp_path / "bad.safetensors"
    path.write_bytes(data)
    with pytest.raises(PolicyFileError, match="not a valid safetensors file") as info:
        es.load_policy(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("metadata,words", [
    (None, "no 'es_impedance' metadata"),
    ({"other": "x"}, "no 'es_impedance' metadata"),
    ({"es_impedance": "{not json"}, "is not valid JSON"),
    ({"es_impedance": "[1, 2]"}, "expected a JSON object, got list"),
    ({"es_impedance": '{"format": NaN}'}, "is not valid JSON"),
])
def test_bad_metadata(metadata, words, tmp_path):
    path = tmp_path / "bad.safetensors"
    save_file({"theta": np.zeros(3)}, str(path), metadata=metadata)
    with pytest.raises(PolicyFileError) as info:
        es.load_policy(path)
    assert words in str(info.value) and str(path) in str(info.value)


def test_missing_file_directory_and_bad_path(tmp_path):
    with pytest.raises(PolicyFileError, match="no such file") as info:
        es.load_policy(tmp_path / "nope.safetensors")
    assert "nope.safetensors" in str(info.value)
    with pytest.raises(PolicyFileError, match="not a regular file"):
        es.load_policy(tmp_path)
    with pytest.raises(InvalidInputError, match="path"):
        es.load_policy(None)
    with pytest.raises(InvalidInputError, match="path"):
        es.load_policy(b"p.safetensors")
