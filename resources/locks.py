"""An exclusive lock between the processes of this machine (Dagster runs steps in several)."""

from __future__ import annotations

import fcntl
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

# one folder for every lock of this machine (not one file per store in the temporary folder)
LOCK_DIR = Path(tempfile.gettempdir()) / "motion-prototypes-locks"


@contextmanager
def exclusive(name: str) -> Iterator[None]:
    """Hold the lock ``<tmp>/motion-prototypes-locks/<name>.lock`` for the duration of the
    block."""
    if not LOCK_DIR.is_dir():
        LOCK_DIR.mkdir(exist_ok=True)
        with suppress(PermissionError):  # as /tmp itself: every user may add a lock
            LOCK_DIR.chmod(0o1777)
    with open(LOCK_DIR / f"{name}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
