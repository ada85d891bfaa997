"""Frequency response of the plant FMU's reduced model against the full finite-element model.

Transfer function from the right twist electrode's voltage to the vertical acceleration
of the right tip's leading and trailing edges, full model H = -w^2 S (K + K_A + i w C_A
- w^2 M)^-1 B_V against the reduced H_r (retained modes plus the static correction),
builder.control.design.frequency_responses, of the truth plant that the plant FMU ships ([fmu]
plant_modes).  Check: max |H_r / H - 1| <= 1 % for f <= 2/3 of the design model's
highest retained natural frequency, the band the controller is designed for.  The
design model's own error over that band is reported beside it (it is larger: its modes
stop at the band's top; what that does to the loop is the truth-plant check of the
design report).  The reference is the full model, an independent direct solve with no
modal truncation.
"""

from __future__ import annotations

import functools

import numpy as np

from builder.control.design import (FRF_BAND_FRACTION as BAND_FRACTION, frequency_responses, frf_grid, plot_frequency_responses,
                            reduced_response)

from ..common import CaseResult, wing_design

NAME = "reduction_frf"
SUMMARY = "reduced vs full frequency response, voltage -> tip acceleration (LE, TE)"
SOURCE = "the full finite-element model, direct solve per frequency"
TOLERANCE = 0.01


@functools.lru_cache(maxsize=2)
def response(fast: bool):
    cfg, model, des = wing_design(fast)
    plant = des.truth_plant
    freq, f_top = frf_grid(des, 24 if fast else 60, plant)
    f_band = BAND_FRACTION * float(des.reduced.frequencies_hz.max())
    # the grid's points in the band: denser there (it is what is checked)
    freq = np.unique(np.concatenate([freq, np.geomspace(1.0, f_band, 12 if fast else 30)]))
    H, Hr = frequency_responses(model, des, freq, reduced=plant)
    Hd = reduced_response(model, des.reduced, freq)
    Hd[:, freq > 3 * f_band] = np.nan                  # the design model far above its band: not drawn
    return cfg, des, freq, f_top, f_band, H, Hr, Hd


def run(fast: bool = False) -> CaseResult:
    cfg, des, freq, f_top, f_band, H, Hr, Hd = response(fast)
    band = freq <= f_band * (1 + 1e-12)
    err = np.abs(Hr[:, band] / H[:, band] - 1)
    err_design = np.abs(Hd[:, band] / H[:, band] - 1)
    value = float(err.max())
    return CaseResult(NAME, f"max |H_r/H - 1| of the plant FMU ({des.truth_plant.n_modes} modes) for f <= "
                            f"{BAND_FRACTION:.2f} x {des.reduced.frequencies_hz.max():.1f} Hz, {cfg.name}",
                      value, 0.0, TOLERANCE, "-", value <= TOLERANCE,
                      {"band_Hz": [float(freq[0]), float(freq[band][-1])], "plant_modes": des.truth_plant.n_modes,
                       "plant_highest_Hz": f_top, "design_highest_Hz": float(des.reduced.frequencies_hz.max()),
                       "max_error_leading_edge": float(err[0].max()), "max_error_trailing_edge": float(err[1].max()),
                       "design_model_max_error": float(err_design.max())})


def plots(result: CaseResult, out_dir) -> list:
    fast = "paper_wing_16" in result.quantity
    cfg, des, freq, f_top, f_band, H, Hr, Hd = response(fast)
    path = f"{out_dir}/reduction_frf.png"
    plot_frequency_responses(freq, f_top, H, Hr, path,
                             f"{cfg.name}: dV({des.reduced.electrode_names[0]}) -> tip acceleration, full vs reduced",
                             design=Hd, f_band=f_band)
    return [path]
