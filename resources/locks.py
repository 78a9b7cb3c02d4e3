"""An exclusive lock between the processes of this machine (Dagster runs steps in several)."""

from __future__ import annotations

import fcntl
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_DIR = Path(tempfile.gettempdir())


@contextmanager
def exclusive(name: str) -> Iterator[None]:
    """Hold the lock ``<tmp>/motion-prototypes-<name>.lock`` for the duration of the block."""
    with open(LOCK_DIR / f"motion-prototypes-{name}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
