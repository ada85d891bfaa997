"""The controller over the flight envelope: a frozen-point design at every point of a grid,
its loop on the truth plant there, and the map of where it holds.

At each frozen point p = (Mach, altitude) of EnvelopeSpec's grid (extended by map_margin
beyond the envelope) the wing is the parametric model (builder.control.parametric) reduced
again at p inside the reference basis (ParametricModel.reduced_at), and the controller is
designed exactly as the build designs it at the reference (the sampled RSS-LQR of
[control] on the design model's first reduction.n_modes coordinates, the Kalman filter on
the plant FMU's plant_modes with the sensors' low-passes, at [fmu] step_size) for both
timing classes.  Its loop is closed on the truth plant at p (MAP_TRUTH_MODES coordinates)
and the disk margins are those of the build's check (builder.control.margins: each
electrode, both at once, the gyro).  A point holds when both timing classes are stable
and every margin is at or above the [control] floors.

Each point is one task (`design_point`); `envelope_map` runs them through a `mapper`
(the serial default, or the Dask one of builder.study.cluster, `smartwing envelope
--workers/--scheduler`).  What a task ships: the parametric model seen through the
sensors only (`slim`: the basis' rows at the sensors, which is all the loop reads), a
few MB instead of the 100 MB of a 400-mode basis.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..config import MASTERS, EnvelopeSpec, WingConfig
from .design import _whole, case_estimator, state_weight, weights
from .estimator import truth_margins, truth_stability
from .margins import alpha_for
from .parametric import ParametricModel, flight_condition, flight_parameters, flutter_boundary
from .rss import rss_lqr
from .sampled import make_loop
from .sensors import SensorModel

MAP_TRUTH_MODES = 120
"""Coordinates of the truth plant of each map point: on the default wing at the reference
its margins are within 1.4 % of the 378-mode plant's (all electrodes, Jacobi: alpha 0.3781
against 0.3727) and its spectral radius within 1e-5, at a quarter of the cost."""
MAP_FREQUENCY_POINTS = 600
"""Frequency points of each point's margin sweep (the refinement around the worst points
follows; at the reference 600 and 2500 give the same margins to 1e-4)."""


def slim(par: ParametricModel, sensors: SensorModel) -> tuple[ParametricModel, SensorModel]:
    """The model and sensors as the loop computations see them: the basis' rows at the
    sensors (surface_rows @ T) with identity sensor rows, the left basis dropped."""
    S = sensors.surface_rows
    ref = par.reference
    small = replace(ref, right=np.asarray(S @ ref.right), left=np.zeros((0, ref.n_modes)),
                    static_residual=np.asarray(S @ ref.static_residual))
    return replace(par, reference=small), replace(sensors, surface_rows=np.eye(S.shape[0]))


def map_axes(spec: EnvelopeSpec) -> tuple[np.ndarray, np.ndarray]:
    """(mach, altitude [m]) of the map: spec.grid points evenly over each envelope range,
    continued at the same spacing for map_margin of the range on either side (within the
    limits of piston theory from Mach 1.6 and of the standard atmosphere)."""
    out = []
    for (lo, hi), n, (lim_lo, lim_hi) in ((spec.mach, spec.grid[0], (1.6, 6.0)),
                                          (spec.altitude, spec.grid[1], (0.0, 86000.0))):
        step = (hi - lo) / (n - 1)
        extra = int(math.ceil(spec.map_margin * (n - 1) - 1e-9))
        ax = lo + step * np.arange(-extra, n + extra)
        out.append(ax[(ax >= lim_lo - 1e-9) & (ax <= lim_hi + 1e-9)])
    return out[0], out[1]


def design_point(cfg: WingConfig, par: ParametricModel, sensors: SensorModel, mach: float, altitude: float) -> dict:
    """The frozen-point design at (mach, altitude [m]) and its loop on the truth plant
    (module docstring): spectral radius and the worst disk alpha (dB / deg) per timing
    class, the open loop's largest growth rate [1/s], the trim voltage [V] and whether
    the point holds (stable, margins at the floors, trim inside the voltage limit)."""
    t0 = time.perf_counter()
    fl = flight_condition(mach, altitude)
    full = par.reduced_at(fl)
    design = full.leading(_whole(full, cfg.reduction.n_modes))
    plant = full.leading(_whole(full, cfg.fmu.plant_modes or 3 * cfg.reduction.n_modes))
    truth = full.leading(_whole(full, MAP_TRUTH_MODES))
    A, B = design.state_matrices()
    Q, R = weights(cfg, design)
    # strict=False: away from the case's point two of its mode clusters may meet (a
    # coalescence of modes 5-8 inside the envelope); the met cluster takes its factors' mean
    Qx = state_weight(cfg, design, strict=False)
    rss = rss_lqr(A, B, Q, R, Qx)
    h = cfg.fmu.step_size
    est = case_estimator(cfg, plant, design, sensors, h, strict=False)
    floor = alpha_for(cfg.control.gain_margin_floor_db, cfg.control.phase_margin_floor_deg)
    row = {"mach": float(mach), "altitude_m": float(altitude), "dynamic_pressure_Pa": fl.dynamic_pressure,
           "theta_K_Pa": float(flight_parameters(fl)[0]), "trim_voltage_V": float(design.trim_voltage),
           "open_loop_growth_per_s": float(np.max(par.eigenvalues(fl).real)), "truth_modes": truth.n_modes}
    holds = abs(design.trim_voltage) <= cfg.voltage_limit
    for m in MASTERS:
        loop = make_loop(cfg.control.law, A, B, rss.Q, rss.R, rss.K, h, m, Qx)
        rho = truth_stability(truth, sensors, est, loop, design)["spectral_radius"]
        row[f"spectral_radius_{m}"] = float(rho)
        if rho < 1.0:
            r = truth_margins(truth, sensors, est, loop, design, points=MAP_FREQUENCY_POINTS)
            alpha = min(v["alpha"] for v in r["margins"].values())     # every break, as the build
        else:
            alpha = 0.0
        row[f"alpha_{m}"] = float(alpha)
        holds = holds and rho < 1.0 and alpha >= floor
    row["holds"] = bool(holds)
    row["seconds"] = time.perf_counter() - t0
    return row


def _task(shared, item):
    cfg, par, sensors = shared
    return design_point(cfg, par, sensors, *item)


def serial_map(fn, shared, items, progress=None) -> list:
    """The mapper of one process: [fn(shared, item) for item in items], with
    progress(done, total) after each."""
    out = []
    for k, it in enumerate(items):
        out.append(fn(shared, it))
        if progress is not None:
            progress(k + 1, len(items))
    return out


def envelope_map(cfg: WingConfig, par: ParametricModel, sensors: SensorModel, mapper=serial_map,
                 progress=None) -> dict:
    """Every point of map_axes(cfg.envelope) designed and checked (design_point), one task
    each through mapper(fn, shared, items, progress).  Returns the axes, the rows (Mach
    fastest), the floors and the wall time."""
    mach, alt = map_axes(cfg.envelope)
    items = [(float(m), float(z)) for z in alt for m in mach]
    small = slim(par, sensors)
    t0 = time.perf_counter()
    rows = mapper(_task, (cfg, *small), items, progress)
    seconds = time.perf_counter() - t0
    return {"mach": mach.tolist(), "altitude_m": alt.tolist(), "rows": rows, "seconds": seconds,
            "flutter_altitude_m": flutter_altitudes(par, mach),
            "floors": {"gain_margin_dB": cfg.control.gain_margin_floor_db,
                       "phase_margin_deg": cfg.control.phase_margin_floor_deg,
                       "alpha": float(alpha_for(cfg.control.gain_margin_floor_db,
                                                cfg.control.phase_margin_floor_deg))},
            "envelope": {"mach": list(cfg.envelope.mach), "altitude_m": list(cfg.envelope.altitude)},
            "step_size_s": cfg.fmu.step_size, "truth_modes": MAP_TRUTH_MODES}


FLUTTER_BASIS_MODES = 60
"""Coordinates of the parametric model whose flutter boundary the map draws (the plant
FMU's 30 are within 0.06 % of full rebuilds in q_F: validation case envelope_plant)."""


def flutter_altitudes(par: ParametricModel, mach) -> list:
    """Per Mach number, the altitude [m] of the open-loop flutter boundary (the q_F of
    parametric.flutter_boundary at the speed of sound of 41 km, near the boundary, as
    standard-atmosphere altitude at that Mach number), None where there is none."""
    from ..aero.flutter import altitude_for_q
    from .design import _whole
    small = par.leading(_whole(par.reference, FLUTTER_BASIS_MODES))
    out = []
    for m in mach:
        q_f, _ = flutter_boundary(small, flight_condition(float(m), 41000.0))
        out.append(altitude_for_q(q_f, float(m)) if q_f is not None else None)
    return out


def holding_altitudes(result: dict) -> dict:
    """Per Mach number of the map, the lowest altitude [m] from which every point above
    (up to the map's top) holds, or None."""
    out = {}
    for m in result["mach"]:
        pts = sorted((r["altitude_m"], r["holds"]) for r in result["rows"] if r["mach"] == m)
        lowest = None
        for z, ok in reversed(pts):
            if not ok:
                break
            lowest = z
        out[m] = lowest
    return out


def plot_envelope_map(result: dict, path, title: str = "") -> None:
    """The map as a PNG: the worst disk alpha over both timing classes (0 where unstable)
    in colour, the points that hold ringed, the envelope box and the flutter boundary."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    mach, alt = np.array(result["mach"]), np.array(result["altitude_m"]) / 1e3
    rows = {(r["mach"], r["altitude_m"]): r for r in result["rows"]}
    A = np.array([[min(rows[(m, z * 1e3)][f"alpha_{k}"] for k in MASTERS) for m in mach] for z in alt])
    fig, ax = plt.subplots(figsize=(8, 6))
    pc = ax.pcolormesh(mach, alt, A, shading="nearest", cmap="viridis", vmin=0.0, vmax=max(0.6, A.max()))
    fig.colorbar(pc, ax=ax, label="worst disk margin alpha (both timing classes; 0: unstable)")
    for (m, z), r in rows.items():
        if r["holds"]:
            ax.plot(m, z / 1e3, "o", mfc="none", mec="w", ms=9)
        elif max(r[f"spectral_radius_{k}"] for k in MASTERS) >= 1.0:
            ax.plot(m, z / 1e3, "x", color="r", ms=7)
    zf = result.get("flutter_altitude_m")
    if zf:
        ax.plot(mach, [np.nan if z is None else z / 1e3 for z in zf], color="orange", ls="--", lw=1.5)
    e = result["envelope"]
    ax.add_patch(plt.Rectangle((e["mach"][0], e["altitude_m"][0] / 1e3), e["mach"][1] - e["mach"][0],
                               (e["altitude_m"][1] - e["altitude_m"][0]) / 1e3, fill=False, ec="w", lw=2, ls=":"))
    f = result["floors"]
    ax.set_xlabel("Mach number")
    ax.set_ylabel("altitude [km]")
    ax.set_title(title or "frozen-point designs over the envelope")
    fig.text(0.01, 0.01, f"o holds (both timing classes stable, alpha >= {f['alpha']:.3f}: {f['gain_margin_dB']:g} "
                         f"dB / {f['phase_margin_deg']:g} deg);  x unstable;  no mark: stable below the floors\n"
                         f"-- open-loop flutter altitude;  ... the envelope;  h = {result['step_size_s'] * 1e3:g} ms, "
                         f"{result['truth_modes']}-mode truth plant at each point", fontsize=7, va="bottom")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
