"""Mesh convergence of the default wing, refining both directions and the thickness.

Meshes n_x x n_y per half with n_y = 3 n_x (the planform's aspect, so the elements keep
their shape) and one brick per layer, plus the thickness refined to two bricks per layer
on two coarse meshes (THICKNESS).  Per mesh: the flutter dynamic pressure q_F and frequency
(modal-basis sweep, verified against the full-order pencil) and the trim voltage u*.

Richardson extrapolation on the three finest in-plane meshes (h = 1 / n_x, ratios not
constant): q(h) = q* + C h^p, with the observed order p from

    (q_3 - q_2) / (q_2 - q_1) = (h_3^p - h_2^p) / (h_2^p - h_1^p)      (h_1 < h_2 < h_3)

solved by bisection on p in (0.2, 8), then C and q* from the two finest.  The thickness
correction is the relative change from one to two bricks per layer on the finer of the
two meshes where both were computed, added to the in-plane extrapolation (it is
measured, and small: see the table).  The default mesh is the coarsest whose q_F is
within QF_TOL and whose u* is within V_TOL of the extrapolated values (issue 12).

    python -m validation.mesh_study            # writes validation/report/mesh_convergence.{json,md,png}
    python -m validation.mesh_study --analyse  # the analysis and plot again from the json's rows
    python -m validation.mesh_study --basis    # q_F against the modal basis size N on the default mesh
                                               # (validation/report/modal_basis.{json,md}; about 3 min)

About 2 minutes here (32 x 96 per half is 57,000 DOF; 6 x 18 with two bricks per layer 40 s).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

IN_PLANE = (8, 12, 16, 24, 32)          # n_x; n_y = 3 n_x per half
THICKNESS = (4, 6)                      # n_x of the meshes run with 1 and 2 bricks per layer: two bricks
# per layer give the condensed interior potentials a connected sheet per layer, whose
# Schur complement couples every displacement DOF densely (structure.py), so the
# thickness is refined on coarse meshes only (8 x 24 x 2 did not finish in 4 min)
QF_TOL = 0.02
V_TOL = 0.01
OUT = Path(__file__).resolve().parent / "report"


def mesh_config(nx: int, divisions: int = 1):
    from builder import config
    cfg = config.load_default()
    return replace(cfg, mesh=replace(cfg.mesh, chordwise=nx, spanwise=3 * nx),
                   layers=tuple(replace(layer, divisions=divisions) for layer in cfg.layers))


def one(nx: int, divisions: int = 1) -> dict:
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.aero.flutter import flutter_analysis
    cfg = mesh_config(nx, divisions)
    t = time.perf_counter()
    model = build_aeroelastic(cfg)
    r = flutter_analysis(model, n=30)
    return {"chordwise": nx, "spanwise": 3 * nx, "divisions": divisions, "free_dof": model.n_free,
            "flutter_q_Pa": r.flutter_q, "flutter_frequency_Hz": r.flutter_frequency,
            "trim_voltage_V": model.roll.trim_voltage, "verification": r.verification,
            "seconds": time.perf_counter() - t}


def richardson(h: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """(f*, p) from three (h, f) pairs, h ascending (finest first); see module docstring."""
    (h1, h2, h3), (f1, f2, f3) = h, f
    if f2 == f1:
        raise ArithmeticError("the two finest meshes give the same value: no observed order (converged, or the "
                              "quantity does not depend on the mesh)")
    ratio = (f3 - f2) / (f2 - f1)

    def g(p):
        return (h3 ** p - h2 ** p) / (h2 ** p - h1 ** p) - ratio
    lo, hi = 0.2, 8.0
    if g(lo) * g(hi) > 0:
        raise ArithmeticError(f"no observed order in (0.2, 8): the three finest meshes are not in the asymptotic "
                              f"range (ratio of differences {ratio:.3g})")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(lo) * g(mid) > 0 else (lo, mid)
    p = 0.5 * (lo + hi)
    C = (f2 - f1) / (h2 ** p - h1 ** p)
    return float(f1 - C * h1 ** p), float(p)


def analyse(rows: list[dict]) -> dict:
    """Extrapolated values, observed orders, thickness corrections and the chosen mesh;
    adds each row's flutter_q_error and trim_voltage_error against the extrapolation."""
    plane = sorted((r for r in rows if r["divisions"] == 1), key=lambda r: -r["chordwise"])
    h = np.array([1.0 / r["chordwise"] for r in plane[:3]])
    # the thickness correction comes from the finest mesh run with both 1 and 2 bricks per layer
    two = [r for r in rows if r["divisions"] == 2]
    fine2 = max(two, key=lambda r: r["chordwise"]) if two else None
    fine1 = next(r for r in plane if r["chordwise"] == fine2["chordwise"]) if fine2 else None
    out = {}
    for key in ("flutter_q_Pa", "trim_voltage_V", "flutter_frequency_Hz"):
        try:
            f_star, p = richardson(h, np.array([r[key] for r in plane[:3]]))
        except ArithmeticError as exc:
            if key != "flutter_frequency_Hz":         # q_F and u* must extrapolate; the frequency is reported
                raise
            out[key] = {"in_plane_extrapolated": None, "observed_order": None, "not_extrapolated": str(exc),
                        "finest": plane[0][key], "spread_three_finest": float(np.ptp([r[key] for r in plane[:3]]))}
            continue
        nx_t, corr = (fine2["chordwise"], fine2[key] / fine1[key] - 1.0) if fine2 else (0, 0.0)
        out[key] = {"in_plane_extrapolated": f_star, "observed_order": p, "thickness_correction": corr,
                    "thickness_correction_mesh": nx_t, "extrapolated": f_star * (1.0 + corr)}
    for r in rows:
        r["flutter_q_error"] = r["flutter_q_Pa"] / out["flutter_q_Pa"]["extrapolated"] - 1.0
        r["trim_voltage_error"] = r["trim_voltage_V"] / out["trim_voltage_V"]["extrapolated"] - 1.0
    ok = [r for r in sorted(rows, key=lambda r: r["free_dof"])
          if r["divisions"] == 1 and abs(r["flutter_q_error"]) <= QF_TOL and abs(r["trim_voltage_error"]) <= V_TOL]
    out["chosen"] = {"chordwise": ok[0]["chordwise"], "spanwise": ok[0]["spanwise"]} if ok else None
    out["tolerances"] = {"flutter_q": QF_TOL, "trim_voltage": V_TOL}
    return out


