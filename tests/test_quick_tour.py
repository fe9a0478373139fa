"""The README's "Quick tour for a controls user" runs as written.

The blocks between ``<!-- tour:begin -->`` and ``<!-- tour:end -->`` in README.md are run in
order, in a fresh folder that holds links to the repository's ``tests/`` and ``examples/``
(so the README's relative paths resolve and its outputs, under ``out/``, stay out of the
checkout):

* a ``bash`` block: one command per line (``\\`` continues a line, ``#`` starts a comment),
  only ``es-impedance ...`` (this environment's console script) and ``python ...`` (this
  interpreter), each in a subprocess that must exit 0;
* a ``python`` block: ``exec`` in a fresh namespace, its stdout captured.

Then the facts each step promises are checked on what it printed and wrote (the
certificates passed, the ledger held, the streamed goal was tracked within the stated
bound, the YuMi loopback run reported its tracking error), and every step must be there.
A wrong command, flag or name in the README therefore fails this test
(``test_a_wrong_flag_in_the_tour_fails`` edits one flag in a copy of the text).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- tour:begin -->", "<!-- tour:end -->"
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
PROGRAMS = {"es-impedance": str(Path(sys.executable).with_name("es-impedance")), "python": sys.executable}


@dataclass
class Step:
    kind: str          # "bash" (one command) or "python" (one block)
    text: str          # the command line or the block, as written
    output: str = ""   # what it printed (stdout and stderr)


def tour_blocks(readme: str) -> list[tuple[str, str]]:
    """(language, code) of every fenced block between the tour markers, in order."""
    assert readme.count(BEGIN) == 1 and readme.count(END) == 1, "the tour markers must appear once each"
    section = readme.split(BEGIN, 1)[1].split(END, 1)[0]
    blocks = FENCE.findall(section)
    for lang, _ in blocks:
        assert lang in ("bash", "python"), f"a tour block is {lang!r}; only bash and python blocks can be run"
    return blocks


def commands(block: str) -> list[list[str]]:
    """The argument vectors of a bash block: continuation lines joined, comments dropped."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        argv = shlex.split(line, comments=True)
        if argv:
            out.append(argv)
    return out


def subprocess_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("MPLBACKEND", "Agg")
    return env


def run_tour(readme: str, workdir: Path) -> list[Step]:
    """Run every block of the tour in ``workdir``; AssertionError at the first that fails."""
    for name in ("tests", "examples"):
        link = workdir / name
        if not link.exists():
            link.symlink_to(ROOT / name, target_is_directory=True)
    steps: list[Step] = []
    env = subprocess_env()
    here = os.getcwd()
    os.chdir(workdir)
    try:
        for lang, code in tour_blocks(readme):
            if lang == "python":
                buf = io.StringIO()
                with contextlib.redirect_stdout(buf):
                    exec(compile(code, f"<README tour block {len(steps) + 1}>", "exec"), {"__name__": "__main__"})
                steps.append(Step("python", code, buf.getvalue()))
                continue
            for argv in commands(code):
                assert argv[0] in PROGRAMS, f"the tour runs es-impedance and python commands only, not {argv[0]!r}"
                line = shlex.join(argv)
                r = subprocess.run([PROGRAMS[argv[0]], *argv[1:]], cwd=workdir, env=env, capture_output=True,
                                   text=True, timeout=600)
                assert r.returncode == 0, f"`{line}` exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
                steps.append(Step("bash", line, r.stdout + r.stderr))
    finally:
        os.chdir(here)
    return steps


