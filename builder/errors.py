"""Named errors of the smartwing pipeline.

Every error subclasses a built-in exception so that callers who do not know our
types can still catch them (python-control style): configuration problems are
``ValueError``, numerical failures are ``ArithmeticError``.
"""

from __future__ import annotations

from dataclasses import dataclass


class SmartwingError(Exception):
    """Base class of every error raised on purpose by smartwing-fmu."""


@dataclass(frozen=True)
class Problem:
    """One problem of a configuration.

    field   : dotted path of the offending field, e.g. ``layers[1].thickness``
    value   : the value found (repr-able)
    allowed : the allowed range or set, in words, with units
    """

    field: str
    value: object
    allowed: str

    def __str__(self) -> str:
        return f"{self.field} = {self.value!r}: {self.allowed}"


class ConfigError(SmartwingError, ValueError):
    """A wing configuration is invalid.  Carries *all* problems of the file at once."""

    def __init__(self, problems: list[Problem], source: str = "configuration"):
        self.problems = list(problems)
        self.source = source
        n = len(self.problems)
        if n == 1:                            # one problem: one line
            super().__init__(f"{source}: {self.problems[0]}")
            return
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {n} problems:\n{lines}")


class ModelError(SmartwingError, ArithmeticError):
    """The model is numerically unusable (singular, indefinite, not converged)."""
