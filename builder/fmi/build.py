"""The whole build of one case: config -> aeroelastic model -> design (builder.control) ->
FMU data (builder.fmi.content) -> compile (native) or pythonfmu build (python) ->
modelDescription and zip (builder.fmi.package) -> SSP, design report, build summary and
stability map -> atomic publish (builder.fmi.publish).

Two backends, built from the same variable table (builder.fmi.interface) and the same
matrices: native (the default; a C99 runtime, nothing but the FMU in the host) and python
(``--backend python``, pythonfmu slaves that need Python with numpy in the host).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from .. import __version__
from ..aero.aeroelastic import build_aeroelastic
from ..config import MASTERS, WingConfig
from ..control.design import (ControllerDesign, design_controller, plot_margins, plot_noise_tradeoff, robustness,
                               served_steps_map)
from ..control.report import design_report, failed_checks, report_summary
from ..control.sampled import plot_stability_map
from ..errors import SmartwingError
from .content import content_guid, fmu_data, loop_condition, served_steps
from .interface import CONTROLLER_FILE, CONTROLLER_NAME, PLANT_FILE, PLANT_NAME, SSP_FILE, sensor_port
from .package import build_fmu, build_native_fmu, interface_markdown, write_ssp
from .publish import OutputError, _publish, _stage_dir
from .toolchain import choose_backend

class DesignCheckError(SmartwingError, ValueError):
    """The controller design fails a check of the loop that the FMUs would run."""


BLAS_THREADS = 1
"""BLAS (and OpenMP) threads of a build, whatever the caller's environment.  The thread
count changes the rounding of the dense eigen-solves and products (OpenBLAS splits a
reduction across threads), so a build's numbers depend on it; with the count fixed, a
user's ``smartwing build`` and the test suite's build (tests/conftest.py runs one thread)
write the same fmus/ on one machine, which tests/fmi/test_fmu.py checks against the
committed set.  The price is the dense steps' BLAS parallelism on a machine with idle
cores (SuperLU, the sparse factorisations, runs one thread anyway); on a loaded machine
more threads than free cores only spin (tests/conftest.py)."""


def build(cfg: WingConfig, out_dir, progress=print, backend: str = "auto", cross: bool = False,
          allow_failed_checks: bool = False, envelope_mapper=None) -> dict:
    """Run the offline chain for one case and write the FMUs, the SSP, the stability map
    and the build summary (build_summary.json, design_report.json, design_summary.txt,
    stability_map.png, margins.png, noise_tradeoff.png) into out_dir.

    backend: "native" (C runtime; a C compiler is required), "python" (pythonfmu), or
    "auto" (native when a compiler is found, else python with one warning line through
    progress); cross: also build win64 and darwin64 binaries with zig ([cross] extra).
    Refused before any FMU is written (DesignCheckError): a sampled closed loop that is
    unstable at [fmu] step_size under [fmu] master with [control] law (the message names
    the largest stable step), and, unless allow_failed_checks, any failed design check
    (peak voltages within the limit, closed loops stable).

    envelope_mapper: a mapper(fn, shared, items, progress) (builder.control.envelope's
    serial_map, or builder.study.cluster.dask_mapper for --workers/--scheduler): also
    design and check every frozen point of the [envelope] map on the ladder's largest
    truth plant (builder.control.envelope.envelope_map) and write envelope_map.json and
    envelope_map.png.  EnvelopeError when the case has no [envelope] or no sensors."""
    if envelope_mapper is not None:
        _check_envelope_map(cfg)
    from threadpoolctl import threadpool_limits
    backend, compiler = choose_backend(backend, cross, warn=progress, fmi=cfg.fmu.fmi_version)
    final = Path(out_dir)
    out = _stage_dir(final)                # everything is written here, then moved into place
    try:
        with threadpool_limits(limits=BLAS_THREADS):         # reproducible rounding (BLAS_THREADS)
            summary = _build_into(cfg, out, progress, backend, compiler, cross, allow_failed_checks,
                                  envelope_mapper)
        _publish(out, final)
    except OSError as exc:
        if isinstance(exc, SmartwingError):
            raise
        raise OutputError(f"--out {final}: the build failed while writing ({exc.strerror or exc}); the previous "
                          f"set in {final} is unchanged") from None
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return summary


def _build_into(cfg: WingConfig, out: Path, progress, backend: str, compiler, cross: bool,
                allow_failed_checks: bool, envelope_mapper=None) -> dict:
    t0 = time.perf_counter()
    timings = {}

    def step(label, fn):
        progress(f"[{time.perf_counter() - t0:6.1f} s] {label} ...")
        t = time.perf_counter()
        r = fn()
        timings[label] = round(time.perf_counter() - t, 3)
        return r
    model = step("finite elements, aerodynamics, trim, deformed structure", lambda: build_aeroelastic(cfg))
    des = step("modal reduction (every mode below 5 kHz for the truth plants) and RSS-LQR design",
               lambda: design_controller(cfg, model, progress=lambda msg: progress(f"           {msg}"), ladder=True))
    # the served-steps map (its own threads, builder.control.threads) runs beside the design
    # report, whose checks leave a core idle much of the time: the two share nothing but the
    # largest truth plant's modal hold (computed once, under its lock) and each evaluation is
    # single-threaded and deterministic, so the results are the bytes of one after the other.
    # The report's refusal stops the map (cancel) and the build raises as before.
    import threading
    from concurrent.futures import ThreadPoolExecutor
    steps = tuple(float(v) for v in served_steps(des, cfg.fmu.step_range))
    cancel = threading.Event()
    with ThreadPoolExecutor(1) as beside:
        served_future = beside.submit(served_steps_map, cfg, des, steps, cancel=cancel)
        try:
            rep = step("design report (truth-plant ladder, disk margins)", lambda: design_report(cfg, model, des))
            _refuse_failed_design(cfg, des, rep, allow_failed_checks)
            data = fmu_data(cfg, model, des)
            # the report's two plots need nothing of the map: drawn while it runs (they would
            # otherwise run after it, beside the compilers, on one core)
            _report_plots(cfg, des, rep, out)
            # the phase is what is left of the map once the report and its plots are done
            served = step("the loop over the served steps, both timing classes", served_future.result)
        except BaseException:
            cancel.set()
            raise
    if not served["stable"] and not allow_failed_checks:
        bad = [(m, h, r) for m, rs in served["spectral_radius"].items() for h, r in zip(served["grid_s"], rs)
               if r >= 1.0]
        m, h, r = bad[0]
        raise DesignCheckError(
            f"the controller would be unstable at h = {h:.4g} s under the {m} timing class (spectral radius "
            f"{r:.6f} with the truth plant), inside the served steps [fmu] step_range = "
            f"[{served['grid_s'][0]:g}, {served['grid_s'][-1]:g}] s; no FMU written: narrow [fmu] step_range")
    loop = loop_condition(des, cfg.fmu.step_size)
    guid = {kind: content_guid(cfg, kind, backend) for kind in ("plant", "controller")}
    descriptions = {"plant": _plant_description(cfg, des),
                    "controller": f"RSS-LQR controller of the smart wing '{cfg.name}'"}
    def stability_plot():
        plot_stability_map(des.stability, cfg.fmu.step_size, out / "stability_map.png",
                           f"{cfg.name}: sampled closed loop against the step", served)
    if backend == "native":
        make = lambda kind, ident, arrays, table, file: build_native_fmu(
            kind, ident, arrays, table, guid[kind], descriptions[kind], cfg, out / file, compiler, cross)
        # the two FMUs compile in separate temporary folders, one thread each (the
        # compiler runs as a subprocess), and the stability map is drawn meanwhile (the
        # only pyplot user at that time): the build's last second overlaps
        from concurrent.futures import ThreadPoolExecutor

        def both():
            with ThreadPoolExecutor(3) as pool:
                p = pool.submit(make, "plant", PLANT_NAME, data.plant_native, data.plant_vars, PLANT_FILE)
                c = pool.submit(make, "controller", CONTROLLER_NAME, data.controller_native, data.controller_vars,
                                CONTROLLER_FILE)
                m = pool.submit(stability_plot)
                m.result()
                return p.result(), c.result()
        plant, ctrl = step("plant and controller FMUs (native, compiled in parallel) and the stability map", both)
    else:
        plant = step("plant FMU (pythonfmu)", lambda: build_fmu(
            "smartwing_plant.py", "plant.npz", data.plant, data.plant_vars, guid["plant"], descriptions["plant"], cfg,
            out / PLANT_FILE))
        ctrl = step("controller FMU (pythonfmu)", lambda: build_fmu(
            "smartwing_controller.py", "controller.npz", data.controller, data.controller_vars, guid["controller"],
            descriptions["controller"], cfg, out / CONTROLLER_FILE))
    fmi = cfg.fmu.fmi_version
    # SSP 1.0 has neither array connectors nor FMI 3.0 components (fmi3 module docstring)
    ssp = step("SSP", lambda: write_ssp(out / SSP_FILE, plant, ctrl, data, cfg)) if fmi == 2 else None
    if backend != "native":
        step("stability map", stability_plot)
    env_map = (step("frozen-point designs over the envelope map", lambda: _envelope_map(cfg, model, des, out,
                                                                                         envelope_mapper, progress))
               if envelope_mapper is not None else None)
    rep["source"] = Path(cfg.source).name          # no machine-specific paths in fmus/
    (out / "design_report.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "design_summary.txt").write_text(report_summary(rep) + "\n")
    summary = {"case": cfg.name, "source": Path(cfg.source).name, "version": __version__, "backend": backend,
               "fmi_version": fmi,
               "fmus": {"plant": plant.name, "controller": ctrl.name, "ssp": ssp.name if ssp else None},
               "guid": guid,
               "free_dof": model.n_free, "retained_modes": des.reduced.n_modes,
               "inputs": list(des.reduced.electrode_names), "trim_voltage_V": des.reduced.trim_voltage,
               "roll_rate_design_rad_per_s": des.reduced.roll_rate,
               "step_size_s": cfg.fmu.step_size, "stop_time_s": cfg.fmu.stop_time,
               "master": des.loop.master, "law": des.loop.law,
               "sampled_loop": {"spectral_radius": des.loop.spectral_radius,
                                "largest_stable_step_s": des.largest_stable_step,
                                "accepted_step_range_s": [float(v) for v in data.controller["step_range"]],
                                "peak_voltage_V": max(rep["sampled"]["manoeuvre"]["peak_voltage_V"],
                                                      rep["sampled"]["mode_decay"]["peak_voltage_V"]),
                                "max_rate_deviation_after_2s": rep["sampled"]["manoeuvre"][
                                    "max_rate_deviation_after_2s"]},
               "other_ordering": _other_ordering(des.loop),
               "served_steps": {"step_range_s": [float(v) for v in data.controller["step_range"]], **served},
               "feedback": des.feedback,
               "plant_modes": des.truth_plant.n_modes,
               "truth_plant": ({"spectral_radius": des.truth["spectral_radius"], "stable": des.truth["stable"],
                                "estimator": des.truth["estimator"], "estimator_modes": des.truth["estimator_modes"]}
                               if des.truth is not None else None),
               "sensors": ([{"name": sp.name, "kind": sp.kind, "unit": sp.unit, "port": sensor_port(sp.name),
                             "noise_input": f"noise_{sp.name}", "noise_density_per_sqrt_Hz": sp.noise_density,
                             "noise_std_at_step": float(sd),
                             "droppable": (not des.drop_one[k]["blind"]) if des.drop_one is not None else None,
                             "blind_without": des.drop_one[k]["blind"] if des.drop_one is not None else None}
                            for k, (sp, sd) in enumerate(zip(des.sensors.specs,
                                                             des.sensors.noise_std(cfg.fmu.step_size)))]
                           if des.sensors is not None else []),
               "stability_map": des.stability,
               "robustness": ({"ladder": rep["robustness"]["ladder"], "worst_disk_alpha": rep["robustness"]["worst_alpha"],
                               "margins": rep["robustness"]["margins"], "floors": rep["robustness"]["floors"],
                               "bound_alpha_one_electrode": rep["robustness"]["bound_alpha_one_electrode"],
                               "wing_family": rep["robustness"].get("wing_family")}
                              if "robustness" in rep else None),
               "acceleration_loop": loop,
               "closed_loop_max_real_per_s": rep["poles"]["closed_loop_max_real_per_s"],
               "peak_voltage_V": rep["manoeuvre"]["peak_voltage_V"], "voltage_limit_V": rep["voltage_limit_V"],
               "failed_checks": failed_checks(rep),
               "envelope": _envelope_summary(cfg, model, des) if cfg.envelope.enabled else None}
    # Run-specific figures (timings) stay out of build_summary.json, which is committed
    # with fmus/: a rebuild of the same case leaves it unchanged, with or without the
    # envelope map (whose own file, envelope_map.json, holds it).
    (out / "build_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "interface.md").write_text(interface_markdown(data, cfg))
    extra = {"envelope_map": env_map} if env_map is not None else {}
    return {**summary, **extra, "timings_s": timings, "total_s": round(time.perf_counter() - t0, 3)}


ENVELOPE_SUMMARY_MACH_POINTS = 5
"""Mach numbers at which build_summary.json gives the plant's open-loop flutter altitude."""