def floats(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?", text)]


def one(steps: list[Step], predicate, what: str) -> Step:
    found = [s for s in steps if predicate(s)]
    assert len(found) == 1, f"the tour should have exactly one step that {what}; found {len(found)}"
    return found[0]


def has_egm() -> bool:
    try:
        import abb_robot_client  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
@pytest.mark.skipif(not has_egm(), reason="step 6 (es-impedance yumi --loopback) needs the egm extra")
def test_the_quick_tour_runs_as_written(tmp_path):
    steps = run_tour((ROOT / "README.md").read_text(), tmp_path)

    # 1. the URDF loads with the default tool frame (the leaf) and its spec keeps the armature
    load = one(steps, lambda s: s.kind == "python" and "ur5e_like.urdf" in s.text, "loads the URDF")
    assert "tool_frame='tool0'" in load.output and "tool at home:" in load.output, load.output
    spec = json.loads((tmp_path / "out/tour/ur5e.json").read_text())
    assert spec["armature"] == [0.1] and spec["file"].endswith("tests/data/ur5e_like.urdf"), spec

    # 2. the CLI and the classmethod give the same critically damped impedance
    new = one(steps, lambda s: s.kind == "bash" and s.text.startswith("es-impedance new")
              and "ur5e" in s.text, "writes the UR5e-like policy")
    m = re.search(r"K = \[([^\]]+)\] N/m, D = \[([^\]]+)\] N s/m", new.output)
    assert m, new.output
    assert floats(m.group(1)) == [500.0, 500.0, 500.0]
    d_cli = floats(m.group(2))
    py = one(steps, lambda s: s.kind == "python" and "from_impedance" in s.text, "builds the policy in Python")
    m = re.search(r"D = \[([^\]]+)\] N s/m", py.output)
    assert m, py.output
    d_py = floats(m.group(1))
    assert len(d_cli) == len(d_py) == 3 and all(abs(a - b) < 0.06 for a, b in zip(d_cli, d_py)), (d_cli, d_py)
    assert all(80.0 < d < 200.0 for d in d_cli), d_cli  # 2 sqrt(500 Lambda_ii), Lambda_ii of a few kg

    # 3. certified: the policy proved, the controller on this arm passed, nothing failed
    ver = one(steps, lambda s: s.kind == "bash" and " -m verify " in s.text, "certifies")
    assert "--armature 0.1" in ver.text and "ur5e_like.urdf" in ver.text
    assert "result: PASSED (policy PROVED" in ver.output, ver.output[-3000:]
    assert re.search(r"^Controller certificate: (OK|PASSED)", ver.output, re.M), ver.output[-3000:]
    assert not re.search(r"^\s*(FAIL|FAILED|ERROR)\b", ver.output, re.M), ver.output[-3000:]

    # 4. the simulated reach: the energy ledger holds (the script exits 1 on a failed certificate)
    sim = one(steps, lambda s: s.kind == "bash" and "examples/sim_reach.py" in s.text, "runs sim_reach")
    assert re.search(r"^energy ledger: .*\(holds\)$", sim.output, re.M), sim.output[-3000:]
    assert (tmp_path / "out/tour/ur5e_like_reach.png").stat().st_size > 10_000

    # 5. streamed goals: tracked within the bound the README states, the tank never emptied
    stream = one(steps, lambda s: s.kind == "python" and "set_goal" in s.text, "streams goals")
    assert "update(" in stream.text and "max_goal_speed" in stream.text
    m = re.search(r"RMS ([\d.]+) mm, max ([\d.]+) mm, final ([\d.]+) mm; tank ([\d.]+) J", stream.output)
    assert m, stream.output
    rms, top, final, tank = map(float, m.groups())
    assert 0.0 < rms < 3.0 and rms <= top and final < 1.0 and tank > 0.0, m.group(0)

    # 6. the YuMi over the (loopback) wire: certified, then the trajectory followed
    yumi = one(steps, lambda s: s.kind == "bash" and s.text.startswith("es-impedance yumi"), "runs the YuMi")
    assert "--loopback" in yumi.text and "--trajectory" in yumi.text
    assert "certificate: ok" in yumi.output, yumi.output[-3000:]
    m = re.search(r"tracking error \|tool - target\(t\)\| \(measured joints, (\d+) cycles\): RMS ([\d.]+) mm, "
                  r"max ([\d.]+) mm", yumi.output)
    assert m and int(m.group(1)) > 300 and float(m.group(2)) < 10.0, yumi.output[-3000:]
    last = re.search(r"tool distance to the last target \(measured joints\): ([\d.]+) mm", yumi.output)
    assert last and float(last.group(1)) < 5.0, yumi.output[-3000:]


def test_a_wrong_flag_in_the_tour_fails(tmp_path):
    """The runner is not blind: the README's `new` command with one flag misspelt fails at
    that command (steps 1 and 2 run, a few seconds), naming it."""
    readme = (ROOT / "README.md").read_text()
    assert readme.count("--damping-ratio 1 --robot out/tour/ur5e.json") == 1
    broken = readme.replace("--damping-ratio 1 --robot out/tour/ur5e.json", "--damping_ratio 1 --robot out/tour/ur5e.json")
    with pytest.raises(AssertionError, match=r"es-impedance new .*--damping_ratio.* exited 2"):
        run_tour(broken, tmp_path)


def test_the_tour_extraction_finds_every_block():
    blocks = tour_blocks((ROOT / "README.md").read_text())
    langs = [lang for lang, _ in blocks]
    assert langs.count("python") >= 3 and langs.count("bash") >= 3, langs
    argv0 = [argv[0] for lang, code in blocks if lang == "bash" for argv in commands(code)]
    assert set(argv0) <= set(PROGRAMS) and len(argv0) >= 5, argv0
    assert commands("a b \\\n  c  # note\n# only a comment\n\nd 'e f'\n") == [["a", "b", "c"], ["d", "e f"]]
