"""Comparing co-simulation results (builder.fmi.cosim.CoSimResult) in tests."""

import numpy as np


def relative_difference(a, b) -> float:
    """The largest difference of two runs' signals, each relative to its own largest
    magnitude in run a (the last row, which holds no voltages, left out)."""
    assert a.names == b.names
    worst = 0.0
    for n in a.names:
        x, y = a[n][:-1], b[n][:-1]
        scale = np.max(np.abs(x))
        if scale > 0:
            worst = max(worst, float(np.max(np.abs(x - y)) / scale))
    return worst
