"""Files written beside their destination and renamed into place (atomic writes).

:func:`temp_beside` creates the temporary file with ``os.open(..., 0o666)`` so that the
process umask decides its permissions, as for any file the user creates (``mkstemp``
always makes 0600, so every output file ended up private regardless of the umask).
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["temp_beside"]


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
