"""Small things a user meets first: the yumi command's logging touches only the
``es_impedance`` loggers, ``dir(es)`` lists the lazy names, RobotModel's repr is one line,
``es-impedance new`` takes the spring stiffness and damping floor (checked), and
``python -m verify --help`` states the rate the EGM app runs at."""

from __future__ import annotations

import logging
import re
import subprocess
import sys

import numpy as np
import pytest

import es_impedance as es
from es_impedance import cli


@pytest.fixture
def restore_logging():
    root, ours = logging.getLogger(), logging.getLogger("es_impedance")
    saved = (root.level, list(root.handlers), ours.level, list(ours.handlers))
    yield
    root.setLevel(saved[0])
    root.handlers[:] = saved[1]
    ours.setLevel(saved[2])
    ours.handlers[:] = saved[3]


def test_yumi_configures_only_the_es_impedance_logger(tmp_path, capsys, restore_logging):
    """`es-impedance yumi` sets up logging before it loads the policy (here: a missing file,
    exit 2). Afterwards an INFO record of another library (OpenGL logs one on import) is not
    printed, while the package's INFO records are."""
    logging.getLogger().handlers[:] = []  # as in a fresh process (pytest adds its own; restored after)
    logging.getLogger().setLevel(logging.WARNING)
    root_level, root_handlers = logging.getLogger().level, list(logging.getLogger().handlers)
    code = cli.main(["yumi", "--policy", str(tmp_path / "missing.safetensors"), "--loopback", "--robot-port", "0"])
    assert code == 2
    capsys.readouterr()
    assert logging.getLogger().level == root_level and logging.getLogger().handlers == root_handlers
    logging.getLogger("OpenGL.acceleratesupport").info("No OpenGL_accelerate module loaded")
    logging.getLogger("es_impedance.egm").info("feedback back: resuming")
    err = capsys.readouterr().err
    assert "OpenGL" not in err
    assert re.search(r"INFO es_impedance\.egm: feedback back: resuming", err), err


def test_configure_logging_replaces_its_own_handler_and_checks_the_level(restore_logging):
    from es_impedance.egm.app import configure_logging

    ours = logging.getLogger("es_impedance")
    before = len(ours.handlers)
    configure_logging("info")
    configure_logging("WARNING")
    assert len(ours.handlers) == before + 1 and ours.level == logging.WARNING
    with pytest.raises(ValueError, match="log level"):
        configure_logging("LOUD")


def test_dir_lists_the_lazy_public_names():
    names = dir(es)
    for name in ("load_robot", "EnergyTank", "load_policy", "save_policy", "locate_minimum", "RobotModel",
                 "CartesianESController", "ESPolicy"):
        assert name in names, name
    assert set(es.__all__) <= set(names)


def test_robot_model_repr_is_one_short_line():
    arm = es.load_robot("yumi_right")
    text = repr(arm)
    assert "\n" not in text and len(text) < 200, text
    assert text.startswith("RobotModel(name='yumi_right', nq=7, tool_frame='yumi_tool_r', model=")
    assert str(arm.mjcf_path) in text


def test_new_takes_stiffness_and_d_min(tmp_path, capsys):
    out = tmp_path / "p.safetensors"
    assert cli.main(["new", "--dim", "3", "--stiffness", "400", "--stiffness-bounds", "1", "1000", "--d-min", "30",
                     "--out", str(out)]) == 0
    pi = es.load_policy(out)
    assert np.allclose(pi.stiffness, [400.0] * 3)  # the diagonal of S (N/m)
    assert pi.eta_bounds == (1.0, 1000.0) and pi.damping_net.d_min == 30.0
    assert cli.main(["new", "--dim", "2", "--stiffness", "2", "3", "--out", str(out)]) == 0
    assert np.allclose(es.load_policy(out).stiffness, [2.0, 3.0])
    # the defaults are the constructor's
    assert cli.main(["new", "--dim", "2", "--out", str(out)]) == 0
    ref = es.ESPolicy(2)
    got = es.load_policy(out)
    assert np.array_equal(got.get_params(), ref.get_params()) and got.eta_bounds == ref.eta_bounds
    assert got.damping_net.d_min == ref.damping_net.d_min
    capsys.readouterr()


@pytest.mark.parametrize("argv, match", [
    (["--stiffness", "400"], r"--stiffness: expected values in --stiffness-bounds \[0.001, 5\] N/m, got 400"),
    (["--stiffness", "1", "2"], r"--stiffness: expected 1 or --dim = 3 values"),
    (["--stiffness", "nan"], r"--stiffness: expected values in"),
    (["--stiffness-bounds", "5", "1"], r"--stiffness-bounds: expected finite 0 < LO < HI"),
    (["--d-min", "0"], r"--d-min: expected a finite damping floor > 0"),
    (["--d-min", "inf"], r"--d-min: expected a finite damping floor > 0"),
])
def test_new_refuses_bad_stiffness_and_d_min(tmp_path, capsys, argv, match):
    out = tmp_path / "p.safetensors"
    assert cli.main(["new", "--dim", "3", *argv, "--out", str(out)]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()


def test_every_new_flag_has_help():
    import argparse

    parser = cli.build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    actions = [a for a in subs["new"]._actions if a.option_strings and a.dest != "help"]
    assert {"--stiffness", "--stiffness-bounds", "--d-min"} <= {o for a in actions for o in a.option_strings}
    assert [a.option_strings[0] for a in actions if not (a.help or "").strip()] == []


def test_verify_help_states_the_rate_the_egm_app_runs_at():
    from es_impedance.egm.admittance import VirtualModelConfig
    from es_impedance.egm.safety import SafetyConfig

    rate = VirtualModelConfig().substeps / SafetyConfig().period
    text = subprocess.run([sys.executable, "-m", "verify", "--help"], capture_output=True, text=True, check=True).stdout
    text = " ".join(text.split())
    m = re.search(r"`es-impedance yumi` runs its controller at (\d+) Hz: (\d+) virtual-model substeps per "
                  r"([\d.]+) ms EGM period", text)
    assert m, text
    assert float(m.group(1)) == pytest.approx(rate)
    assert int(m.group(2)) == VirtualModelConfig().substeps and float(m.group(3)) == 1e3 * SafetyConfig().period


def test_the_default_log_handler_follows_sys_stderr(monkeypatch):
    """configure_logging's default handler writes to the sys.stderr of the moment: a stderr
    replaced (and the old one closed) after the call neither loses the record nor raises a
    "Logging error" (fails with a handler bound to the stderr of the call)."""
    import io
    import logging

    from es_impedance.egm.app import configure_logging

    old = io.StringIO()
    monkeypatch.setattr("sys.stderr", old)
    handler = configure_logging("INFO")
    try:
        old.close()
        new = io.StringIO()
        monkeypatch.setattr("sys.stderr", new)
        monkeypatch.setattr(logging, "raiseExceptions", True)
        logging.getLogger("es_impedance.test").info("where does this go")
        text = new.getvalue()
        assert "where does this go" in text and "Logging error" not in text and "Traceback" not in text, text
    finally:
        logging.getLogger("es_impedance").removeHandler(handler)
        logging.getLogger("es_impedance").setLevel(logging.NOTSET)
