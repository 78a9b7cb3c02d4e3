"""Importers that turn other motion formats into the capture format (see motion.capture)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from motion.capture import CaptureError


def run_import(write: Callable[[], int], out: Path) -> int:
    """A command line's exit code: run ``write`` (returns the recordings written to ``out``),
    print what it did, or the error (file, line, problem) without a traceback."""
    try:
        count = write()
    except CaptureError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {count} recordings to {out}")
    return 0
