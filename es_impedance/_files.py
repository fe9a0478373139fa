"""Files written beside their destination and renamed into place (atomic writes), and the
SHA-256 digests the policy files, run directories and certificates record.

:func:`temp_beside` creates the temporary file with ``os.open(..., 0o666)`` so that the
process umask decides its permissions, as for any file the user creates (``mkstemp``
always makes 0600, so every output file ended up private regardless of the umask).
"""

from __future__ import annotations

import hashlib
import os
import secrets
from pathlib import Path

import numpy as np

__all__ = ["array_sha256", "file_sha256", "temp_beside"]


def temp_beside(path) -> tuple[int, str]:
    """(fd, name) of a new, exclusively created temporary file in ``path``'s folder
    (named ``.<name>.<random>.tmp``), mode 0o666 minus the umask."""
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"cannot create a temporary file beside {path}")


def file_sha256(path) -> str:
    """SHA-256 (hex) of a file's bytes (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def array_sha256(arr) -> str:
    """SHA-256 (hex) of an array's values as contiguous little-endian float64."""
    return hashlib.sha256(np.ascontiguousarray(arr, dtype="<f8").tobytes()).hexdigest()
