"""The plots of a study: the flutter boundary in the Mach-altitude plane, design
contours over two varied fields, the robustness scatter; axis labels with units."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from ..config import from_dict
from .spec import HIGHER_ORDER_FACTOR, Study, _path


FIELD_UNITS = {"altitude": "m", "thickness": "m", "chord": "m", "semi_span": "m", "skew_deg": "deg", "E": "Pa",
               "rho": "kg/m^3", "density": "kg/m^3", "speed_of_sound": "m/s", "step_size": "s", "ratio": "-",
               "frequency": "Hz", "mach": "-"}


def field_label(field: str) -> str:
    """An axis label: the dotted name with its unit where the key's unit is known."""
    unit = FIELD_UNITS.get(str(_path(field)[-1]))
    return f"{field} [{unit}]" if unit else field


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_study(rows: list[dict], study: Study, out: Path, nominal: dict | None = None) -> list[Path]:
    """The study's plots (PNG): the flutter boundary in the Mach-altitude plane with the
    flight point (a grid over flight.mach and flight.altitude); contours of trim voltage
    and flutter margin over two varied fields (any other two-field grid); the robustness
    scatter (closed-loop max Re against each perturbation); one-field studies: the
    outputs against the field."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    good = [r for r in rows if not r.get("error")]
    if not good:
        return []
    fields = study.fields
    paths = []
    base = from_dict(copy.deepcopy(study.base_raw), "base")
    if study.mode == "robustness":
        fig, axes = plt.subplots(1, len(fields), figsize=(4.5 * len(fields), 3.8), squeeze=False)
        for ax, f in zip(axes[0], fields):
            x = [r[f] for r in good]
            ax.scatter(x, [r["closed_loop_max_real_reduced_per_s"] for r in good], s=14,
                       label=f"reduced ({nominal['n_modes'] if nominal else ''} modes)")
            ax.scatter(x, [r["closed_loop_max_real_higher_order_per_s"] for r in good], s=14, marker="x",
                       label=f"higher order ({HIGHER_ORDER_FACTOR}x modes)")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_xlabel(field_label(f))
            ax.set_ylabel("closed-loop max Re [1/s]")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"{study.name}: nominal RSS-LQR (continuous law) on perturbed plants")
        paths.append(_save(plt, fig, out / "robustness_scatter.png"))
        return paths
    if study.design == "grid" and len(fields) == 2:
        fx, fy = fields
        xs, ys = sorted({r[fx] for r in rows}), sorted({r[fy] for r in rows})
        grid = {(r[fx], r[fy]): r for r in good}

        def z(key):
            return np.array([[grid.get((x, y), {}).get(key, math.nan) for x in xs] for y in ys], dtype=float)
        if set(fields) == {"flight.mach", "flight.altitude"}:
            mx = fx == "flight.mach"
            X, Y = (xs, ys) if mx else (ys, xs)
            margin = z("flutter_margin") if mx else z("flutter_margin").T
            fig, ax = plt.subplots(figsize=(6.4, 4.8))
            from matplotlib.colors import TwoSlopeNorm
            lo, hi = np.nanmin(margin), np.nanmax(margin)
            norm = TwoSlopeNorm(0.0, min(lo, -1e-9), max(hi, 1e-9))       # white at the boundary
            cs = ax.contourf(X, np.array(Y) / 1e3, margin, levels=20, cmap="RdBu", norm=norm)
            fig.colorbar(cs, ax=ax, label="flutter margin q_F / q - 1")
            if lo < 0 < hi:
                ax.contour(X, np.array(Y) / 1e3, margin, levels=[0.0], colors="k", linewidths=2)
            ax.plot([base.flight.mach], [base.flight.altitude / 1e3], "k*", ms=14, label="flight point")
            ax.set_xlabel("Mach number")
            ax.set_ylabel("altitude [km]")
            ax.set_title(f"{study.name}: flutter boundary (black: q = q_F)")
            ax.legend(loc="upper left")
            paths.append(_save(plt, fig, out / "flutter_boundary.png"))
            return paths
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
        for ax, key, label in ((axes[0], "trim_voltage_V", "trim voltage [V]"),
                               (axes[1], "flutter_margin", "flutter margin q_F / q - 1")):
            cs = ax.contourf(xs, ys, z(key), levels=16, cmap="viridis")
            fig.colorbar(cs, ax=ax, label=label)
            ax.set_xlabel(field_label(fx))
            ax.set_ylabel(field_label(fy))
        fig.suptitle(f"{study.name}: trim voltage and flutter margin")
        paths.append(_save(plt, fig, out / "design_contours.png"))
        return paths
    keys = [("flutter_q_Pa", "q_F [Pa]"), ("trim_voltage_V", "trim voltage [V]"),
            ("flutter_margin", "flutter margin"), ("closed_loop_max_real_per_s", "closed-loop max Re [1/s]")]
    fig, axes = plt.subplots(len(fields), len(keys), figsize=(3.6 * len(keys), 3.0 * len(fields)), squeeze=False)
    for i, f in enumerate(fields):
        for ax, (key, label) in zip(axes[i], keys):
            ax.scatter([r[f] for r in good], [r[key] for r in good], s=12)
            ax.set_xlabel(field_label(f))
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    fig.suptitle(study.name)
    paths.append(_save(plt, fig, out / "study_outputs.png"))
    return paths