BASIS_SIZES = (10, 20, 30, 40, 50, 60, 80, 100)


def basis_study(nx: int, ny: int) -> dict:
    """q_F and the full-order check against the modal basis size N on one mesh, and the
    full-order sweep's q_F (the reference)."""
    from builder import config
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.aero.flutter import _nearest_rel, flutter_analysis, modal_basis, modal_pencil_eigenvalues, \
        pencil_eigenvalues
    cfg = config.load_default()
    cfg = replace(cfg, mesh=replace(cfg.mesh, chordwise=nx, spanwise=ny))
    model = build_aeroelastic(cfg)
    t = time.perf_counter()
    full = flutter_analysis(model, n=30, basis="full")
    full_s = time.perf_counter() - t
    s_full = pencil_eigenvalues(model.mass, model.stiffness, model.aero.stiffness_unit, model.aero.damping_unit,
                                model.lam, model.g, C0=model.damping_structural)
    rows = []
    for n in BASIS_SIZES:
        t = time.perf_counter()
        r = flutter_analysis(model, n=30, n_modes=n, verify=False)
        sec = time.perf_counter() - t
        basis = modal_basis(model, n)
        err = float(_nearest_rel(s_full, modal_pencil_eigenvalues(basis, model.lam, model.g)).max())
        rows.append({"n_modes": n, "top_frequency_Hz": float(basis.frequencies_hz[-1]), "flutter_q_Pa": r.flutter_q,
                     "flutter_q_vs_full": r.flutter_q / full.flutter_q - 1.0, "flutter_frequency_Hz": r.flutter_frequency,
                     "flight_eigenvalue_error": err, "sweep_s": sec})
        print(f"N = {n}: q_F {r.flutter_q:.2f} Pa ({100 * rows[-1]['flutter_q_vs_full']:+.3f} % of full order), "
              f"flight-q eigenvalues within {err:.1e}", file=sys.stderr, flush=True)
    return {"mesh": [nx, ny], "full_order": {"flutter_q_Pa": full.flutter_q, "flutter_frequency_Hz":
                                             full.flutter_frequency, "sweep_s": full_s}, "rows": rows}


