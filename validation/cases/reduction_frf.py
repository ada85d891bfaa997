"""Frequency response of the reduced model against the full finite-element model.

Transfer function from the right twist electrode's voltage to the vertical acceleration
of the right tip's leading and trailing edges, full model H = -w^2 S (K + K_A + i w C_A
- w^2 M)^-1 B_V against the reduced H_r (retained modes plus the static correction),
builder.design.frequency_responses.  Check: max |H_r / H - 1| <= 1 % for f <= 2/3 of the
highest retained natural frequency (a truncated modal model is expected to hold well
below its truncation frequency; above, the unretained modes dominate, as the plot shows).
The reference is the full model, an independent direct solve with no modal truncation.
"""

from __future__ import annotations

import functools

import numpy as np

from builder.design import FRF_BAND_FRACTION as BAND_FRACTION, frequency_responses, frf_grid, plot_frequency_responses

from ..common import CaseResult, wing_design

NAME = "reduction_frf"
SUMMARY = "reduced vs full frequency response, voltage -> tip acceleration (LE, TE)"
SOURCE = "the full finite-element model, direct solve per frequency"
TOLERANCE = 0.01


@functools.lru_cache(maxsize=2)
def response(fast: bool):
    cfg, model, des = wing_design(fast)
    freq, f_top = frf_grid(des, 24 if fast else 60)
    H, Hr = frequency_responses(model, des, freq)
    return cfg, des, freq, f_top, H, Hr


def run(fast: bool = False) -> CaseResult:
    cfg, des, freq, f_top, H, Hr = response(fast)
    band = freq <= BAND_FRACTION * f_top
    err = np.abs(Hr[:, band] / H[:, band] - 1)
    value = float(err.max())
    return CaseResult(NAME, f"max |H_r/H - 1| for f <= {BAND_FRACTION:.2f} x {f_top:.1f} Hz, {cfg.name}", value, 0.0,
                      TOLERANCE, "-", value <= TOLERANCE,
                      {"band_Hz": [float(freq[0]), float(freq[band][-1])], "highest_retained_Hz": f_top,
                       "max_error_leading_edge": float(err[0].max()), "max_error_trailing_edge": float(err[1].max())})


def plots(result: CaseResult, out_dir) -> list:
    fast = "paper_wing_16" in result.quantity
    cfg, des, freq, f_top, H, Hr = response(fast)
    path = f"{out_dir}/reduction_frf.png"
    plot_frequency_responses(freq, f_top, H, Hr, path,
                             f"{cfg.name}: dV({des.reduced.electrode_names[0]}) -> tip acceleration, full vs reduced")
    return [path]
