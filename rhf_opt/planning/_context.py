"""What the optimizer's phases poll and report to, passed as one value."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable


def _never() -> bool:
    return False


@dataclasses.dataclass(frozen=True)
class RunContext:
    """The run a phase belongs to (the beam, the search, a fit).

    Arguments:
        stop: polled between iterations; True asks the phase to end with what it has (Ctrl-C,
            SIGTERM: :func:`rhf_opt.interrupts.requested`).
        deadline: the wall-clock end (``time.perf_counter()``), or None.
        progress: takes a one-line status after each step (a progress bar's postfix), or None.
    """

    stop: Callable[[], bool] = _never
    deadline: float | None = None
    progress: Callable[[str], None] | None = None

    def past_deadline(self) -> bool:
        return self.deadline is not None and time.perf_counter() > self.deadline

    def say(self, message: str) -> None:
        if self.progress is not None:
            self.progress(message)

    def tagged(self, label: str) -> RunContext:
        """The same run, its status lines prefixed with ``label``."""
        if self.progress is None:
            return self
        say = self.progress
        return dataclasses.replace(self, progress=lambda message: say(f"{label}: {message}"))


#: A run with no stop, no deadline and no status: the phases' default.
UNBOUNDED = RunContext()
