"""Comparing the figures of two builds that ran on different machines.

Sparse LU, ARPACK and LAPACK round differently on another CPU or BLAS, so a build of the
same case on two machines gives the same text with numbers that differ in their last
digits.  The modal coordinates of the halves' nearly coincident mode pairs are fixed only
to a rotation within each pair, so figures in those coordinates (gain matrices, modal
envelopes) differ element by element much more than their invariants do: arrays are
compared by their norm, ||a - b|| <= RTOL ||b||, scalars one by one.  Measured between
this project's machines on the default wing: gain matrices 7.3e-6 normwise (6.4e-3 on
their smallest element), modal envelopes 8.4e-6, scalars 2.5e-6 at most (the peak voltage
of the mode-decay run), the trim voltage 1.4e-8.  RTOL = 1e-4 leaves a factor of ten; a
change of the model moves these figures by percents.
"""

import json
import math
import re

import numpy as np

RTOL = 1e-4

_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _close(a: float, b: float, rtol: float, last_digit: float = 0.0) -> bool:
    return a == b or abs(a - b) <= max(rtol * max(abs(a), abs(b)), last_digit * (1 + 1e-9)) \
        or (math.isnan(a) and math.isnan(b))


def same_json(a, b, rtol: float = RTOL, where: str = "") -> None:
    """a and b (parsed JSON) have the same structure and strings, and numbers within rtol."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            same_json(a[k], b[k], rtol, f"{where}.{k}")
    elif isinstance(a, list) and _numeric(a):
        x, y = np.array(a, dtype=float), np.array(b, dtype=float)
        assert x.shape == y.shape, f"{where}: shapes {x.shape} != {y.shape}"
        assert np.array_equal(np.isnan(x), np.isnan(y)), f"{where}: NaN in different places"
        x, y = np.nan_to_num(x), np.nan_to_num(y)
        assert np.linalg.norm(x - y) <= rtol * np.linalg.norm(y), \
            f"{where}: ||a - b|| / ||b|| = {np.linalg.norm(x - y) / np.linalg.norm(y):.3g} > {rtol:g}"
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b)):
            same_json(x, y, rtol, f"{where}[{i}]")
    elif isinstance(a, (int, float)) and not isinstance(a, bool):
        assert isinstance(b, (int, float)) and not isinstance(b, bool), f"{where}: {a!r} != {b!r}"
        assert _close(float(a), float(b), rtol), f"{where}: {a!r} != {b!r} (rtol {rtol:g})"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _numeric(a) -> bool:
    """A (nested) list of numbers, the JSON form of an array."""
    return bool(a) and all(_numeric(x) if isinstance(x, list) else
                           (isinstance(x, (int, float)) and not isinstance(x, bool)) or x is None for x in a)


def same_json_text(a: str, b: str, rtol: float = RTOL) -> None:
    same_json(json.loads(a), json.loads(b), rtol)


def same_text(a: str, b: str, rtol: float = RTOL) -> None:
    """The same text but for its numbers, each within rtol or one unit of its last
    printed digit (a printed figure may round the other way)."""
    assert _NUMBER.sub("#", a) == _NUMBER.sub("#", b), "the texts differ in more than their numbers"
    for x, y in zip(_NUMBER.findall(a), _NUMBER.findall(b)):
        mantissa = re.split("[eE]", x)[0]
        decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
        exponent = int(re.split("[eE]", x)[1]) if re.search("[eE]", x) else 0
        assert _close(float(x), float(y), rtol, 10.0 ** (exponent - decimals)), f"{x} != {y}"