def _envelope_summary(cfg: WingConfig, model, des: ControllerDesign) -> dict:
    """The plant FMU's envelope, its reference condition and the open-loop flutter altitude
    [m] of the plant's own parametric model at ENVELOPE_SUMMARY_MACH_POINTS Mach numbers
    over it (what a trajectory plot draws; builder.control.envelope.flutter_altitudes)."""
    import numpy as np

    from ..control.envelope import flutter_altitudes
    from ..control.parametric import parametric_model
    env = cfg.envelope
    mach = np.linspace(env.mach[0], env.mach[1], ENVELOPE_SUMMARY_MACH_POINTS)
    return {"mach": list(env.mach), "altitude_m": list(env.altitude),
            "reference": {"mach": cfg.flight.mach, "altitude_m": cfg.flight.altitude},
            "flutter_altitude_m": {"mach": [float(m) for m in mach],
                                   "altitude_m": flutter_altitudes(parametric_model(model, des.truth_plant), mach)}}


def _check_envelope_map(cfg: WingConfig) -> None:
    """Refuse, before any work, a map the case cannot have (EnvelopeError)."""
    from ..control.parametric import EnvelopeError
    if not cfg.envelope.enabled:
        raise EnvelopeError(f"{Path(cfg.source).name}: --envelope-map needs an [envelope] section (mach and "
                            "altitude ranges, grid) in the case")
    if cfg.control.feedback != "sensors":
        raise EnvelopeError(f"{Path(cfg.source).name}: --envelope-map designs the sensor-feedback controller; "
                            f'[control] feedback = "{cfg.control.feedback}" given, "sensors" required')


