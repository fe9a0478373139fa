"""A training run never loses or blocks its directory: arguments validated before anything is
written, non-run directories refused, the state saved atomically as one file (an interrupt
at EVERY write point resumes to the uninterrupted result; the old two-file layout does not),
truncated log lines dropped with a warning, Ctrl-C = one line and exit 130, --help defaults,
ETA in the progress line."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from es_impedance._files import array_sha256
import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import read_log, read_state, saved_iteration, train

run_loop = importlib.import_module("es_impedance.learn.run_loop")  # the loop of a run (it saves the state)
run_dir = importlib.import_module("es_impedance.learn.run_dir")  # files, state and lock of a run

TIMING = ("wall_s", "elapsed_s")
FAST = {"horizon": 10}  # a short block episode: the file layer is what is tested
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


# ---------------------------------------------------------------------- validation before writing
@pytest.mark.parametrize("argv, named", [
    (["--iterations", "0"], "iterations"),
    (["--num-elites", "20"], "num_elites"),
    (["--workers", "2"], "num_workers"),
    (["--start", "rigth"], "start"),
    (["--start", "0.4,9"], "start"),
    (["--init-std", "-1"], "init_std"),
])
def test_a_bad_argument_writes_nothing(tmp_path, capsys, argv, named):
    out = tmp_path / "run"
    assert main(["train", "block2d", "--out", str(out), "--iterations", "1", *argv]) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()  # a typo does not leave a run.json that blocks the directory
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "block2d", "--out", str(empty), "--iterations", "1", *argv]) == 2
    assert list(empty.iterdir()) == []


def test_bad_library_arguments_write_nothing(tmp_path):
    for kwargs, named in (({"task_kwargs": {"strat": "right"}}, "task_kwargs"),
                          ({"task_kwargs": {"horizon": 0}}, "horizon"),
                          ({"policy_kwargs": {"icnn_hidden": [0]}}, "icnn_hidden"),
                          ({"backend": "dask"}, "backend")):
        with pytest.raises(ValueError, match=named):
            train(tmp_path / "r", "block2d", iterations=1, **kwargs)
        assert not (tmp_path / "r").exists()
    (tmp_path / "f").write_text("x")
    with pytest.raises(InvalidInputError, match="not a directory"):
        train(tmp_path / "f", "block2d", iterations=1)


def test_a_directory_that_is_not_a_run_is_refused(tmp_path, capsys):
    other = tmp_path / "data"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["train", "block2d", "--out", str(other), "--iterations", "1"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"] and (other / "notes.txt").read_text() == "mine"
    # a run whose run.json is gone: its settings are unknown, resuming would guess them
    run = tmp_path / "run"
    train(run, "block2d", seed=3, iterations=2, stop_after=1, task_kwargs=FAST)
    (run / "run.json").unlink()
    with pytest.raises(InvalidInputError, match="no run.json"):
        train(run, "block2d", seed=3, iterations=2, task_kwargs=FAST)
    assert saved_iteration(run) == 1 and not (run / "run.json").exists()


def test_a_different_configuration_is_refused_not_continued(tmp_path):
    run = tmp_path / "run"
    train(run, "block2d", seed=3, iterations=2, stop_after=1, task_kwargs=FAST)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    for kwargs in ({"seed": 4}, {"task_kwargs": {"horizon": 21}}, {"task_kwargs": {**FAST, "start": "right"}}):
        args = {"seed": 3, "task_kwargs": FAST, **kwargs}
        with pytest.raises(InvalidInputError, match="different run"):
            train(run, "block2d", iterations=2, **args)
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_a_setting_only_the_stored_run_has_is_named(tmp_path):
    """A run.json of another library version with a setting this one lacks (even one whose
    value is None) is refused with a message naming it, not an empty difference."""
    run = tmp_path / "run"
    train(run, "block2d", seed=3, iterations=2, stop_after=1, task_kwargs=FAST)
    doc = json.loads((run / "run.json").read_text())
    doc["config"]["future_setting"] = None
    (run / "run.json").write_text(json.dumps(doc))
    with pytest.raises(InvalidInputError, match=r"differs in \['future_setting'\]: stored \[None\], requested \['<absent>'\]"):
        train(run, "block2d", seed=3, iterations=2, task_kwargs=FAST)


# ---------------------------------------------------------------------- interrupts at every point
class _Interrupt:
    """Raises KeyboardInterrupt at the n-th write point; ``kill`` also leaves what a killed
    process leaves there (a temporary file; a last log line cut in the middle)."""

    def __init__(self, n: int, kill: bool) -> None:
        self.n, self.kill, self.count, self.hit = n, kill, 0, None

    def __call__(self, point: str, path: Path) -> None:
        self.count += 1
        if self.count - 1 != self.n:
            return
        self.hit = (point, path.name)
        if self.kill and point == "tmp-written":
            shutil.copy(path, path.with_name(path.name.rsplit(".", 2)[0] + ".killed.tmp"))
        if self.kill and point == "appended" and path.name == "log.jsonl":
            data = path.read_bytes()
            path.write_bytes(data[: len(data) - 25])  # the last row loses its end and its newline
        raise KeyboardInterrupt


def _count_points(tmp_path, validation: int = 0) -> int:
    counter = _Interrupt(-1, False)
    run_dir.on_write = counter
    try:
        train(tmp_path / f"count{validation}", "block2d", seed=2, iterations=2, task_kwargs=FAST, validation=validation)
    finally:
        run_dir.on_write = None
    return counter.count


def _interrupt_everywhere(tmp_path, kill: bool, stop_at_first: bool = False, validation: int = 0) -> list[str]:
    """Interrupt a 2-iteration run at each write point, resume it, compare with an
    uninterrupted run; returns the problems found (empty: every point resumed exactly)."""
    V = {"validation": validation}
    ref = train(tmp_path / "ref", "block2d", seed=2, iterations=2, task_kwargs=FAST, **V)
    ref_best = es.load_policy(tmp_path / "ref" / "best.safetensors").get_params()
    problems = []
    for n in range(_count_points(tmp_path, validation)):
        out = tmp_path / f"{'kill' if kill else 'int'}{n}"
        hook = _Interrupt(n, kill)
        run_dir.on_write = hook
        try:
            with pytest.raises(KeyboardInterrupt):
                train(out, "block2d", seed=2, iterations=2, task_kwargs=FAST, **V)
        finally:
            run_dir.on_write = None
        try:
            with pytest.warns(RuntimeWarning, match="log.jsonl") if kill and hook.hit == ("appended", "log.jsonl") \
                    else _no_warning():
                res = train(out, "block2d", seed=2, iterations=2, task_kwargs=FAST, **V)
        except InvalidInputError as exc:
            problems.append(f"point {n} {hook.hit}: refused ({exc})")
            if stop_at_first:
                break
            continue
        checks = {
            "log": strip(read_log(out)) == strip(ref.rows),
            "final": np.array_equal(res.final_params, ref.final_params),
            "best": np.array_equal(es.load_policy(out / "best.safetensors").get_params(), ref_best),
            "summary": json.loads((out / "summary.json").read_text())["final_mean"] == ref.final_evaluation,
            "validated": not validation or (np.array_equal(res.validated_params, ref.validated_params)
                                            and np.array_equal(es.load_policy(out / "validated.safetensors").get_params(),
                                                               ref.validated_params)),
            "no temporary files": not [p for p in out.iterdir() if p.name.endswith(".tmp")],
            "csv rows": len((out / "log.csv").read_text().splitlines()) == 3,
        }
        problems += [f"point {n} {hook.hit}: {k} differs" for k, ok in checks.items() if not ok]
    return problems


class _no_warning:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("error", RuntimeWarning)

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)


def test_ctrl_c_at_every_write_point_resumes_to_the_uninterrupted_run(tmp_path):
    assert _count_points(tmp_path) >= 20  # run.json, logs, best, state, final, summary: each step
    assert _interrupt_everywhere(tmp_path, kill=False) == []


def test_ctrl_c_at_every_write_point_of_a_validated_run_resumes(tmp_path):
    assert _count_points(tmp_path, 2) > _count_points(tmp_path)  # validated.safetensors: its own writes
    assert _interrupt_everywhere(tmp_path, kill=False, validation=2) == []


def test_a_kill_at_every_write_point_resumes_to_the_uninterrupted_run(tmp_path):
    # leftover temporary files and a last log line cut in the middle
    assert _interrupt_everywhere(tmp_path, kill=True) == []


def _legacy_save_state(out, name, state, validating):
    """The broken fixture: the former layout, tensors and their JSON in two files written
    one after the other (format 1, before the optimiser registry: the CEM's state under "cem")."""
    import math

    from safetensors.numpy import save

    assert name == "cem" and not validating
    algo, best = state.optimizer, state.best
    arrays, meta = algo.state()
    arrays["best_theta"] = np.asarray(state.best_theta, dtype=np.float64)
    arrays = {k: np.ascontiguousarray(v, dtype="<f8") for k, v in arrays.items()}
    run_dir.atomic_write(out / "state.safetensors", save(arrays))
    doc = {"format": "es_impedance.train.state", "format_version": 1, "iteration": algo.iteration, "cem": meta,
           "best": {**best, "return": best["return"] if math.isfinite(best["return"]) else None},
           "elapsed_s": state.elapsed, "sha256": {k: array_sha256(v) for k, v in arrays.items()}}
    run_dir.write_json(out / "state.json", doc)


def test_the_two_file_state_layout_fails_the_interrupt_test(tmp_path, monkeypatch):
    monkeypatch.setattr(run_loop, "save_state", _legacy_save_state)
    problems = _interrupt_everywhere(tmp_path, kill=False, stop_at_first=True)
    assert problems and all("refused" in p and "damaged" in p for p in problems), problems


def test_a_run_of_the_two_file_layout_still_resumes(tmp_path, monkeypatch):
    ref = train(tmp_path / "ref", "block2d", seed=2, iterations=3, task_kwargs=FAST)
    with monkeypatch.context() as m:
        m.setattr(run_loop, "save_state", _legacy_save_state)
        train(tmp_path / "old", "block2d", seed=2, iterations=3, stop_after=2, task_kwargs=FAST)
    assert (tmp_path / "old" / "state.json").exists() and read_state(tmp_path / "old")["iteration"] == 2
    res = train(tmp_path / "old", "block2d", seed=2, iterations=3, task_kwargs=FAST)
    assert res.resumed_from == 2 and np.array_equal(res.final_params, ref.final_params)
    assert not (tmp_path / "old" / "state.json").exists()  # rewritten as one file


# ---------------------------------------------------------------------- logs
def test_a_truncated_last_log_line_is_dropped_with_a_warning_naming_the_file(tmp_path):
    run = tmp_path / "run"
    train(run, "block2d", seed=1, iterations=2, task_kwargs=FAST)
    path = run / "log.jsonl"
    text = path.read_text()
    path.write_text(text + text.splitlines()[0][:30])
    with pytest.warns(RuntimeWarning, match=str(path).replace("\\", "\\\\")):
        rows = read_log(run)
    assert len(rows) == 2
    lines = text.splitlines()
    path.write_text(lines[0][:30] + "\n" + lines[1] + "\n")  # damage before the last line: refused
    with pytest.raises(InvalidInputError, match="line 1"):
        read_log(run)


# ---------------------------------------------------------------------- command line
def test_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for shown in ("--seed SEED seeds the policy initialisation, the search and evaluations (default: 0)",
                  "(default: 100)", "(default: 15)", "(default: 3)", "(default: local)", "(default: block2d 0.02, peg 0.05; with --paper 0"):
        assert shown in text, shown


def test_progress_line_has_an_eta(tmp_path, capsys):
    assert main(["train", "block2d", "--iterations", "2", "--out", str(tmp_path / "r")]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "/2" in ln]
    assert len(lines) == 2 and "ETA" in lines[0] and lines[1].rstrip().endswith("ETA 0m00s")


def test_ctrl_c_prints_one_line_and_exits_130(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "es_impedance.cli", "train", "block2d", "--iterations", "100000", "--out", str(out),
           "--quiet", "--paper"]  # --paper: the settings of train()'s defaults, so the API call below resumes it
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    # SIGINT ignored in the child, as for a background job of a non-interactive shell (CI):
    # the CLI must still stop on Ctrl-C
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 120
        while saved_iteration(out) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    saved = saved_iteration(out)
    assert stderr == f"interrupted at iteration {saved}; run the same command to resume\n"
    assert saved >= 2 and stdout == ""
    res = train(out, "block2d", iterations=saved + 1)  # the same run resumes
    assert res.resumed_from == saved and [r["iteration"] for r in read_log(out)] == list(range(saved + 1))


def test_a_second_process_training_in_the_same_directory_is_refused(tmp_path):
    run = tmp_path / "run"
    train(run, "block2d", seed=3, iterations=2, stop_after=1, task_kwargs=FAST)
    holder = subprocess.Popen(  # another process holding the directory's lock, as a running train does
        [sys.executable, "-c", "import fcntl, sys, time\nf = open(sys.argv[1], 'a+')\n"
         "fcntl.flock(f.fileno(), fcntl.LOCK_EX)\nprint('locked', flush=True)\ntime.sleep(60)\n",
         str(run / run_dir.LOCK_FILE)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = {p.name: p.read_bytes() for p in run.iterdir()}
        with pytest.raises(InvalidInputError, match="another process is training"):
            train(run, "block2d", seed=3, iterations=2, task_kwargs=FAST)
        assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # nothing touched
    finally:
        holder.kill()
        holder.wait()
    res = train(run, "block2d", seed=3, iterations=2, task_kwargs=FAST)  # the lock died with its process
    assert res.resumed_from == 1
    again = train(run, "block2d", seed=3, iterations=3, task_kwargs=FAST)  # sequential calls in one process
    assert again.resumed_from == 2
