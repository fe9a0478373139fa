"""CEM with restarts: R candidate runs screened for a few iterations, the best one run on.

    run = train_with_restarts("runs/named_s0", "block2d", seed=0, restarts=3, screen_iterations=40,
                              iterations=100, starts=3, task_kwargs={...}, start_score="successes",
                              success_bonus=2000.0)
    run.result          # the chosen candidate's TrainResult (its final mean, best sample, ...)
    run.record          # RestartsRecord: the candidates' seeds and screening scores, the choice

Candidate r (r = 0 .. R-1) is an ordinary run of :func:`~es_impedance.learn.train.train` with
seed ``seed + RESTART_SEED_STRIDE * r``: its own policy initialisation and CEM draws, and
candidate 0 is the run that ``train(out, seed=seed)`` makes. It lives in
``out/candidates/r<r>/``. Every candidate runs ``screen_iterations`` iterations; the one with
the highest screening score (``screen_by="best_return"``, the default: its ``best_return``,
the best score that train's CEM has seen, the quantity it maximises; ``screen_by="validation"``
for a run with validation: the best validation score of its means, most insertions over the
validation episodes first, then the mean validation return, the criterion that picks the
validated mean; the lowest index on a tie) is extended to ``iterations`` (a run
directory extends when asked for more iterations), so the chosen candidate's line is one
uninterrupted CEM run of ``iterations`` iterations. Its files are then copied into ``out``,
which is a run directory for reading (``es-impedance eval out``: run.json, logs, final, best,
summary; the resumable state stays with the candidate) plus ``restarts.json``
(:class:`RestartsRecord`). The cost is R x screen_iterations + (iterations -
screen_iterations) iterations.

Rerunning the same call resumes: finished candidates are read back, an interrupted one
resumes, the choice is the same, and the copy is redone. A different number of restarts or
screening iterations on the same ``out`` is refused, as is an ``out`` that is a plain run.

Why: on the block's three named starts the way round the walls that the right start learns
is set in the first iterations by the initial policy's field (down the back wall's face or
over the top), and from the way over the top the search does not reach the other two starts
(experiments/block_geodesic.py, RESULTS.md). The screening score after 40 iterations
separates the two. Under start noise a CEM walk can settle in a basin whose means generalise
badly (the robust block default, seed 1002: its validated mean inserts from 12 % of 400 fresh
starts); screening by validation picks the candidate whose means do best on starts apart from
the training ones (experiments/block_fresh.py, RESULTS.md).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

from .._validation import integer_at_least
from ..exceptions import InvalidInputError
from .run_config import settings_for
from .run_dir import RESTARTS_FILE, RUN_FILES, atomic_write
from .train import TrainResult, check_train_args, train
from .validation import score_key

__all__ = ["RESTART_SEED_STRIDE", "RESTARTS_FILE", "SCREEN_BY", "CandidateScore", "RestartsRecord",
           "RestartsResult", "train_with_restarts"]

_STATE_FILES = ("state.safetensors", "state.json")  # the candidate resumes, not the copy

#: candidate r of a run with seed s has seed s + RESTART_SEED_STRIDE * r
RESTART_SEED_STRIDE = 1000

#: what a candidate is screened by (module docstring)
SCREEN_BY = ("best_return", "validation")


@dataclass(frozen=True)
class CandidateScore:
    """One candidate: its index, seed, directory (relative to the run) and screening score
    over its first ``screen_iterations`` iterations: the best ``best_return``, or (screened by
    validation) the mean validation return of its best validated mean, whose validation
    success rate is ``screen_success_rate`` (None when screened by the return)."""

    index: int
    seed: int
    run: str
    screen_score: float
    screen_success_rate: float | None = None

    def key(self) -> tuple:
        """What the choice maximises (the success rate first when there is one)."""
        return (self.screen_score,) if self.screen_success_rate is None else (self.screen_success_rate,
                                                                              self.screen_score)


@dataclass(frozen=True)
class RestartsRecord:
    """What ``restarts.json`` holds: the settings, the candidates and the chosen index
    (no candidates and chosen -1 while the screening runs)."""

    seed: int
    restarts: int
    screen_iterations: int
    iterations: int
    candidates: tuple[CandidateScore, ...]
    chosen: int
    screen_by: str = "best_return"

    def to_dict(self) -> dict:
        return {**asdict(self), "candidates": [asdict(c) for c in self.candidates]}

    @classmethod
    def from_dict(cls, d: dict) -> "RestartsRecord":
        # records written before screen_by existed screened by the best return
        return cls(int(d["seed"]), int(d["restarts"]), int(d["screen_iterations"]), int(d["iterations"]),
                   tuple(CandidateScore(**c) for c in d["candidates"]), int(d["chosen"]),
                   str(d.get("screen_by", "best_return")))


@dataclass
class RestartsResult:
    """Outcome of :func:`train_with_restarts`: the chosen candidate's result (``result.out``
    is its directory under ``candidates/``) and the record."""

    result: TrainResult
    record: RestartsRecord


def train_with_restarts(out, task: str = "block2d", seed: int = 0, *, restarts: int = 3,
                        screen_iterations: int = 40, iterations: int | None = None,
                        screen_by: str = "best_return", **train_kwargs) -> RestartsResult:
    """Screen ``restarts`` candidate runs, run the best on and copy it into ``out`` (module
    docstring). ``screen_by``: one of :data:`SCREEN_BY` ("validation" needs ``validation`` >= 1;
    iteration 0's mean is always validated, so every candidate has a validation score). ``train_kwargs`` are
    :func:`~es_impedance.learn.train.train`'s (not ``seed``, ``iterations``, ``stop_after``,
    ``policy``, ``init_mean``, ``frozen``). ``out`` None runs in a temporary directory
    (nothing kept but the returned result).
    """
    if screen_by not in SCREEN_BY:
        raise InvalidInputError(f"screen_by: expected one of {', '.join(SCREEN_BY)}, got {screen_by!r}")
    if screen_by == "validation" and not train_kwargs.get("validation"):
        raise InvalidInputError("screen_by='validation': the candidates validate nothing; pass validation >= 1 "
                                "(validation starts per scene)")
    restarts = integer_at_least(restarts, "restarts", 2)
    screen_iterations = integer_at_least(screen_iterations, "screen_iterations", 1)
    seed = integer_at_least(seed, "seed", 0)
    if iterations is None:  # the optimiser settings' (their default when none are given)
        iterations = settings_for(task, train_kwargs.get("optimizer"), train_kwargs.get("cem")).iterations
    total = integer_at_least(iterations, "iterations", 2)
    if screen_iterations >= total:
        raise InvalidInputError(f"screen_iterations: expected fewer than iterations ({total}), got {screen_iterations}")
    banned = sorted(set(train_kwargs) & {"seed", "iterations", "stop_after", "policy", "init_mean", "frozen"})
    if banned:
        raise InvalidInputError(f"train_with_restarts: {banned} cannot be passed through (a candidate is a resumable "
                                "run of its own seed)")
    if out is None:
        with tempfile.TemporaryDirectory(prefix="es_restarts_") as tmp:
            return _run(Path(tmp) / "run", task, seed, restarts, screen_iterations, total, screen_by, train_kwargs)
    return _run(Path(out), task, seed, restarts, screen_iterations, total, screen_by, train_kwargs)


def _run(out: Path, task, seed, restarts, screen_iterations, total, screen_by, train_kwargs) -> RestartsResult:
    _check_out(out, seed, restarts, screen_iterations, screen_by)
    # every argument checked before anything is written (candidate 0 stands for them all)
    check_train_args(out / "candidates" / "r0", task, seed, screen_iterations, **train_kwargs)
    if not out.exists() or not any(out.iterdir()):
        out.mkdir(parents=True, exist_ok=True)
        # the settings first, so that an interrupted screening resumes in the same directory
        _write_record(out, RestartsRecord(seed, restarts, screen_iterations, total, (), -1, screen_by))
    progress = train_kwargs.pop("progress", None)
    candidates = []
    for r in range(restarts):
        run = f"candidates/r{r}"
        res = train(out / run, task, seed + RESTART_SEED_STRIDE * r, screen_iterations,
                    progress=_tagged(progress, r), **train_kwargs)
        # a candidate already run on (a resumed call) reports its best over all iterations:
        # the screening score is the best of its first screen_iterations rows
        candidates.append(_screened(r, seed + RESTART_SEED_STRIDE * r, run, res.rows[:screen_iterations], screen_by))
    chosen = max(range(restarts), key=lambda r: (*candidates[r].key(), -r))
    record = RestartsRecord(seed, restarts, screen_iterations, total, tuple(candidates), chosen, screen_by)
    _write_record(out, record)
    result = train(out / candidates[chosen].run, task, candidates[chosen].seed, total,
                   progress=_tagged(progress, chosen), **train_kwargs)
    source = out / candidates[chosen].run
    for name in RUN_FILES:
        if name not in _STATE_FILES and (source / name).exists():
            atomic_write(out / name, (source / name).read_bytes())
    return RestartsResult(result, record)


def _screened(index: int, seed: int, run: str, rows: list[dict], screen_by: str) -> CandidateScore:
    """A candidate's screening score from its first screen_iterations log rows."""
    if screen_by == "best_return":
        return CandidateScore(index, seed, run, max(float(row["best_return"]) for row in rows))
    # the best validated mean, ranked as validation ranks them (max keeps the earlier of a tie)
    success_rate, mean_return = max(
        score_key({"success_rate": row["validation_success_rate"], "return": row["validation_return"]})
        for row in rows if row["validation_success_rate"] is not None)
    return CandidateScore(index, seed, run, mean_return, success_rate)


def _tagged(progress, r):
    if progress is None:
        return None
    return lambda row, total: progress({**row, "candidate": r}, total)


def _check_out(out: Path, seed, restarts, screen_iterations, screen_by) -> None:
    """Refuse an ``out`` that is neither new (missing or empty) nor this run with restarts."""
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"out: {out} is a file, expected a directory")
    if not out.exists() or not any(out.iterdir()):
        return
    path = out / RESTARTS_FILE
    if not path.exists():
        raise InvalidInputError(f"out: {out} is not empty and has no {RESTARTS_FILE}: it is not a run with restarts "
                                "(use another directory)")
    try:
        stored = RestartsRecord.from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"out: {path} is unreadable ({exc}); use another directory") from exc
    for name, mine in (("seed", seed), ("restarts", restarts), ("screen_iterations", screen_iterations),
                       ("screen_by", screen_by)):
        theirs = getattr(stored, name)
        if theirs != mine:
            raise InvalidInputError(f"{name}: the run in {out} was made with {name}={theirs}, got {mine}; "
                                    "use the same value to resume or another directory")


def _write_record(out: Path, record: RestartsRecord) -> None:
    atomic_write(out / RESTARTS_FILE, (json.dumps(record.to_dict(), indent=2) + "\n").encode())
