"""The run directory of a training run (:func:`~es_impedance.learn.train`): its files,
atomic writes, the resumable state and the directory lock (the iteration log:
:mod:`es_impedance.learn.run_log`).

The run directory holds::

    run.json            task, seed, optimiser and its settings, task/policy arguments
                        (:class:`~es_impedance.learn.run_config.TrainConfig`; checked on resume)
    log.csv, log.jsonl  one row per iteration (same fields)
    state.safetensors   the resumable state as ONE file (:class:`RunState`): the optimiser's
                        arrays (CEM: mean and std), the best sample (float64 tensors) and, in
                        its header, the iteration, the optimiser's name and state (its
                        generator's included), the best return and tensor checksums
    init.safetensors    the warm-start policy (``init_from``; its SHA-256 is in run.json)
    best.safetensors    best sample so far (save_policy)
    validated.safetensors  the validated mean (with validation)
    final.safetensors   the optimiser's final mean (save_policy), written when the run completes
    summary.json        final evaluation of the mean and of the best sample

Nothing is pickled. Calling ``train`` again on the same directory resumes after the last
completed iteration and gives exactly the rows an uninterrupted run would (apart from
the wall-clock columns); a larger ``iterations`` extends a finished run.

A run never loses or blocks its directory:

* every argument is validated (task and policy settings, optimiser settings, backend) before
  anything is written into ``out``; a directory that exists, is not empty and holds no
  ``run.json`` (not a run, or a run whose run.json was removed) is refused, and so is a
  run.json of a different configuration: nothing is ever silently continued;
* every file is replaced atomically (temporary file, fsync, rename) and the resumable state
  is one file, so an interruption at any point (Ctrl-C, a kill, a crash) leaves either the
  previous or the new state; rows logged after the last saved state are dropped on resume,
  a truncated last line of log.jsonl (a write cut short) is dropped with a warning naming
  the file, and temporary files of an interrupted write are removed;
* runs of the earlier two-file layout (state.json + state.safetensors) still resume, and so
  do runs written before the optimiser registry (their state and run.json name no optimiser:
  CEM);
* one process at a time trains in a directory (an OS lock on ``.run.lock``, released when the
  process ends, even by a crash): a second one is refused with a message.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from safetensors import SafetensorError

from .. import __version__
from .._files import array_sha256
from ..exceptions import InvalidInputError
from .backends import EvaluationBackend, check_backend_args
from .optimizers import Optimizer, optimizer_spec
from .run_config import TrainConfig
from .tasks import make_policy, make_task_config
from .validation import Validation

__all__ = ["LOCK_FILE", "RESTARTS_FILE", "RUN_ARRAYS", "RUN_FILES", "RunState", "atomic_write", "load_state",
           "preflight", "prepare_run_dir", "read_state", "save_policy_file", "save_state", "saved_iteration",
           "unlock_run", "write_json", "write_point"]

RUN_FORMAT = "es_impedance.train"
RUN_FORMAT_VERSION = 2  # 2: the state is one file (state.safetensors with its JSON in the header)
STATE_METADATA_KEY = "es_impedance.train.state"
#: the record of a run with restarts (:mod:`es_impedance.learn.restarts`); a plain train refuses its directory
RESTARTS_FILE = "restarts.json"
#: Files of a run directory (the temporary files of their atomic writes are ".NAME.*.tmp").
RUN_FILES = ("run.json", "log.csv", "log.jsonl", "state.safetensors", "state.json", "best.safetensors",
             "validated.safetensors", "final.safetensors", "summary.json", "init.safetensors")
LOCK_FILE = ".run.lock"  # held (flock) by the process training in the directory
#: Test hook: called as ``on_write(point, path)`` at every step of every write into a run
#: directory (points "begin", "tmp-written", "replaced", "appended"); None in normal use.
on_write: Callable[[str, Path], None] | None = None
#: the run's own arrays in the state file (the optimiser's arrays take the other names)
RUN_ARRAYS = ("best_theta", "validated_theta")



def write_point(point: str, path) -> None:
    """Call the test hook :data:`on_write` (nothing in normal use)."""
    if on_write is not None:
        on_write(point, Path(path))


def save_policy_file(policy, path: Path) -> None:
    """``save_policy`` (atomic) with the write points of the test hook."""
    from ..policy.files import save_policy

    write_point("begin", path)
    save_policy(policy, path)  # atomic (temporary file + rename)
    write_point("replaced", path)


def atomic_write(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically (temporary file beside it, fsync, rename)."""
    from .._files import temp_beside

    write_point("begin", path)
    fd, tmp = temp_beside(path)  # mode from the umask, like any file the user creates
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        write_point("tmp-written", tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    write_point("replaced", path)


def _is_temporary(name: str) -> bool:
    """A temporary file of an atomic write of one of :data:`RUN_FILES`."""
    return name.endswith(".tmp") and any(name.startswith(f".{f}.") for f in RUN_FILES)


def preflight(out, config: TrainConfig, backend, num_workers) -> Path:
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
    (only the optimiser's ``iterations`` may differ)."""
    path = out / "run.json"
    mine = config.to_dict()
    try:
        stored = json.loads(path.read_text())
        if stored.get("format") != RUN_FORMAT:
            raise ValueError("not a training run")
        theirs = stored["config"]
        if not isinstance(theirs, dict):
            raise TypeError("config is not an object")
        theirs = {**TrainConfig.defaults(), **theirs}  # a run.json written before some of the fields existed
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InvalidInputError(f"out: {out} holds an unreadable run.json ({exc}); use an empty directory") from None

    def any_iterations(d: dict) -> dict:
        name = d["optimizer"]
        settings = d.get(name)
        return {**d, name: {**settings, "iterations": None}} if isinstance(settings, dict) else d

    a, b = any_iterations(theirs), any_iterations(mine)
    if a != b:
        missing = "<absent>"  # a setting only one side has (a run.json of another library version)
        diff = sorted(k for k in set(a) | set(b) if a.get(k, missing) != b.get(k, missing))
        raise InvalidInputError(
            f"out: {out} holds a different run (differs in {diff}: stored {[a.get(k, missing) for k in diff]}, "
            f"requested {[b.get(k, missing) for k in diff]}); use another directory to start a new run"
        )
    return theirs


def write_json(path: Path, obj) -> None:
    """Write ``obj`` as JSON (no NaN) atomically."""
    atomic_write(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


_LOCKS: dict[str, object] = {}  # run directory -> the open lock file this process holds


def _lock_run(out: Path) -> None:
    """Hold an exclusive lock on ``out/.run.lock`` (flock: released by the OS when the process
    ends, so a crash never leaves a stale lock); a second process training in the same
    directory is refused instead of interleaving its writes."""
    import fcntl

    key = str(out.resolve())
    unlock_run(out)  # this process's lock of an earlier call (sequential calls are fine)
    f = open(out / LOCK_FILE, "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise InvalidInputError(f"out: another process is training in {out} (it holds {LOCK_FILE}); wait for it to "
                                "finish or stop it, or use another directory") from None
    _LOCKS[key] = f


def unlock_run(out) -> None:
    """Release this process's lock on the run directory ``out`` (if it holds one)."""
    f = _LOCKS.pop(str(Path(out).resolve()), None)
    if f is not None:
        f.close()  # closing the file releases the flock


def prepare_run_dir(out: Path, config: TrainConfig) -> None:
    """Refuse what :func:`preflight` refuses (it may not have run), take the directory's
    lock, remove temporary files of interrupted writes, then (re)write run.json. The caller
    releases the lock (:func:`unlock_run`) when it is done with the directory."""
    _lock_run(out)
    entries = [e.name for e in out.iterdir() if e.name != LOCK_FILE]
    try:
        if any(not _is_temporary(e) for e in entries) and "run.json" not in entries:
            preflight(out, config, "local", None)  # raises the explanation
        if "run.json" in entries:
            _stored_run_config(out, config)
    except BaseException:
        unlock_run(out)
        raise
    for e in entries:
        if _is_temporary(e):
            (out / e).unlink(missing_ok=True)
    write_json(out / "run.json", {"format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION,
                                   "library_version": __version__, "config": config.to_dict()})


@dataclass
class RunState:
    """What a run carries from one iteration to the next, saved as its resumable state:
    the optimiser, the best sample so far (``best``: {"return", "iteration", "sample"} and its
    parameters), the validated mean (``validated``: {"iteration", "success_rate", "return"}
    and its parameters) and the seconds spent."""

    optimizer: Optimizer
    best: dict
    best_theta: np.ndarray
    validated: dict
    validated_theta: np.ndarray
    elapsed: float = 0.0

    @classmethod
    def start(cls, optimizer: Optimizer) -> "RunState":
        """The state before the first iteration (the best and the validated: the start)."""
        mean = optimizer.mean.copy()
        return cls(optimizer, {"return": -math.inf, "iteration": None, "sample": None}, mean, Validation.none(),
                   mean.copy())


def save_state(out: Path, name: str, state: RunState, validating: bool) -> None:
    """The resumable state as ONE atomically replaced file: tensors, and the JSON document
    (iteration, the optimiser ``name`` and its state under that name, best, validated mean,
    checksums) in the safetensors header."""
    from safetensors.numpy import save

    algo = state.optimizer
    arrays, meta = algo.state()
    if set(arrays) & set(RUN_ARRAYS):
        raise InvalidInputError(f"optimizer: its state arrays {sorted(arrays)} may not use the run's names {RUN_ARRAYS}")
    arrays["best_theta"] = np.asarray(state.best_theta, dtype=np.float64)
    if validating:
        arrays["validated_theta"] = np.asarray(state.validated_theta, dtype=np.float64)
    arrays = {k: np.ascontiguousarray(v, dtype="<f8") for k, v in arrays.items()}
    best = state.best
    doc = {
        "format": RUN_FORMAT + ".state", "format_version": RUN_FORMAT_VERSION, "iteration": algo.iteration,
        "optimizer": name, "best": {**best, "return": best["return"] if math.isfinite(best["return"]) else None},
        "elapsed_s": state.elapsed, "sha256": {k: array_sha256(v) for k, v in arrays.items()},
    }
    if name in doc:
        raise InvalidInputError(f"optimizer: the name {name!r} is a key of the state document; it cannot hold its state")
    doc[name] = meta
    if validating:
        doc["validated"] = state.validated
    text = json.dumps(doc, allow_nan=False)
    atomic_write(out / "state.safetensors", save(arrays, metadata={STATE_METADATA_KEY: text}))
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


def load_state(out: Path, n: int) -> RunState | None:
    """The saved :class:`RunState` of a run of n parameters, or None when none was saved;
    a damaged state raises InvalidInputError. A state that names no optimiser is a CEM's
    (written before the registry)."""
    try:
        got = _read_state_file(out)
        if got is None:
            return None
        doc, arrays = got
        validating = "validated" in doc
        for k, v in arrays.items():
            if v.dtype != np.float64 or (k in RUN_ARRAYS and v.shape != (n,)):
                raise ValueError(f"tensor {k!r}: expected float64{f' ({n},)' if k in RUN_ARRAYS else ''}, got "
                                 f"{v.dtype} {v.shape}")
            if array_sha256(v) != doc["sha256"][k]:
                raise ValueError(f"tensor {k!r}: checksum mismatch")
        name = doc.get("optimizer", "cem")
        spec = optimizer_spec(name)
        algo = spec.optimizer.from_state({k: v for k, v in arrays.items() if k not in RUN_ARRAYS}, doc[name])
        if algo.mean.shape != (n,):
            raise ValueError(f"the {name} state's mean: expected ({n},), got {algo.mean.shape}")
        if algo.iteration != doc["iteration"]:
            raise ValueError("iteration mismatch between the state's sections")
        best = dict(doc["best"])
        best["return"] = -math.inf if best["return"] is None else float(best["return"])
        validated = dict(doc["validated"]) if validating else Validation.none()
        validated_theta = arrays["validated_theta"].copy() if validating else algo.mean.copy()
        return RunState(algo, best, arrays["best_theta"].copy(), validated, validated_theta, float(doc["elapsed_s"]))
    except (OSError, ValueError, KeyError, TypeError, SafetensorError, InvalidInputError) as exc:
        raise InvalidInputError(f"out: cannot resume from {out}: the saved state is damaged ({exc})") from None
