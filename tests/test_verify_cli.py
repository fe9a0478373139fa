"""``python -m verify CHECKPOINT [--json OUT]``: prints a readable certificate and exits
0 (all checks pass), 1 (a check failed) or 2 (bad arguments or file)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import es_impedance as es
import verify
from verify.__main__ import main

REPO = Path(__file__).resolve().parents[1]

def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "verify", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def good_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "good.safetensors"
    es.save_policy(es.ESPolicy(2, (6, 6), (4,), seed=3), path)
    return path


@pytest.fixture(scope="module")
def pending_file(tmp_path_factory) -> Path:
    """A biased policy whose minimum was never located: it refuses to act."""
    pi = es.ESPolicy(2, (6,), (4,), icnn_bias=True, seed=1, recenter="manual")
    theta = pi.get_params()
    theta[: pi.potential_net.num_params] += 0.3
    pi.set_params(theta)
    path = tmp_path_factory.mktemp("cli") / "pending.safetensors"
    es.save_policy(pi, path)
    return path


def test_cli_passes_a_good_policy_and_writes_json(good_file, tmp_path):
    out = tmp_path / "cert.json"
    proc = run_cli(str(good_file), "--json", str(out), "--budget", "quick")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "result: PROVED" in proc.stdout  # a stock ESPolicy: every condition follows from its structure
    for name in verify.CHECK_NAMES:
        assert name in proc.stdout
    cert = verify.Certificate.from_json(out.read_text())
    assert cert.ok and cert.proved and set(cert.checks) == set(verify.CHECK_NAMES)
    assert cert.policy_sha256 == verify.file_sha256(good_file)


def test_cli_exits_1_when_a_check_fails(pending_file, tmp_path, capsys):
    out = tmp_path / "cert.json"
    code = main([str(pending_file), "--json", str(out), "--budget", "quick"])
    text = capsys.readouterr().out
    assert code == 1
    assert "FAILED" in text and "minimum_at_goal" in text and "pending" in text
    data = json.loads(out.read_text())
    assert data["ok"] is False
    assert not data["checks"]["minimum_at_goal"]["passed"]


def test_cli_exits_2_for_missing_file(tmp_path, capsys):
    assert main([str(tmp_path / "nope.safetensors")]) == 2
    assert "cannot load" in capsys.readouterr().err


def test_cli_exits_2_for_a_garbage_file(tmp_path, capsys):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00\x01not a policy" * 10)
    assert main([str(bad)]) == 2
    assert "cannot load" in capsys.readouterr().err


def test_cli_exits_2_for_a_truncated_file(good_file, tmp_path, capsys):
    data = good_file.read_bytes()
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(data[: len(data) // 2])
    assert main([str(cut)]) == 2
    assert "cannot load" in capsys.readouterr().err


def test_cli_exits_2_when_the_json_cannot_be_written(good_file, tmp_path, capsys):
    target = tmp_path / "missing_dir" / "sub" / "cert.json"
    assert main([str(good_file), "--json", str(target), "--budget", "quick"]) == 2
    captured = capsys.readouterr()
    # validated before any check runs: nothing was certified, one line on stderr
    assert "--json" in captured.err and "does not exist" in captured.err and captured.err.count("\n") == 1
    assert "Certificate" not in captured.out


@pytest.mark.parametrize("argv", [[], ["a.safetensors", "--budget", "huge"], ["a.safetensors", "--seed", "x"]])
def test_cli_exits_2_for_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_cli_subprocess_bad_arguments():
    proc = run_cli()
    assert proc.returncode == 2 and "usage" in proc.stderr.lower()
