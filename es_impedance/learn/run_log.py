"""The iteration log of a training run: ``log.csv`` and ``log.jsonl`` in its run directory
(:mod:`es_impedance.learn.run_dir`), one row per iteration with the fields
:data:`LOG_FIELDS` (``cem_std_mean``: the optimiser's mean sampling std, ``spread()``).

A row is appended with one write per file, so a kill leaves at most a cut last line, which
:func:`read_log` drops with a warning; on resume :func:`truncate_logs` keeps the rows of the
saved iterations only.
"""

from __future__ import annotations

import csv
import io
import json
import warnings
from pathlib import Path

from ..exceptions import InvalidInputError
from .run_dir import atomic_write, write_point

__all__ = ["LOG_FIELDS", "append_log", "read_log", "truncate_logs"]

LOG_FIELDS = (
    "iteration", "mean_return", "std_return", "min_return", "max_return", "elite_return",
    "success_rate", "success_depth_rate", "success_distance_rate",
    "mean_policy_return", "mean_policy_success", "mean_policy_success_distance",
    "mean_policy_final_distance", "best_return", "cem_std_mean", "redraws", "still_rejected",
    "clipped_fraction", "wall_s", "elapsed_s", "mean_policy_success_rate",
    "validation_success_rate", "validation_return",
)


def _format(v) -> str:
    return "" if v is None else repr(v) if isinstance(v, float) else str(v)


def append_log(out: Path, row: dict) -> None:
    """Append one row to log.csv and log.jsonl (a header first in a new log.csv)."""
    csv_path, json_path = out / "log.csv", out / "log.jsonl"
    new = not csv_path.exists() or csv_path.stat().st_size == 0
    write_point("begin", csv_path)
    with open(csv_path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(LOG_FIELDS)
        w.writerow([_format(row[k]) for k in LOG_FIELDS])
    write_point("appended", csv_path)
    with open(json_path, "a") as f:
        f.write(json.dumps(row, allow_nan=True) + "\n")  # one write: a kill leaves at most a cut last line
    write_point("appended", json_path)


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


def truncate_logs(out: Path, iteration: int) -> list[dict]:
    """Keep the log rows of iterations < ``iteration`` (rows written after the last saved
    state, by a run killed in between, are dropped) and return them."""
    rows = [r for r in read_log(out) if r["iteration"] < iteration]
    if len(rows) != iteration or any(r["iteration"] != i for i, r in enumerate(rows)):
        if iteration:
            raise InvalidInputError(f"out: cannot resume from {out}: log.jsonl lacks rows of iterations < {iteration}")
    buf_json = "".join(json.dumps(r, allow_nan=True) + "\n" for r in rows)
    buf_csv = io.StringIO()
    w = csv.writer(buf_csv)
    w.writerow(LOG_FIELDS)
    for r in rows:
        w.writerow([_format(r.get(k, "")) for k in LOG_FIELDS])
    atomic_write(out / "log.jsonl", buf_json.encode())
    atomic_write(out / "log.csv", buf_csv.getvalue().encode())
    return rows