def _envelope_map(cfg: WingConfig, model, des: ControllerDesign, out: Path, mapper, progress) -> dict:
    """The map of frozen-point designs (builder.control.envelope) on the ladder's largest
    truth plant, written as envelope_map.json and .png; returns its summary for the
    command line (points that hold, the lowest holding altitude per Mach number), which
    build_summary.json does not carry (envelope_map.json holds it all)."""
    from ..control.envelope import envelope_map, holding_altitudes, plot_envelope_map
    from ..control.parametric import parametric_model
    par = parametric_model(model, des.ladder[-1])
    last = [0.0]

    def report(done, total):
        if done == total or time.perf_counter() - last[0] > 10.0:
            last[0] = time.perf_counter()
            progress(f"           envelope map: {done}/{total} points designed and checked")
    result = envelope_map(cfg, par, des.sensors, mapper, report)
    (out / "envelope_map.json").write_text(json.dumps(result, indent=1) + "\n")
    plot_envelope_map(result, out / "envelope_map.png",
                      f"{cfg.name}: frozen-point designs over the envelope ({par.n_modes}-mode basis)")
    held = holding_altitudes(result)
    return {"file": "envelope_map.json", "points": len(result["rows"]),
            "holding_points": sum(1 for r in result["rows"] if r["holds"]),
            "lowest_holding_altitude_m": {f"{m:.4g}": z for m, z in held.items()},
            "basis_modes": par.n_modes, "truth_modes": result["truth_modes"]}


