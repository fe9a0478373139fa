"""The run directory of a CEM training run (:func:`~es_impedance.learn.train`): its files,
atomic writes, the resumable state, the iteration log and the directory lock.

The run directory holds::

    run.json            task, seed, CEM settings, task/policy arguments (checked on resume)
    log.csv, log.jsonl  one row per iteration (same fields)
    state.safetensors   the resumable state as ONE file: CEM mean and std, best sample
                        (float64 tensors) and, in its header, the iteration, CEM generator
                        state, best return and tensor checksums
    init.safetensors    the warm-start policy (``init_from``; its SHA-256 is in run.json)
    best.safetensors    best sample so far (save_policy)
    validated.safetensors  the validated CEM mean (with validation)
    final.safetensors   the final CEM mean (save_policy), written when the run completes
    summary.json        final evaluation of the mean and of the best sample

Nothing is pickled. Calling ``train`` again on the same directory resumes after the last
completed iteration and gives exactly the rows an uninterrupted run would (apart from
the wall-clock columns); a larger ``iterations`` extends a finished run.

A run never loses or blocks its directory:

* every argument is validated (task and policy settings, CEM settings, backend) before
  anything is written into ``out``; a directory that exists, is not empty and holds no
  ``run.json`` (not a run, or a run whose run.json was removed) is refused, and so is a
  run.json of a different configuration: nothing is ever silently continued;
* every file is replaced atomically (temporary file, fsync, rename) and the resumable state
  is one file, so an interruption at any point (Ctrl-C, a kill, a crash) leaves either the
  previous or the new state; rows logged after the last saved state are dropped on resume,
  a truncated last line of log.jsonl (a write cut short) is dropped with a warning naming
  the file, and temporary files of an interrupted write are removed;
* runs of the earlier two-file layout (state.json + state.safetensors) still resume;
* one process at a time trains in a directory (an OS lock on ``.run.lock``, released when the
  process ends, even by a crash): a second one is refused with a message.
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from safetensors import SafetensorError

from .. import __version__
from .._files import array_sha256
from ..exceptions import InvalidInputError
from .backends import EvaluationBackend, check_backend_args
from .cem import CEM
from .tasks import make_policy, make_task_config
from .validation import Validation

if TYPE_CHECKING:
    from .train import TrainConfig

__all__ = ["LOCK_FILE", "LOG_FIELDS", "RUN_FILES", "read_log", "read_state", "saved_iteration"]

RUN_FORMAT = "es_impedance.train"
RUN_FORMAT_VERSION = 2  # 2: the state is one file (state.safetensors with its JSON in the header)
STATE_METADATA_KEY = "es_impedance.train.state"
#: the record of a run with restarts (:mod:`es_impedance.learn.restarts`); a plain train refuses its directory
RESTARTS_FILE = "restarts.json"
#: Files of a run directory (the temporary files of their atomic writes are ".NAME.*.tmp").
RUN_FILES = ("run.json", "log.csv", "log.jsonl", "state.safetensors", "state.json", "best.safetensors",
             "validated.safetensors", "final.safetensors", "summary.json", "init.safetensors")
LOCK_FILE = ".run.lock"  # held (flock) by the process training in the directory
#: Test hook: called as ``_on_write(point, path)`` at every step of every write into a run
#: directory (points "begin", "tmp-written", "replaced", "appended"); None in normal use.
_on_write: Callable[[str, Path], None] | None = None

LOG_FIELDS = (
    "iteration", "mean_return", "std_return", "min_return", "max_return", "elite_return",
    "success_rate", "success_depth_rate", "success_distance_rate",
    "mean_policy_return", "mean_policy_success", "mean_policy_success_distance",
    "mean_policy_final_distance", "best_return", "cem_std_mean", "redraws", "still_rejected",
    "clipped_fraction", "wall_s", "elapsed_s", "mean_policy_success_rate",
    "validation_success_rate", "validation_return",
)


def _point(point: str, path) -> None:
    if _on_write is not None:
        _on_write(point, Path(path))


def _save_policy(policy, path: Path) -> None:
    from ..policy.files import save_policy

    _point("begin", path)
    save_policy(policy, path)  # atomic (temporary file + rename)
    _point("replaced", path)


def _atomic_write(path: Path, data: bytes) -> None:
    from .._files import temp_beside

    _point("begin", path)
    fd, tmp = temp_beside(path)  # mode from the umask, like any file the user creates
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        _point("tmp-written", tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _point("replaced", path)


def _is_temporary(name: str) -> bool:
    """A temporary file of an atomic write of one of :data:`RUN_FILES`."""
    return name.endswith(".tmp") and any(name.startswith(f".{f}.") for f in RUN_FILES)


def _preflight(out, config: TrainConfig, backend, num_workers) -> Path:
    """Validate everything a run needs before anything is written into ``out``: the task's
    config fields, the policy arguments, the backend settings, and the directory itself
    (a file, a non-empty directory that is not a run, an unreadable or different run.json
    are refused). Writes nothing."""
    if isinstance(out, bool) or not isinstance(out, (str, os.PathLike)) or str(out) == "":
        raise InvalidInputError(f"out: expected a directory path, got {out!r}")
    out = Path(out)
    make_task_config(config.task, config.task_kwargs)  # every field and value of the task
    make_policy(config.task, config.seed, config.policy_kwargs)
    if not isinstance(backend, EvaluationBackend):
        check_backend_args(backend, num_workers)
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"out: {out} exists and is not a directory")
    if out.is_dir():
        if (out / RESTARTS_FILE).exists():
            raise InvalidInputError(f"out: {out} is a run with restarts ({RESTARTS_FILE}): resume it with the same "
                                    "--restarts (es_impedance.learn.restarts.train_with_restarts)")
        entries = [e.name for e in out.iterdir() if not _is_temporary(e.name) and e.name != LOCK_FILE]
        if entries and "run.json" not in entries:
            ours = sorted(set(entries) & set(RUN_FILES))
            what = (f"it holds {ours} of a run but no run.json, so its settings are unknown and it cannot be resumed"
                    if ours else f"it is not empty ({len(entries)} entries, e.g. {sorted(entries)[:3]}) and is not a run")
            raise InvalidInputError(f"out: {out}: {what}; use a new or empty directory")
        if entries:
            _stored_run_config(out, config)
    return out


def _stored_run_config(out: Path, config: TrainConfig) -> dict:
    """Read out/run.json; refuse an unreadable one or one of a different configuration
    (only ``cem.iterations`` may differ)."""
    path = out / "run.json"
    mine = config.to_dict()
    try:
        stored = json.loads(path.read_text())
        if stored.get("format") != RUN_FORMAT:
            raise ValueError("not a training run")
        theirs = stored["config"]
        if not isinstance(theirs, dict):
            raise TypeError("config is not an object")
        theirs = {"starts": 1, "validation": 0, "validation_every": 1, "validation_scenes": [], "init_sha256": None,
                  "start_score": "mean", "success_bonus": 0.0, **theirs}  # runs written before robust CEM / validation / scores
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InvalidInputError(f"out: {out} holds an unreadable run.json ({exc}); use an empty directory") from None
    a = {**theirs, "cem": {**theirs.get("cem", {}), "iterations": None}}
    b = {**mine, "cem": {**mine["cem"], "iterations": None}}
    if a != b:
        missing = "<absent>"  # a setting only one side has (a run.json of another library version)
        diff = sorted(k for k in set(a) | set(b) if a.get(k, missing) != b.get(k, missing))
        raise InvalidInputError(
            f"out: {out} holds a different run (differs in {diff}: stored {[a.get(k, missing) for k in diff]}, "
            f"requested {[b.get(k, missing) for k in diff]}); use another directory to start a new run"
        )
    return theirs


def _write_json(path: Path, obj) -> None:
    _atomic_write(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


_LOCKS: dict[str, object] = {}  # run directory -> the open lock file this process holds


def _lock_run(out: Path) -> None:
    """Hold an exclusive lock on ``out/.run.lock`` (flock: released by the OS when the process
    ends, so a crash never leaves a stale lock); a second process training in the same
    directory is refused instead of interleaving its writes."""
    import fcntl

    key = str(out.resolve())
    _unlock_run(out)  # this process's lock of an earlier call (sequential calls are fine)
    f = open(out / LOCK_FILE, "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise InvalidInputError(f"out: another process is training in {out} (it holds {LOCK_FILE}); wait for it to "
                                "finish or stop it, or use another directory") from None
    _LOCKS[key] = f


def _unlock_run(out) -> None:
    f = _LOCKS.pop(str(Path(out).resolve()), None)
    if f is not None:
        f.close()  # closing the file releases the flock


def _check_or_write_run(out: Path, config: TrainConfig) -> None:
    """Refuse what :func:`_preflight` refuses (it may not have run), take the directory's
    lock, remove temporary files of interrupted writes, then (re)write run.json."""
    _lock_run(out)
    entries = [e.name for e in out.iterdir() if e.name != LOCK_FILE]
    try:
        if any(not _is_temporary(e) for e in entries) and "run.json" not in entries:
            _preflight(out, config, "local", None)  # raises the explanation
        if "run.json" in entries:
            _stored_run_config(out, config)
    except BaseException:
        _unlock_run(out)
        raise
    for e in entries:
        if _is_temporary(e):
            (out / e).unlink(missing_ok=True)
    _write_json(out / "run.json", {"format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION,
                                   "library_version": __version__, "config": config.to_dict()})


def _save_state(out: Path, algo: CEM, best: dict, best_theta: np.ndarray, elapsed: float,
                validated: dict | None = None, validated_theta: np.ndarray | None = None) -> None:
    """The resumable state as ONE atomically replaced file: tensors, and the JSON document
    (iteration, CEM generator, best, validated mean, checksums) in the safetensors header."""
    from safetensors.numpy import save

    arrays, meta = algo.state()
    arrays["best_theta"] = np.asarray(best_theta, dtype=np.float64)
    if validated is not None:
        arrays["validated_theta"] = np.asarray(validated_theta, dtype=np.float64)
    arrays = {k: np.ascontiguousarray(v, dtype="<f8") for k, v in arrays.items()}
    doc = {
        "format": RUN_FORMAT + ".state", "format_version": RUN_FORMAT_VERSION, "iteration": algo.iteration,
        "cem": meta, "best": {**best, "return": best["return"] if math.isfinite(best["return"]) else None},
        "elapsed_s": elapsed, "sha256": {k: array_sha256(v) for k, v in arrays.items()},
    }
    if validated is not None:
        doc["validated"] = validated
    text = json.dumps(doc, allow_nan=False)
    _atomic_write(out / "state.safetensors", save(arrays, metadata={STATE_METADATA_KEY: text}))
    legacy = out / "state.json"  # the two-file layout of format 1: superseded by the file above
    if legacy.exists():
        legacy.unlink()


def _read_state_file(out: Path):
    """(doc, arrays) of the saved state, from the one-file layout or the legacy two-file
    one; None when no state was saved yet."""
    from safetensors.numpy import load

    sj, st = out / "state.json", out / "state.safetensors"
    if not st.exists():
        if sj.exists():
            raise ValueError("state.json without state.safetensors")
        return None
    data = st.read_bytes()
    arrays = load(data)
    header_len = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + header_len])
    text = (header.get("__metadata__") or {}).get(STATE_METADATA_KEY)
    if text is not None:
        return json.loads(text), arrays
    if not sj.exists():
        raise ValueError("state.safetensors has no state header and there is no state.json")
    return json.loads(sj.read_text()), arrays  # format 1


def read_state(out) -> dict:
    """The JSON document of the saved state of run directory ``out`` (iteration, CEM
    generator state, best return, elapsed seconds, tensor checksums); {} when none."""
    got = _read_state_file(Path(out))
    return {} if got is None else got[0]


def saved_iteration(out) -> int:
    """Completed iterations saved in run directory ``out`` (0 when none or unreadable)."""
    try:
        got = _read_state_file(Path(out))
        return 0 if got is None else int(got[0]["iteration"])
    except (OSError, ValueError, KeyError, TypeError, SafetensorError):
        return 0


def _load_state(out: Path, n: int):
    """(CEM, best, best_theta, elapsed, validated, validated_theta) of the saved state, or
    None when none was saved; a damaged state raises InvalidInputError."""
    try:
        got = _read_state_file(out)
        if got is None:
            return None
        doc, arrays = got
        validating = "validated" in doc
        for k in ("mean", "std", "best_theta") + (("validated_theta",) if validating else ()):
            if arrays[k].shape != (n,) or arrays[k].dtype != np.float64:
                raise ValueError(f"tensor {k!r}: expected float64 ({n},), got {arrays[k].dtype} {arrays[k].shape}")
            if array_sha256(arrays[k]) != doc["sha256"][k]:
                raise ValueError(f"tensor {k!r}: checksum mismatch")
        algo = CEM.from_state({"mean": arrays["mean"], "std": arrays["std"]}, doc["cem"])
        if algo.iteration != doc["iteration"]:
            raise ValueError("iteration mismatch between the state's sections")
        best = dict(doc["best"])
        best["return"] = -math.inf if best["return"] is None else float(best["return"])
        elapsed = float(doc["elapsed_s"])
        validated = dict(doc["validated"]) if validating else Validation.none()
        validated_theta = arrays["validated_theta" if validating else "mean"].copy()
    except (OSError, ValueError, KeyError, TypeError, SafetensorError) as exc:
        _unlock_run(out)
        raise InvalidInputError(f"out: cannot resume from {out}: the saved state is damaged ({exc})") from None
    return algo, best, arrays["best_theta"].copy(), elapsed, validated, validated_theta


def _format(v) -> str:
    return "" if v is None else repr(v) if isinstance(v, float) else str(v)


def _append_log(out: Path, row: dict) -> None:
    csv_path, json_path = out / "log.csv", out / "log.jsonl"
    new = not csv_path.exists() or csv_path.stat().st_size == 0
    _point("begin", csv_path)
    with open(csv_path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(LOG_FIELDS)
        w.writerow([_format(row[k]) for k in LOG_FIELDS])
    _point("appended", csv_path)
    with open(json_path, "a") as f:
        f.write(json.dumps(row, allow_nan=True) + "\n")  # one write: a kill leaves at most a cut last line
    _point("appended", json_path)


def read_log(out) -> list[dict]:
    """The rows of ``out/log.jsonl`` (a list of dicts, in order).

    A last line cut short (a write interrupted by a kill or a full disk: no final newline
    and not valid JSON) is dropped with a warning naming the file; a damaged line before
    it raises :class:`InvalidInputError`."""
    path = Path(out) / "log.jsonl"
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.split("\n")
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            if not isinstance(row, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            if i == len(lines) - 1:  # the last line, without its newline: a truncated write
                warnings.warn(f"{path}: dropped a truncated last line ({len(line)} characters; an interrupted "
                              f"write): {line[:40]!r}...", RuntimeWarning, stacklevel=2)
                break
            raise InvalidInputError(f"{path}: line {i + 1} is not a log row ({exc})") from None
        rows.append(row)
    return rows


def _truncate_logs(out: Path, iteration: int) -> list[dict]:
    """Keep the log rows of iterations < ``iteration`` (rows written after the last saved
    state, by a run killed in between, are dropped) and return them."""
    try:
        rows = [r for r in read_log(out) if r["iteration"] < iteration]
    except InvalidInputError:
        _unlock_run(out)
        raise
    if len(rows) != iteration or any(r["iteration"] != i for i, r in enumerate(rows)):
        if iteration:
            _unlock_run(out)
            raise InvalidInputError(f"out: cannot resume from {out}: log.jsonl lacks rows of iterations < {iteration}")
    buf_json = "".join(json.dumps(r, allow_nan=True) + "\n" for r in rows)
    buf_csv = _io.StringIO()
    w = csv.writer(buf_csv)
    w.writerow(LOG_FIELDS)
    for r in rows:
        w.writerow([_format(r.get(k, "")) for k in LOG_FIELDS])
    _atomic_write(out / "log.jsonl", buf_json.encode())
    _atomic_write(out / "log.csv", buf_csv.getvalue().encode())
    return rows
