"""Validation cases of smartwing-fmu: each checks the model against an independent
reference (closed form or published benchmark) and states its tolerance.

Every case module in ``validation.cases`` defines ``NAME``, ``SUMMARY`` and
``run(fast: bool) -> CaseResult``; ``smartwing validate CASE`` prints the result as one
line of JSON and exits non-zero when it fails.
"""

from .common import CaseResult, all_cases, run_case

__all__ = ["CaseResult", "all_cases", "run_case"]
