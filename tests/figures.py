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

SUMMARY_RTOL = 1e-5
"""build_summary.json's figures: a rebuild on another machine keeps them to 1e-5 (issue 32;
measured between this project's machines: 2.5e-6 at most, above).  Scalars that are
eigenvalues, spectral radii, margins and peak values of a well-posed problem; the
frequencies at which the margins are reached are not: summary_rtol."""


def margin_frequency_rtol(step_s: float, points: int = 2500) -> float:
    """Relative tolerance of the frequency at which a disk margin is reached.

    builder.control.margins reports the point of its frequency grid where |S - 1/2| is
    largest (log-spaced from 0.01 Hz to 0.999 of the Nyquist frequency 1/(2h), `points`
    points, with the loop's pole frequencies added and refined around the worst peaks:
    builder.control.estimator.truth_margins).  At a smooth maximum the curve is flat to
    first order, so a perturbation of it by any eps, however small, can move the largest
    point to a neighbour: the reported frequency is known to one local grid spacing, not to
    eps.  The additions only make the spacing finer, so it is at most the log grid's, a
    ratio exp(D) with D = ln(0.999 / (2 h) / 0.01) / (points - 1): 4.3e-3 at h = 1 ms.
    The margin itself (alpha = 1 / max |S - 1/2|) has no first-order sensitivity to where
    the maximum is and keeps SUMMARY_RTOL.  (Two separate peaks of nearly equal height
    would make the frequency jump between them: a tie this tolerance does not cover, and
    the test would say so.)"""
    D = math.log(0.999 * 0.5 / step_s / 1e-2) / (points - 1)
    return math.expm1(D)


def summary_rtol(summary: dict):
    """The rtol of same_json for a build_summary.json: SUMMARY_RTOL, and
    margin_frequency_rtol at the margins' frequency_Hz."""
    f_tol = margin_frequency_rtol(float(summary["step_size_s"]))

    def rtol(where: str) -> float:
        return f_tol if where.startswith(".robustness.margins.") and where.endswith(".frequency_Hz") else SUMMARY_RTOL
    return rtol

_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _close(a: float, b: float, rtol: float, last_digit: float = 0.0) -> bool:
    return a == b or abs(a - b) <= max(rtol * max(abs(a), abs(b)), last_digit * (1 + 1e-9)) \
        or (math.isnan(a) and math.isnan(b))


def same_json(a, b, rtol=RTOL, where: str = "") -> None:
    """a and b (parsed JSON) have the same structure and strings, and numbers within rtol
    (a number, or a function of the number's path such as ".robustness.worst_disk_alpha")."""
    if callable(rtol) and not isinstance(a, (dict, list)):
        r = rtol(where)
        return same_json(a, b, r, where)
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            same_json(a[k], b[k], rtol, f"{where}.{k}")
    elif isinstance(a, list) and _numeric(a):
        x, y = np.array(a, dtype=float), np.array(b, dtype=float)
        assert x.shape == y.shape, f"{where}: shapes {x.shape} != {y.shape}"
        assert np.array_equal(np.isnan(x), np.isnan(y)), f"{where}: NaN in different places"
        x, y = np.nan_to_num(x), np.nan_to_num(y)
        r = rtol(where) if callable(rtol) else rtol
        assert np.linalg.norm(x - y) <= r * np.linalg.norm(y), \
            f"{where}: ||a - b|| / ||b|| = {np.linalg.norm(x - y) / np.linalg.norm(y):.3g} > {r:g}"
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


def same_json_text(a: str, b: str, rtol=RTOL) -> None:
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
