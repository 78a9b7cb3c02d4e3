"""Ctrl-C remembered, so that Python cannot lose it.

Python runs a signal's handler at the next bytecode its main thread executes. When that bytecode
belongs to a finalizer (a ``__del__`` or a weakref callback run by the garbage collector, which
matplotlib's figures trigger by the hundred), the exception the handler raises is printed
("Exception ignored in ...") and dropped: Dagster's ``DagsterExecutionInterruptedError`` never
reaches the step, which runs on as if Ctrl-C had not been pressed. Measured here: 2 of 60
interrupts sent while figures were drawn and closed were lost so; in CI, a step that lost its
Ctrl-C went on to an MLflow server that did not answer and waited 109 s on its retries.

:func:`remembered_interrupts` wraps the handler in force so that a SIGINT or SIGTERM is also
noted; :func:`raise_if_interrupted`, called where the step next talks to MLflow, raises the
interrupt again if it was noted and lost.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from dagster import DagsterExecutionInterruptedError

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_noted = threading.Event()
_depth = 0  # nested blocks (a run opened inside another block): the outermost clears the note


@contextmanager
def remembered_interrupts() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM go to the handler in force before the block, and
    are noted when it raises (Dagster's does; a default one raises ``KeyboardInterrupt``; an
    ignored signal stays ignored, and one whose handler returns is not noted). Only the main
    thread can set handlers: in any other thread the block changes nothing."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signo: signal.getsignal(signo) for signo in SIGNALS}

    def note(signo, frame):
        handler = previous[signo]
        if handler == signal.SIG_IGN:
            return
        if not callable(handler):  # SIG_DFL
            _noted.set()
            raise KeyboardInterrupt
        try:
            handler(signo, frame)  # a handler that returns has chosen to wait: not noted
        except BaseException:  # Dagster's raises: remembered, in case it is dropped
            _noted.set()
            raise

    for signo in SIGNALS:
        signal.signal(signo, note)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        for signo, handler in previous.items():
            signal.signal(signo, handler)
        if _depth == 0:
            _noted.clear()


def interrupted() -> bool:
    """Whether a SIGINT or SIGTERM came inside the current :func:`remembered_interrupts`
    block."""
    return _noted.is_set()


def raise_if_interrupted() -> None:
    """Raise ``DagsterExecutionInterruptedError`` if an interrupt came inside the current
    block (whether or not its handler's exception reached the code it interrupted)."""
    if _noted.is_set():
        raise DagsterExecutionInterruptedError(
            "interrupted (Ctrl-C or a termination) while this step ran"
        )
