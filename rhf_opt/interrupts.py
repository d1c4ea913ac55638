"""Ctrl-C (SIGINT) as the long-running commands handle it: held around the writing of results,
or turned into a request that long loops poll."""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def deferred_interrupts():
    """Hold Ctrl-C (SIGINT) until the block ends; yields a list that records each one held.

    Used around the last evaluation and the writing of results, so that a second Ctrl-C cannot
    leave a run folder half-written. Outside the main thread (where no handler can be set) it
    changes nothing.
    """
    held: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def cooperative_interrupts():
    """Turn Ctrl-C (SIGINT) into a request that long loops poll: yields a function that is True
    once one arrived. Raising KeyboardInterrupt wherever the signal lands can hit a JAX garbage
    collection callback, where Python prints the exception and carries on; polling stops the
    work at the next safe point instead (a fit's iteration, a beam stage). Outside the main
    thread the returned function is always False."""
    held: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield lambda: bool(held)
    finally:
        signal.signal(signal.SIGINT, previous)
