"""The spillover validation case in full: the dense full-order closed loop of
builder/data/wing_8x24.toml (7,777 states; about 1.5 min on two BLAS threads, 2.5 min on
one).  A module of its own, marked slow, so that the suite's scheduler starts it first on
one worker while the others run the rest (tests/conftest.py)."""

import pytest

from validation import run_case


@pytest.mark.slow(seconds=200)
def test_spillover_full_order_case_in_full():
    result = run_case("spillover_full_order", fast=False)
    assert result.passed, result.json_line()
