"""Exceptions raised at rhf-opt's public boundary.

The input errors derive from ``ValueError`` so that callers who already guard numeric input with
``except ValueError`` keep working; the message always names the agent, index, field or value
at fault.
"""


class FormationError(ValueError):
    """A configuration, leader set, topology or stress that the formation math cannot accept."""


class MissionError(ValueError):
    """A mission file or mission field that is missing, malformed or physically impossible."""


class ExportError(MissionError):
    """A plan that cannot be exported within the tolerance (exit code 2 on the command line)."""


class SimulatorError(MissionError):
    """The independent simulator is missing or its run failed (exit code 2 on the command line)."""


class UnsafeExport(RuntimeError):
    """An export refused because what it would write is not safe to fly: the plan is infeasible,
    or the written curves, sampled as the vehicle evaluates them, break a safety constraint
    (exit code 3 on the command line). ``violations`` lists them, most severe first."""

    def __init__(self, message: str, violations: list[dict]):
        super().__init__(message)
        self.violations = violations
