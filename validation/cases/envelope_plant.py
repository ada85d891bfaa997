"""The plant over the flight envelope against full rebuilds at the envelope's corners and
three interior points (issue "The pair across the flight envelope", item 2).

The plant FMU's model (builder.control.parametric) is the reference point's 30 modal
coordinates (the plant FMU's size) with piston theory's affine terms, the trim voltage
u*_ref U_ref / U and the reference point's deformed structure.  At each point the wing is
rebuilt from scratch at that condition (`build_aeroelastic`: its own trim, twisted and
re-assembled structure, piston matrices; what `smartwing build` does with [flight] set
there) and compared:

* flutter dynamic pressure q_F and frequency f_F at the point's Mach number and speed:
  the rebuild's verified modal-basis sweep (builder.aero.flutter, 60 in-vacuo modes,
  checked against the full-order pencil to 5e-3, bisected to 1e-3 in q) and the
  frequency of the critical pair of its full-order pencil at that q_F, against the
  parametric model's sweep (bisected to 1e-4); tolerance 1 % (the issue's);
* the 6 lowest aeroelastic eigenvalues s at the point: the full-order damped pencil of
  the rebuild (ARPACK shift-invert, every DOF) against the nearest of the parametric
  model's; |s_par - s_full| / |s_full| within 1 % (the issue's);
* the trim voltage u* of the design roll rate: the rebuild's roll model against
  u*_ref U_ref / U; tolerance 2 % (the issue's).

The figures (measured on the default wing, `smartwing validate envelope_plant`, 7 points):
q_F within 0.061 %, the 6 lowest eigenvalues within 0.07 %, the trim exact to round-off
(the structural twist stiffness makes u* proportional to 1 / U exactly), f_F within
0.83 %: close to the tolerance, and the same at the reference point itself (6.220 Hz
against the full-order 6.272 Hz at Mach 2, 30 km), where the model is the 30-mode
reduction exactly: the reduction's basis, made at the flight q (3.35 kPa), represents
the flutter pair at q_F = 0.65 kPa to that accuracy; off the reference the envelope adds
less than 0.3 %.  Fast variant: the two extreme corners.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from builder import config

from ..common import CaseResult

NAME = "envelope_plant"
SUMMARY = "the plant's affine model over the envelope vs full rebuilds at the corners and 3 interior points"
SOURCE = "full rebuilds at each condition (FE assembly, trim, deformed structure, full-order pencil)"
TOLERANCES = {"flutter_q": 0.01, "flutter_frequency": 0.01, "eigenvalues": 0.01, "trim_voltage": 0.02}
TOLERANCE = 0.01
PLANT_MODES = 30


def points(env, fast: bool) -> list[tuple[float, float]]:
    (m0, m1), (z0, z1) = env.mach, env.altitude
    corners = [(m0, z0), (m1, z0), (m0, z1), (m1, z1)]
    interior = [(m0 + 0.5 * (m1 - m0), z0 + 0.5 * (z1 - z0)), (m0 + 0.25 * (m1 - m0), z0 + 0.75 * (z1 - z0)),
                (m0 + 0.75 * (m1 - m0), z0 + 0.2 * (z1 - z0))]
    return [corners[1], corners[2]] if fast else corners + interior


def run(fast: bool = False) -> CaseResult:
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.aero.flutter import flutter_analysis, pencil_eigenvalues
    from builder.control.parametric import flight_condition, flutter_boundary, parametric_model
    from builder.control.reduction import modal_reduction
    from builder.fe.structure import build_structure
    cfg = config.load_default()
    s0 = build_structure(cfg)
    ref = build_aeroelastic(cfg, structure=s0)
    par = parametric_model(ref, modal_reduction(ref, PLANT_MODES))
    rows = []
    for mach, z in points(cfg.envelope, fast):
        fl = flight_condition(mach, z)
        full = build_aeroelastic(replace(cfg, flight=fl), structure=s0)
        fa = flutter_analysis(full)
        # the rebuild's flutter frequency from its full-order pencil at its q_F (the modal
        # sweep's own frequency carries the 60-mode basis' 5e-3 in |s|)
        lam_q, g_q = full.lam / fl.dynamic_pressure, full.g / fl.dynamic_pressure
        s_qf = pencil_eigenvalues(full.mass, full.stiffness, full.aero.stiffness_unit, full.aero.damping_unit,
                                  lam_q * fa.flutter_q, g_q * fa.flutter_q, n_modes=6, C0=full.damping_structural)
        cplx = s_qf[np.abs(s_qf.imag) > 1e-6 * np.abs(s_qf)]
        f_full = float(cplx[np.argmax(cplx.real / np.abs(cplx))].imag / (2 * np.pi))
        q_f, f_f = flutter_boundary(par, fl)
        s_full = pencil_eigenvalues(full.mass, full.stiffness, full.aero.stiffness_unit, full.aero.damping_unit,
                                    full.lam, full.g, n_modes=6, C0=full.damping_structural)[:6]
        s_par = par.eigenvalues(fl)
        eig_err = max(float(np.min(np.abs(s_par - s)) / abs(s)) for s in s_full)
        rows.append({"mach": mach, "altitude_m": z, "flutter_q_full_Pa": fa.flutter_q, "flutter_q_model_Pa": q_f,
                     "flutter_frequency_full_Hz": f_full,
                     "flutter_frequency_modal_sweep_Hz": fa.flutter_frequency, "flutter_frequency_model_Hz": f_f,
                     "eigenvalues_full": [[float(s.real), float(s.imag)] for s in s_full],
                     "eigenvalue_error": eig_err, "trim_full_V": full.roll.trim_voltage,
                     "trim_model_V": par.at(fl).trim_voltage, "flight_q_Pa": fl.dynamic_pressure})
    errs = {"flutter_q": max(abs(r["flutter_q_model_Pa"] / r["flutter_q_full_Pa"] - 1) for r in rows),
            "flutter_frequency": max(abs(r["flutter_frequency_model_Hz"] / r["flutter_frequency_full_Hz"] - 1)
                                     for r in rows),
            "eigenvalues": max(r["eigenvalue_error"] for r in rows),
            "trim_voltage": max(abs(r["trim_model_V"] / r["trim_full_V"] - 1) for r in rows)}
    passed = all(errs[k] <= TOLERANCES[k] for k in errs)
    value = [errs[k] for k in TOLERANCES]
    return CaseResult(NAME, f"largest relative errors [q_F, f_F, 6 lowest s, u*] over {len(rows)} points of the "
                      f"envelope Mach {cfg.envelope.mach}, altitude {cfg.envelope.altitude} m",
                      value, [0.0] * 4, TOLERANCE, "-", passed,
                      {"points": rows, "errors": errs, "tolerances": TOLERANCES, "plant_modes": PLANT_MODES})


def plots(result: CaseResult, out_dir) -> list:
    """The flutter boundary over Mach (model line, rebuilds as points) and the per-point
    errors."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from builder.aero.flutter import altitude_for_q
    rows = result.details["points"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    for r in rows:
        a.plot(r["mach"], r["altitude_m"] / 1e3, "ks", ms=5)
        zf = altitude_for_q(r["flutter_q_full_Pa"], r["mach"])
        zm = altitude_for_q(r["flutter_q_model_Pa"], r["mach"])
        if zf is not None:
            a.plot(r["mach"], zf / 1e3, "o", mfc="none", mec="C0", ms=9)
        if zm is not None:
            a.plot(r["mach"], zm / 1e3, "x", color="C3", ms=7)
    a.set_xlabel("Mach number")
    a.set_ylabel("altitude [km]")
    a.set_title("flutter altitude at each point's Mach: rebuild (o), model (x); points (s)", fontsize=9)
    names = ["q_F", "f_F", "eigenvalues", "trim u*"]
    keys = ["flutter_q", "flutter_frequency", "eigenvalues", "trim_voltage"]
    for k, (nm, key) in enumerate(zip(names, keys)):
        if key == "eigenvalues":
            e = [r["eigenvalue_error"] for r in rows]
        elif key == "trim_voltage":
            e = [abs(r["trim_model_V"] / r["trim_full_V"] - 1) for r in rows]
        else:
            e = [abs(r[f"{key}_model_{'Pa' if key == 'flutter_q' else 'Hz'}"] /
                     r[f"{key}_full_{'Pa' if key == 'flutter_q' else 'Hz'}"] - 1) for r in rows]
        b.semilogy(np.arange(len(rows)) + 0.12 * k, np.maximum(e, 1e-16), "o", label=f"{nm} (tol {TOLERANCES[key]:g})")
    b.axhline(0.01, color="k", lw=0.8, ls="--")
    b.set_xticks(range(len(rows)))
    b.set_xticklabels([f"M{r['mach']:.2f}\n{r['altitude_m'] / 1e3:.0f} km" for r in rows], fontsize=7)
    b.set_ylabel("relative error")
    b.legend(fontsize=7)
    b.set_title("affine model vs full rebuild", fontsize=9)
    fig.tight_layout()
    path = f"{out_dir}/envelope_plant.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
