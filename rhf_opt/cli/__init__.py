"""The ``rhf-opt`` command line: parse, call the Python API, print or write files.

Exit codes: 0 done; 2 bad input (one line naming the file, key and value); 3 a failed result (an
infeasible plan, a flight that left its plan or collided, a crashed simulated drone); 130 interrupted by
SIGINT, 143 by SIGTERM (the best result so far written whole).
"""

from __future__ import annotations

import os
import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``rhf-opt`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    from .. import interrupts

    # SIGINT and SIGTERM are requests the commands poll, from the first moment: each command writes
    # what is whole and returns
    with interrupts.stop_requests(redeliver_sigterm=False):
        from .. import runtime

        runtime.configure()  # before anything imports JAX: XLA's flags and log level are read then
        from ..errors import FormationError, MissionError
        from ._parser import build_parser

        args = build_parser().parse_args(argv)
        try:
            code = args.func(args)
            # a signal the command had no loop to see (it came while a short command ran)
            return interrupts.EXIT_CODES[interrupts.received()] if interrupts.requested() and code != 2 else code
        except (FormationError, MissionError) as exc:
            print(f"rhf-opt: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("rhf-opt: interrupted", file=sys.stderr)
            return interrupts.EXIT_CODES.get(interrupts.received(), 130)
        except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