def _other_ordering(loop) -> dict:
    """The design-step gain run under the other timing class than it is designed for: what
    a controller that did not find its class would do (it does: the controller FMU uses the
    class it finds from V_held; kept as the figure of why that matters)."""
    other = "jacobi" if loop.master == "gauss-seidel" else "gauss-seidel"
    rho = loop.spectral_radius_under(other)
    return {"master": other, "spectral_radius": rho, "stable": rho < 1.0}


def _report_plots(cfg: WingConfig, des: ControllerDesign, rep: dict, out: Path) -> None:
    """noise_tradeoff.png and margins.png of the design report (when it has them), in out."""
    if rep.get("noise_tradeoff"):
        plot_noise_tradeoff(rep["noise_tradeoff"], out / "noise_tradeoff.png",
                            f"{cfg.name}: sensor noise against mode decay, h = {cfg.fmu.step_size * 1e3:g} ms")
    rob = robustness(cfg, des)
    if rob:
        plot_margins(rob, out / "margins.png", f"{cfg.name}: disk margins on the {rob['largest_plant_modes']}-mode "
                                                 f"truth plant, h = {cfg.fmu.step_size * 1e3:g} ms")


def _refuse_failed_design(cfg: WingConfig, des: ControllerDesign, rep: dict, allow_failed_checks: bool) -> None:
    loop = des.loop
    if loop.spectral_radius >= 1.0:
        lim = des.largest_stable_step
        raise DesignCheckError(
            f"the {loop.law} law is unstable at [fmu] step_size = {loop.h:g} s under a {loop.master} master "
            f"(spectral radius {loop.spectral_radius:.4f}); the largest stable step is {lim:.4g} s: set "
            f"[fmu] step_size <= {lim:.4g}" + ("" if loop.law == "sampled" else ' or [control] law = "sampled"'))
    tr = des.truth
    if tr is not None and not tr["stable"]:
        modes = sorted({u["mode"] for u in tr["unstable"]})
        worst = tr["unstable"][0]
        hint = ('[control] feedback = "sensors"' if des.estimator is None else
                '[control] estimator = "kalman"' if des.estimator.kind != "kalman" else
                "more sensors, a larger [control] process_noise or a smaller [fmu] step_size")
        raise DesignCheckError(
            f"the truth plant ({tr['plant_modes']} modes, [fmu] plant_modes) makes the {loop.law} law with "
            f"{des.feedback} feedback ({tr['estimator']} on {tr['estimator_modes']} modes) unstable at "
            f"[fmu] step_size = {loop.h:g} s under a {loop.master} master: spectral radius "
            f"{tr['spectral_radius']:.6f}; unstable: {', '.join(modes)} (fastest {worst['growth_per_s']:+.4g} 1/s "
            f"at {worst['frequency_Hz']:.4g} Hz). No FMU written; try {hint}, or [fmu] plant_modes = "
            f"{des.reduced.n_modes} to build the design model itself as the plant (no spillover shown)")
    rob = rep.get("robustness")
    if rob and not rob["ladder_stable"]:
        bad = [(r["modes"], m, r[m]) for r in rob["ladder"] for m in ("gauss-seidel", "jacobi") if r[m] >= 1.0]
        modes, m, rho = bad[-1]
        raise DesignCheckError(
            f"the controller loses stability on a richer wing: with the {modes}-mode truth plant (the ladder "
            f"{', '.join(str(r['modes']) for r in rob['ladder'])} modes, the largest every mode below 5 kHz) the loop "
            f"at [fmu] step_size = {loop.h:g} s under the {m} timing class has spectral radius {rho:.6f}. No FMU "
            "written; try a lower [[sensors]] cutoff_hz or higher filter_order (the low-passes gain-stabilise the "
            "modes the estimator does not model), or a smaller [control] process_noise")
    fam = (rob or {}).get("wing_family")
    if fam and not fam["family_stable"] and not allow_failed_checks:
        w = fam["family_worst"]
        bad = [f"{row['plant']} ({m} {row[m]:.5f})" for row in fam["family"] for m in ("gauss-seidel", "jacobi")
               if row[m] >= 1.0]
        raise DesignCheckError(
            f"the controller does not hold the wing family at [fmu] step_size = {loop.h:g} s: unstable on "
            f"{', '.join(bad)}; worst {w['plant']} under the {w['timing']} timing class, spectral radius "
            f"{w['spectral_radius']:.6f} (the design's plant perturbed by projection, builder.control.family). No FMU "
            "written; change the design ([control] weights, process_noise, input_noise) or the flight point "
            "(smartwing build --allow-failed-checks writes them anyway)")
    if rob and not rob["margins_above_floors"] and not allow_failed_checks:
        worst = min(((m, k, v) for m, per in rob["margins"].items() for k, v in per.items()),
                    key=lambda t: t[2]["alpha"])
        m, k, v = worst
        fl = rob["floors"]
        raise DesignCheckError(
            f"disk margin below the floors [control] gain_margin_floor_db = {fl['gain_margin_dB']:g} dB and "
            f"phase_margin_floor_deg = {fl['phase_margin_deg']:g} deg: at {k.replace('_', ' ')}, {m} timing class, "
            f"{v['gain_margin_dB']:.2f} dB / {v['phase_margin_deg']:.1f} deg (alpha {v['alpha']:.3f} at "
            f"{v['frequency_Hz']:.1f} Hz) on the {rob['largest_plant_modes']}-mode truth plant at h = {loop.h:g} s "
            f"(no controller exceeds alpha {rob['bound_alpha_one_electrode']:.3f} at an electrode at this step). "
            "No FMU written; lower the floors in [control], or change the design (smartwing build "
            "--allow-failed-checks writes them anyway)")
    failed = [k for k in failed_checks(rep) if k not in ("truth_plant_stable", "largest_truth_plant_stable",
                                                           "disk_margins_above_floors", "wing_family_stable")]
    if failed and not allow_failed_checks:
        peak = max(rep["sampled"]["manoeuvre"]["peak_voltage_V"], rep["sampled"]["mode_decay"]["peak_voltage_V"])
        detail = {"peak_voltage_within_limit": f"peak {peak:.1f} V > limit {des.voltage_limit:.1f} V"}
        raise DesignCheckError("design check(s) failed: " + ", ".join(
            f"{k}" + (f" ({detail[k]})" if k in detail else "") for k in failed) +
            "; no FMU written (smartwing build --allow-failed-checks writes them anyway)")