def basis_markdown(b: dict) -> str:
    f = b["full_order"]
    lines = [f"Modal basis on {b['mesh'][0]} x {b['mesh'][1]} per half (30 sweep points, bisection to 0.1 % in q; "
             f"full-order sweep: q_F = {f['flutter_q_Pa']:.2f} Pa at {f['flutter_frequency_Hz']:.3f} Hz in "
             f"{f['sweep_s']:.0f} s):", "",
             "| N | highest in-vacuo mode [Hz] | q_F [Pa] | q_F / full order - 1 | flutter frequency [Hz] | "
             "flight-q eigenvalues: max relative error | sweep [s] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in b["rows"]:
        lines.append(f"| {r['n_modes']} | {r['top_frequency_Hz']:.0f} | {r['flutter_q_Pa']:.2f} | "
                     f"{100 * r['flutter_q_vs_full']:+.3f} % | {r['flutter_frequency_Hz']:.3f} | "
                     f"{r['flight_eigenvalue_error']:.1e} | {r['sweep_s']:.1f} |")
    return "\n".join(lines) + "\n"


def markdown(rows: list[dict], res: dict) -> str:
    lines = ["| mesh per half | bricks per layer | free DOF | q_F [Pa] | q_F error | flutter frequency [Hz] | "
             "trim voltage [V] | u* error | time [s] |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    ch = res["chosen"]
    for r in sorted(rows, key=lambda r: (r["divisions"], r["chordwise"])):
        bold = "**" if ch and r["divisions"] == 1 and r["chordwise"] == ch["chordwise"] else ""
        lines.append(f"| {bold}{r['chordwise']} x {r['spanwise']}{bold} | {r['divisions']} | {r['free_dof']} | "
                     f"{r['flutter_q_Pa']:.1f} | {100 * r['flutter_q_error']:+.2f} % | {r['flutter_frequency_Hz']:.3f} | "
                     f"{r['trim_voltage_V']:.3f} | {100 * r['trim_voltage_error']:+.2f} % | {r['seconds']:.1f} |")
    q, v, f = res["flutter_q_Pa"], res["trim_voltage_V"], res["flutter_frequency_Hz"]
    lines += ["", "| extrapolated | in-plane (Richardson) | observed order p | thickness correction | value |",
              "| --- | --- | --- | --- | --- |"]
    for name, e, unit in (("q_F", q, "Pa"), ("trim voltage", v, "V"), ("flutter frequency", f, "Hz")):
        if e["in_plane_extrapolated"] is None:
            lines.append(f"| {name} | not monotone on the three finest meshes (spread {e['spread_three_finest']:.3f} "
                         f"{unit}): not extrapolated | - | - | {e['finest']:.4g} {unit} (finest mesh) |")
            continue
        lines.append(f"| {name} | {e['in_plane_extrapolated']:.4g} {unit} | {e['observed_order']:.2f} | "
                     f"{100 * e['thickness_correction']:+.2f} % (at {e['thickness_correction_mesh']} x "
                     f"{3 * e['thickness_correction_mesh']}) | **{e['extrapolated']:.4g} {unit}** |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], res: dict, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, err, tol, label in ((axes[0], "flutter_q_Pa", "flutter_q_error", QF_TOL, "q_F"),
                                     (axes[1], "trim_voltage_V", "trim_voltage_error", V_TOL, "trim voltage u*")):
        for div, mark in ((1, "o-"), (2, "s--")):
            rr = sorted((r for r in rows if r["divisions"] == div), key=lambda r: r["free_dof"])
            ax.loglog([r["free_dof"] for r in rr], [100 * abs(r[err]) for r in rr], mark,
                      label=f"{div} brick{'s' if div > 1 else ''} per layer")
            for r in rr:
                ax.annotate(f"{r['chordwise']}x{r['spanwise']}", (r["free_dof"], 100 * abs(r[err])), fontsize=7,
                            textcoords="offset points", xytext=(3, 4))
        ax.axhline(100 * tol, color="g", ls="--", label=f"{100 * tol:g} % (default mesh bound)")
        ax.set_xlabel("free displacement DOF")
        ax.set_ylabel(f"|{label} / extrapolated - 1| [%]")
        ax.set_title(f"{label}: extrapolated {res[key]['extrapolated']:.4g} {'Pa' if 'q' in key else 'V'}")
        ax.legend(fontsize=7)
    fig.suptitle("Mesh convergence of the default wing (Mach 2, 30 km)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(out: Path = OUT) -> int:
    out.mkdir(parents=True, exist_ok=True)
    if "--basis" in sys.argv:
        from builder import config
        m = config.load_default().mesh
        b = basis_study(m.chordwise, m.spanwise)
        (out / "modal_basis.json").write_text(json.dumps(b, indent=1) + "\n")
        (out / "modal_basis.md").write_text(basis_markdown(b))
        print(basis_markdown(b))
        return 0
    rows = []
    if "--analyse" in sys.argv:                  # re-analyse the rows of the last run
        rows = json.loads((out / "mesh_convergence.json").read_text())["rows"]
    for nx, div in ([] if rows else [(n, 1) for n in IN_PLANE] + [(n, d) for n in THICKNESS for d in (1, 2)]):
        rows.append(one(nx, div))
        r = rows[-1]
        print(f"{nx} x {3 * nx} per half, {div} per layer: {r['free_dof']} DOF, q_F {r['flutter_q_Pa']:.2f} Pa, "
              f"u* {r['trim_voltage_V']:.4f} V ({r['seconds']:.1f} s)", file=sys.stderr, flush=True)
    (out / "mesh_convergence.json").write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    res = analyse(rows)
    (out / "mesh_convergence.json").write_text(json.dumps({"rows": rows, "analysis": res}, indent=1) + "\n")
    (out / "mesh_convergence.md").write_text(markdown(rows, res))
    plot(rows, res, out / "mesh_convergence.png")
    print(markdown(rows, res))
    print(f"chosen default: {res['chosen']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
