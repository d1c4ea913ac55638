"""Stopping long work cleanly on SIGINT (Ctrl-C) and SIGTERM (job schedulers, ``timeout``,
``docker stop``).

Inside :func:`stop_requests` both signals only record a request; long loops poll it
(:func:`requested`, or :func:`check`, which raises :class:`Interrupted`) at safe points (a fit's
iteration, a beam stage, a closed-loop step, a batch of scenarios, a drone's export), write
whatever is whole, and return. Raising KeyboardInterrupt wherever a signal lands could hit a JAX
garbage-collection callback, where Python prints the exception and carries on, or a file half
written; polling never does. Every compiled call polled between is bounded in length.

The command line holds one such block around each command and exits 130 after SIGINT, 143 after
SIGTERM. A library caller gets the same behaviour inside :func:`rhf_opt.optimize` and the other
long calls, which open their own block when none is open; when the outermost block ends after a
SIGTERM, the signal is delivered again to the handler that was there before (by default: the
process ends), so a script that did not ask to survive SIGTERM does not.

Signal handlers are process-wide, so the requests are module state; a block opened outside the
main thread (where no handler can be set) records nothing and shares the main thread's block if
one is open.
"""

from __future__ import annotations

import contextlib
import signal
import threading

#: The exit code of a command stopped by each signal (128 + the signal's number).
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
_SIGNALS = tuple(EXIT_CODES)


class Interrupted(KeyboardInterrupt):
    """Raised by :func:`check` once a stop was requested; ``signum`` is the first signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Requests:
    """The signals received while the handlers of one block are installed."""

    def __init__(self):
        self.received: list[int] = []

    def record(self, signum, frame) -> None:
        self.received.append(signum)


_open: list[_Requests] = []


@contextlib.contextmanager
def stop_requests(*, redeliver_sigterm: bool = True):
    """Within the block, SIGINT and SIGTERM are recorded instead of acting (see the module doc).

    Yields :func:`requested`. Nested blocks share the outermost one's requests. When the
    outermost block ends after a SIGTERM and ``redeliver_sigterm`` is true, the signal goes to the
    previous handler (the command line passes False and exits 143 itself)."""
    if _open or threading.current_thread() is not threading.main_thread():
        yield requested
        return
    requests = _Requests()
    previous = {s: signal.signal(s, requests.record) for s in _SIGNALS}
    _open.append(requests)
    try:
        yield requested
    finally:
        _open.remove(requests)
        for s, handler in previous.items():
            signal.signal(s, handler)
        if redeliver_sigterm and signal.SIGTERM in requests.received:
            signal.raise_signal(signal.SIGTERM)


def received() -> int | None:
    """The first signal recorded by the open block, or None."""
    return _open[0].received[0] if _open and _open[0].received else None


def requested() -> bool:
    """Whether a stop was requested (False when no block is open)."""
    return received() is not None


def check() -> None:
    """Raise :class:`Interrupted` if a stop was requested."""
    signum = received()
    if signum is not None:
        raise Interrupted(signum)
