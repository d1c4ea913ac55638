"""Exceptions raised at rhf-opt's public boundary.

Both derive from ``ValueError`` so that callers who already guard numeric input with
``except ValueError`` keep working; the message always names the agent, index, field or value
at fault.
"""


class FormationError(ValueError):
    """A configuration, leader set, topology or stress that the formation math cannot accept."""


class MissionError(ValueError):
    """A mission file or mission field that is missing, malformed or physically impossible."""