def _plant_description(cfg: WingConfig, des: ControllerDesign) -> str:
    return (f"Reduced aeroelastic smart wing '{cfg.name}': roll + {des.reduced.n_modes} nonorthogonal modal "
            f"coordinates, Mach {cfg.flight.mach:g}, q = {cfg.flight.dynamic_pressure:.1f} Pa")


def summary_text(s: dict) -> str:
    lp, sl = s["acceleration_loop"], s["sampled_loop"]
    smap = s["stability_map"]

    def lim(law, m):
        r = smap[law][m]
        return (">= " if r["stable_on_grid"] else "") + f"{r['largest_stable_step_s'] * 1e3:.3g} ms"
    files = ", ".join(f for f in s["fmus"].values() if f)
    lines = [f"built {files} for '{s['case']}' (FMI {s['fmi_version']}.0, {s['backend']} backend) in "
             f"{s['total_s']:.1f} s",
             f"  plant        {s['free_dof']} free DOF -> {s['plant_modes']} modes (truth plant; the design model "
             f"{s['retained_modes']}); inputs {', '.join(s['inputs'])}; trim {s['trim_voltage_V']:.2f} V",
             f"  controller   {s['law']} RSS-LQR for h = {s['step_size_s'] * 1e3:g} ms, {s['master']} master: "
             f"spectral radius {sl['spectral_radius']:.6f}; roll within {100 * sl['max_rate_deviation_after_2s']:.3f} % "
             f"after 2 s; peak {sl['peak_voltage_V']:.1f} V (clipped at {s['voltage_limit_V']:.0f} V)",
             f"  stable steps sampled law: gauss-seidel {lim('sampled', 'gauss-seidel')}, jacobi "
             f"{lim('sampled', 'jacobi')}; continuous law: gauss-seidel {lim('continuous', 'gauss-seidel')}, "
             f"jacobi {lim('continuous', 'jacobi')} (stability_map.png)",
             f"  continuous   max Re {s['closed_loop_max_real_per_s']:+.3f} 1/s; at h = {lp['step_size_s'] * 1e3:g} ms "
             f"naive one-step-delay master: rho(K B) = {lp['rho_KB']:.4g}, spectral radius "
             f"{lp['naive_spectral_radius']:.4g} ({'stable' if lp['naive_stable'] else 'UNSTABLE'})"]
    sv = s["served_steps"]
    lines.append(f"  any step     the controller designs itself for the host's step in [{sv['step_range_s'][0] * 1e3:g}, "
                 f"{sv['step_range_s'][1] * 1e3:g}] ms and finds the timing class itself; truth loop over "
                 f"{len(sv['grid_s'])} steps x 2 classes: worst spectral radius {sv['worst']:.6f}")
    tp = s.get("truth_plant")
    if tp is not None:
        lines.append(f"  feedback     {s['feedback']} ({len(s['sensors'])} sensors, {tp['estimator']} on "
                     f"{tp['estimator_modes']} modes): with the truth plant spectral radius {tp['spectral_radius']:.6f}")
    rb = s.get("robustness")
    if rb:
        lad = rb["ladder"]
        lines.append(f"  richer wing  truth plants of {', '.join(str(r['modes']) for r in lad)} modes (to "
                     f"{lad[-1]['highest_frequency_Hz']:.0f} Hz): spectral radius up to "
                     f"{max(max(r['gauss-seidel'], r['jacobi']) for r in lad):.6f} at h = {s['step_size_s'] * 1e3:g} ms")
        worst = min(((m, k, v) for m, per in rb["margins"].items() for k, v in per.items()),
                    key=lambda t: t[2]["alpha"])
        lines.append(f"  margins      worst disk margin {worst[2]['gain_margin_dB']:.2f} dB / "
                     f"{worst[2]['phase_margin_deg']:.1f} deg ({worst[1].replace('_', ' ')}, {worst[0]} class; floors "
                     f"{rb['floors']['gain_margin_dB']:g} dB / {rb['floors']['phase_margin_deg']:g} deg) (margins.png, "
                     "noise_tradeoff.png)")
        fam = rb.get("wing_family")
        for name, what in (("family", "perturbed wing"), ("neighbourhood", "flight +-1 km, Mach +-0.05")):
            if fam and fam.get(name):
                w = fam[f"{name}_worst"]
                n_ok = sum(row[m] < 1.0 for row in fam[name] for m in MASTERS)
                lines.append(f"  {'wing family' if name == 'family' else 'neighbours':<12} {what} ({len(fam[name])}, "
                             f"projected) x 2 classes: {n_ok}/{2 * len(fam[name])} stable, worst spectral radius "
                             f"{w['spectral_radius']:.6f} ({w['plant']}, {w['timing']})")
    if s["failed_checks"]:
        lines.append(f"  WARNING      failed design checks (written with --allow-failed-checks): "
                     f"{', '.join(s['failed_checks'])}")
    return "\n".join(lines)
