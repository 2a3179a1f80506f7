"""Files written whole or not at all: written beside their final name, then renamed over it."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def replace_atomically(path: str | Path, write: Callable[[Path], None], suffix: str = ".tmp") -> None:
    """``write(tmp)`` a temporary file next to ``path``, then rename it to ``path`` (atomic on one
    file system: a reader sees the old file or the new one, never half of one). On any error the
    temporary file is removed and ``path`` is left as it was. ``suffix`` ends the temporary name
    (some writers choose the format by it, e.g. ``.png``); the process id keeps concurrent writers
    of the same file apart."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}{suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
