"""The ``smartwing`` command line.

    smartwing validate --list            list the validation cases
    smartwing validate CASE [--fast]     run one case: one line of JSON, exit 1 if it fails
    smartwing validate [--fast]          run every case, write validation/report/ (report.md, PNGs)
    smartwing info [CONFIG]              check a case file and summarise its structural model
    smartwing flutter [CONFIG]           flutter/divergence boundaries, trim, summary, plots
    smartwing design [CONFIG]            reduction + RSS-LQR: design report (JSON, text), FRF plot
    smartwing build [CONFIG] [--out D] [--backend native|python] [--cross] [--fmi 2|3]
                                         plant + controller FMUs, SSP, build summary (default ./fmus)
    smartwing cosim [FMU_DIR] [--plot]   co-simulate the FMUs: roll manoeuvre and mode decay, CSV, PNGs
    smartwing modes [CONFIG] [--out D]   mode shapes and the trim twist to VTK/XDMF (ParaView) and PNG
    smartwing study FILE [--workers N] [--scheduler ADDR] [--out D]
                                         parameter or robustness study on Dask: Parquet/CSV table, plots

Exit codes: 0 success, 1 a validation case failed, a co-simulation diverged or a study
case failed, 2 bad
input or a refused build (configuration problems are listed field by field, a failed
design check by name, never as a traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from .errors import SmartwingError


def _progress(label: str):
    """A progress callback that writes a one-line bar to stderr (only on a terminal)."""
    if not sys.stderr.isatty():
        return None

    def report(done: int, total: int) -> None:
        sys.stderr.write(f"\r{label}: {done}/{total}")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return report


def _cmd_validate(args) -> int:
    from validation import all_cases
    registry = all_cases()
    if args.list:
        for name, mod in registry.items():
            print(f"{name:18s} {mod.SUMMARY}")
        return 0
    names = [args.case] if args.case else list(registry)
    if args.case and args.case not in registry:
        print(f"smartwing validate: case {args.case!r} is unknown; one of {sorted(registry)}", file=sys.stderr)
        return 2
    failed = 0
    rows = []
    for name in names:
        t0 = time.perf_counter()
        result = registry[name].run(fast=args.fast)
        sec = time.perf_counter() - t0
        rows.append((registry[name], result, sec))
        print(result.json_line(), flush=True)
        print(f"# {name}: {'passed' if result.passed else 'FAILED'} in {sec:.1f} s", file=sys.stderr, flush=True)
        if args.verbose:
            print(json.dumps(result.details, indent=1, default=float), file=sys.stderr)
        failed += not result.passed
    if not args.case and not args.no_report:
        from validation.report import write_report
        md = write_report(rows, args.report, args.fast, log=lambda m: print(m, file=sys.stderr))
        print(f"# report: {md} ({len(rows) - failed} of {len(rows)} passed)", file=sys.stderr)
    return 1 if failed else 0


def _cmd_info(args) -> int:
    import numpy as np
    import scipy.sparse.linalg as spla

    from . import config
    from .fe.structure import build_structure
    cfg = config.load(args.config) if args.config else config.load_default()
    _warn(cfg)
    t0 = time.perf_counter()
    model = build_structure(cfg, progress=_progress("assembly"))
    t1 = time.perf_counter() - t0
    m = model.mesh
    print(f"case        : {cfg.name} ({cfg.source})")
    print(f"planform    : chord {cfg.geometry.chord:g} m, semi-span {cfg.geometry.semi_span:g} m, "
          f"{cfg.geometry.model} wing, thickness {cfg.thickness * 1e3:g} mm")
    print(f"mesh        : {m.shape[0]} x {m.shape[1]} x {m.shape[2]} = {m.n_elements} bricks "
          f"({cfg.mesh.element}), {m.n_nodes} nodes, {4 * m.n_nodes} DOF "
          f"({3 * m.n_nodes} displacement + {m.n_nodes} potential)")
    print(f"free DOF    : {model.n_free} displacement, {model.internal_nodes.size} condensed potentials")
    print(f"electrodes  : " + ", ".join(f"{e.name} ({'0 V' if e.grounded else 'input'}, "
                                         f"{model.electrode_nodes[e.name].size} nodes)" for e in cfg.electrodes))
    print(f"mass        : {model.global_matrices.total_mass:.6g} kg; assembled in {t1:.2f} s")
    k = min(6, model.n_free - 2)
    lam = spla.eigsh(model.stiffness.tocsc(), k, model.mass.tocsc(), sigma=0.0, which="LM",
                     return_eigenvectors=False)
    f = np.sort(np.sqrt(np.abs(lam))) / (2 * np.pi)
    print("frequencies : " + ", ".join(f"{v:.4g}" for v in f) + " Hz (in vacuo, open-circuit interior potentials)")
    return 0


def _warn(cfg) -> None:
    for w in cfg.warnings:
        print(f"warning: {w}", file=sys.stderr)


def _cmd_flutter(args) -> int:
    from pathlib import Path

    from . import config
    from .aero.aeroelastic import build_aeroelastic
    from .aero.flutter import BASIS_MODES, flutter_analysis, plot_flutter, summary
    if args.points < 2:
        print(f"smartwing flutter: --points = {args.points}; an integer >= 2 is required (sweep points)",
              file=sys.stderr)
        return 2
    if args.modes is not None and args.full_order:
        print("smartwing flutter: --modes and --full-order exclude each other (the full-order sweep has no basis)",
              file=sys.stderr)
        return 2
    n_modes = BASIS_MODES if args.modes is None else args.modes
    cfg = config.load(args.config) if args.config else config.load_default()
    _warn(cfg)
    t0 = time.perf_counter()
    model = build_aeroelastic(cfg, progress=_progress("assembly"))
    q0 = cfg.flight.dynamic_pressure
    q_range = (args.q_min if args.q_min else 1e-3 * q0, args.q_max if args.q_max else 1e2 * q0)
    if not (0 < q_range[0] < q_range[1]):
        print(f"smartwing flutter: --q-min/--q-max = {q_range} Pa: need 0 < q_min < q_max", file=sys.stderr)
        return 2
    if not (2 <= n_modes <= model.n_free - 2):
        print(f"smartwing flutter: --modes = {n_modes}; an integer in [2, {model.n_free - 2}] is required "
              f"(in-vacuo modes of this {model.n_free}-DOF model)", file=sys.stderr)
        return 2
    result = flutter_analysis(model, q_range, args.points, progress=_progress("sweep"),
                              basis="full" if args.full_order else "modal", n_modes=n_modes,
                              log=lambda msg: print(msg, file=sys.stderr, flush=True))
    print(f"case          : {cfg.name} ({cfg.source}), {model.n_free} free DOF, "
          f"{time.perf_counter() - t0:.1f} s")
    print(summary(model, result))
    out = Path(args.out)
    paths = plot_flutter(result, out, cfg.name)
    print("plots         : " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_design(args) -> int:
    from pathlib import Path

    from . import config
    from .aero.aeroelastic import build_aeroelastic
    from .control.design import (SPILLOVER_DENSE_LIMIT, design_controller, frequency_responses, frf_grid,
                                 plot_frequency_responses, spillover)
    from .control.report import design_report, failed_checks, report_summary, write_report
    cfg = config.load(args.config) if args.config else config.load_default()
    _warn(cfg)
    t0 = time.perf_counter()
    model = build_aeroelastic(cfg, progress=_progress("assembly"))
    if args.spillover:
        print("spillover: the sensor loop on truth plants of 30, 60, 120 and every mode below 5 kHz ...",
              file=sys.stderr, flush=True)
    des = design_controller(cfg, model, ladder=args.spillover)
    spill = None
    if args.spillover and 1 + 2 * model.n_free <= SPILLOVER_DENSE_LIMIT:
        print(f"spillover: dense eigenvalues of the {1 + 2 * model.n_free}-state full-order closed loop ...",
              file=sys.stderr, flush=True)
        spill = spillover(model, des)
    rep = design_report(cfg, model, des, spill)
    out = Path(args.out)
    paths = list(write_report(rep, out))
    if not args.no_plots:
        freq, f_top = frf_grid(des, 60)
        H, Hr = frequency_responses(model, des, freq)
        paths.append(out / "frequency_response.png")
        plot_frequency_responses(freq, f_top, H, Hr, paths[-1], f"{cfg.name}: dV({des.reduced.electrode_names[0]}) -> tip acceleration")
    print(report_summary(rep))
    print(f"  written       {', '.join(str(p) for p in paths)}  ({time.perf_counter() - t0:.1f} s)")
    return 1 if failed_checks(rep) else 0


def _cmd_build(args) -> int:
    from dataclasses import replace
    from pathlib import Path

    from . import config
    from .fmi.build import build, summary_text
    cfg = config.load(args.config) if args.config else config.load_default()
    if args.fmi is not None and args.fmi != cfg.fmu.fmi_version:
        cfg = replace(cfg, fmu=replace(cfg.fmu, fmi_version=args.fmi))
    _warn(cfg)
    mapper = None
    if args.envelope_map:
        args.workers = 2 if args.workers is None else args.workers
        if args.workers < 0 or args.workers > 512:
            print(f"smartwing build: --workers {args.workers}; allowed 0 (in this process) to 512", file=sys.stderr)
            return 2
        if args.workers == 0 and not args.scheduler:
            from .control.envelope import serial_map as mapper
        else:
            from .study.cluster import dask_mapper
            mapper = dask_mapper(args.workers, args.scheduler)
    elif args.scheduler or args.workers is not None:
        print("smartwing build: --workers and --scheduler run the envelope map; add --envelope-map", file=sys.stderr)
        return 2
    s = build(cfg, args.out, progress=lambda msg: print(msg, file=sys.stderr, flush=True), backend=args.backend,
              cross=args.cross, allow_failed_checks=args.allow_failed_checks, envelope_mapper=mapper)
    print(summary_text(s))
    files = ", ".join(f for f in s["fmus"].values() if f)
    em = s.get("envelope_map")
    if em:
        where = (f"the cluster at {args.scheduler}" if args.scheduler else "this process" if args.workers == 0
                 else f"{args.workers} Dask worker(s)")
        low = ", ".join(f"M{m}: {'none' if z is None else f'{z / 1e3:g} km'}"
                        for m, z in em["lowest_holding_altitude_m"].items())
        print(f"  envelope map {em['holding_points']} of {em['points']} frozen points hold "
              f"({s['timings_s']['frozen-point designs over the envelope map']:.1f} s on {where}); lowest altitude "
              f"from which every point above holds: {low}")
    plots = ", ".join(f for f in ("stability_map.png", "margins.png", "noise_tradeoff.png", "envelope_map.png")
                      if (Path(args.out) / f).exists())
    print(f"  written      {args.out}/: {files}, build_summary.json, design_report.json, design_summary.txt, "
          f"{plots}, interface.md")
    if s["fmus"]["ssp"] is None:
        print("  no SSP       SSP 1.0 has no array connectors and no FMI 3.0 components: the pair's connections "
              f"are in {args.out}/interface.md")
    return 0


SETTLING_S = 2.0
"""The roll command counts as met when |P/P_d - 1| <= 1 % after this time (the paper's
manoeuvre settles within it)."""


def _cmd_cosim(args) -> int:
    import json
    from pathlib import Path

    import numpy as np

    from .fmi.cosim import CoSimulationDiverged, default_runs, plot_runs
    from .fmi.trajectory import load_trajectory
    fmu_dir = Path(args.fmu_dir)
    summary = fmu_dir / "build_summary.json"
    defaults = json.loads(summary.read_text()) if summary.is_file() else {}
    path = load_trajectory(args.trajectory) if args.trajectory else None
    stop = args.stop_time if args.stop_time is not None else \
        path.duration if path is not None else defaults.get("stop_time_s", 4.0)
    step = args.step if args.step is not None else defaults.get("step_size_s", 1e-3)
    master = args.master or defaults.get("master", "gauss-seidel")
    for name, v, lo, hi in (("--step", step, 1e-6, 0.1), ("--stop-time", stop, step, 3600.0)):
        if not (np.isfinite(v) and lo <= v <= hi):
            print(f"smartwing cosim: {name} = {v} s; allowed [{lo:g}, {hi:g}] s", file=sys.stderr)
            return 2
    sampled = defaults.get("sampled_loop", {})
    lo_hi = sampled.get("accepted_step_range_s")
    if lo_hi and not (lo_hi[0] * (1 - 1e-9) <= step <= lo_hi[1] * (1 + 1e-9)):
        print(f"smartwing cosim: --step {step:g} s: outside [{lo_hi[0]:g}, {lo_hi[1]:g}] s, the steps this build's "
              f"controller serves ({defaults.get('law')} law; [fmu] step_range)", file=sys.stderr)
        return 2
    if path is not None:
        return _cosim_trajectory(args, path, fmu_dir, defaults, stop, step, master)
    try:
        runs = default_runs(fmu_dir, stop, step, defaults.get("roll_rate_design_rad_per_s"), master,
                            noise_seed=args.noise_seed)
    except CoSimulationDiverged as exc:
        print(f"smartwing cosim: {exc}; this build's controller serves [{lo_hi[0]:g}, {lo_hi[1]:g}] s under every "
              "ordering; a diverging run there is a wiring, plant or controller fault (the controller's health "
              "output and log say which it suspects)" if lo_hi else f"smartwing cosim: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    r, m = runs["roll"], runs["modes"]
    P = r["roll_rate"]
    Pd = defaults.get("roll_rate_design_rad_per_s", float(P[-1]))
    volts = [n for n in r.names if n.startswith("V[")]
    peak = np.nanmax(np.abs(r.values[:, [r.names.index(v) for v in volts]]))
    noise = "ideal sensors" if args.noise_seed is None else f"sensor noise seed {args.noise_seed}"
    print(f"co-simulation of {fmu_dir}: {r.steps} + {m.steps} macro steps of {step * 1e3:g} ms, {master} master, "
          f"{noise}")
    line = f"  roll         P({r.time[-1]:g} s) = {P[-1]:.5f} rad/s (command {Pd:g}); "
    if r.time[-1] > SETTLING_S:
        dev = float(np.max(np.abs(P[r.time >= SETTLING_S] / Pd - 1)))
        line += (f"max |P/P_d - 1| for t >= {SETTLING_S:g} s: {100 * dev:.3f} %: command "
                 f"{'met' if dev <= 0.01 else 'NOT met'} (1 % after {SETTLING_S:g} s)")
        if args.noise_seed is not None:
            rms = float(np.sqrt(np.mean((P[r.time >= SETTLING_S] - Pd) ** 2)))
            line += f"; RMS error {rms:.4f} rad/s"
    else:
        line += f"command not assessed (the run is shorter than the {SETTLING_S:g} s settling time)"
    print(line)
    print(f"  voltages     peak {peak:.1f} V; clipped in {r.saturated_steps} of {r.steps} steps "
          f"(limit {defaults.get('voltage_limit_V', float('nan')):.0f} V)")
    if m.time[-1] > 1.0:
        win = m.time >= 1.0
        env = [float(np.max(np.abs(m[f"chi[{i}]"][win]))) / abs(m[f"chi[{i}]"][0]) for i in (1, 2)]
        print(f"  mode decay   chi_1, chi_2 from {m['chi[1]'][0]:g}: envelope after 1 s {100 * env[0]:.2f} %, "
              f"{100 * env[1]:.2f} % of the initial")
    else:
        print(f"  mode decay   run of {m.time[-1]:g} s: no envelope after 1 s")
    if r.health >= 0:
        words = {0: "ok", 1: "suspect", 2: "failed"}
        print(f"  health       roll run {r.health} ({words.get(r.health, '?')}), mode run {m.health} "
              f"({words.get(m.health, '?')})" + "".join(f"\n    {w}" for w in (r.controller_log + m.controller_log)[:3]))
    print(f"  speed        {r.steps / r.wall_s:,.0f} macro steps/s (roll run, {r.wall_s:.2f} s)")
    paths = [r.write_csv(out / "cosim_roll.csv"), m.write_csv(out / "cosim_modes.csv")]
    if args.plot:
        paths += plot_runs(runs, out, defaults.get("case", ""))
    print("  written      " + ", ".join(str(p) for p in paths))
    return 0


def _cosim_trajectory(args, path, fmu_dir, defaults: dict, stop: float, step: float, master: str) -> int:
    """`smartwing cosim --trajectory FILE`: the roll manoeuvre from rest with chi_1 = chi_2 =
    MODE_AMPLITUDE at t = 0, the plant's mach and altitude driven by `path` (a FlightPath),
    for `stop` s; the issue's criteria (builder.fmi.trajectory.trajectory_figures: roll
    within ROLL_TOLERANCE after 2 s, every disturbed mode below MODE_LIMIT of its initial
    amplitude after 1 s), CSV and plot."""
    from pathlib import Path

    from .fmi.cosim import MODE_AMPLITUDE, CoSimulationError, cosimulate
    from .fmi.trajectory import MODE_LIMIT, ROLL_TOLERANCE, plot_trajectory_run, trajectory_figures
    Pd = defaults.get("roll_rate_design_rad_per_s", 1.5)
    ref = (defaults.get("envelope") or {}).get("reference")
    diverged = None
    try:
        run = cosimulate(fmu_dir, stop, step, master=master, trajectory=path, noise_seed=args.noise_seed,
                         plant_parameters={"chi_0[1]": MODE_AMPLITUDE, "chi_0[2]": MODE_AMPLITUDE})
    except CoSimulationError as exc:
        if exc.result is None:               # not a failure of the run (a wrong file, ...)
            raise
        run, diverged = exc.result, str(exc)
        if run.controller_log:
            diverged += f" ({run.controller_log[-1].strip()})"
    fig = trajectory_figures(run, Pd)
    print(f"trajectory {path.source}: {path.time.size} knots over {path.duration:g} s, Mach "
          f"{path.mach.min():g}-{path.mach.max():g}, altitude {path.altitude.min() / 1e3:g}-"
          f"{path.altitude.max() / 1e3:g} km; {master} master, {step * 1e3:g} ms steps; the controller of "
          f"{fmu_dir}" + (f" (one design, at Mach {ref['mach']:g}, {ref['altitude_m'] / 1e3:g} km)" if ref else ""))
    if diverged:
        k = run.time.size - 1
        where = f" at Mach {run['mach'][k]:.4g}, {run['altitude'][k] / 1e3:.4g} km" if k >= 0 else ""
        print(f"  STOPPED      {diverged}{where}")
    dev = fig["roll_deviation_after_settling"]
    print("  roll         " + ("not assessed (the run ended before 2 s)" if dev is None else
                             f"max |P/P_d - 1| after 2 s: {100 * dev:.3f} %: "
                             f"{'met' if dev <= ROLL_TOLERANCE else 'NOT met'} ({100 * ROLL_TOLERANCE:g} %)"))
    for name, r in fig["mode_ratio"].items():
        print(f"  mode         {name}: largest |{name}| after 1 s {100 * r:.2f} % of the initial: "
              f"{'met' if r <= MODE_LIMIT else 'NOT met'} ({100 * MODE_LIMIT:g} %)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [run.write_csv(out / "cosim_trajectory.csv")]
    if args.plot:
        fl = (defaults.get("envelope") or {}).get("flutter_altitude_m")
        paths.append(plot_trajectory_run(run, out / "cosim_trajectory.png", Pd,
                                         f"{defaults.get('case', '')}: {path.source}, {master}, h = {step * 1e3:g} ms",
                                         diverged, path, (fl["mach"], fl["altitude_m"]) if fl else None))
    print("  written      " + ", ".join(str(p) for p in paths))
    return 0 if diverged is None and fig["met"] else 1


def _cmd_study(args) -> int:
    from .study import load_study, progress_bar, run_study
    if args.workers < 0 or args.workers > 512:
        print(f"smartwing study: --workers {args.workers}; allowed 0 (in this process) to 512", file=sys.stderr)
        return 2
    study = load_study(args.file)
    out = args.out or f"study_{study.name}"
    where = (f"the cluster at {args.scheduler}" if args.scheduler else
             "this process" if args.workers == 0 else f"a LocalCluster of {args.workers} worker process(es)")
    print(f"study '{study.name}' ({study.mode}, {study.design}): {len(study.cases)} cases of "
          f"{', '.join(study.fields)} on {where}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rows = run_study(study, out, workers=args.workers, scheduler=args.scheduler, progress=progress_bar(),
                     serial=args.workers == 0 and not args.scheduler, memory_limit=args.memory_limit)
    failed = [r for r in rows if r.get("error")]
    print(f"study '{study.name}': {len(rows)} cases, {len(failed)} failed, in {time.perf_counter() - t0:.1f} s")
    for r in failed[:5]:
        print(f"  case {r['index']}: {r['error']}")
    print(f"  written      {out}/results.parquet, {out}/results.csv, {out}/rows.jsonl and the plots")
    return 1 if failed else 0


def _cmd_modes(args) -> int:
    from . import config
    from .control.modes import export_modes
    cfg = config.load(args.config) if args.config else config.load_default()
    _warn(cfg)
    paths = export_modes(cfg, args.out, progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"mode shapes of '{cfg.name}': " + ", ".join(str(p) for p in paths))
    return 0


def main(argv=None) -> int:
    from . import __version__
    from .config import ORDERINGS
    parser = argparse.ArgumentParser(prog="smartwing", description="Smart piezo-actuated wing to FMUs.")
    parser.add_argument("--version", action="version", version=f"smartwing-fmu {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("validate", help="run validation cases against published references")
    p.add_argument("case", nargs="?", help="case name (omit to run all)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--fast", action="store_true", help="coarser meshes, fewer convergence steps (CI)")
    p.add_argument("-v", "--verbose", action="store_true", help="print convergence tables to stderr")
    p.add_argument("--report", default="validation/report",
                   help="folder of the report when every case runs (default: validation/report)")
    p.add_argument("--no-report", action="store_true", help="run every case but write no report")
    p.set_defaults(func=_cmd_validate)
    p = sub.add_parser("info", help="check a case file and summarise its structural model")
    p.add_argument("config", nargs="?", help="case TOML file (default: the shipped paper wing)")
    p.set_defaults(func=_cmd_info)
    p = sub.add_parser("flutter", help="flutter and divergence boundaries, trim and the aeroelastic summary")
    p.add_argument("config", nargs="?", help="case TOML file (default: the shipped paper wing)")
    p.add_argument("--out", default="flutter_plots", help="folder for the PNG plots (default: ./flutter_plots)")
    p.add_argument("--points", type=int, default=60, help="sweep points (default 60)")
    p.add_argument("--q-min", type=float, help="lowest dynamic pressure of the sweep [Pa] (default 1e-3 q)")
    p.add_argument("--q-max", type=float, help="highest dynamic pressure of the sweep [Pa] (default 1e2 q)")
    p.add_argument("--modes", type=int, default=None,
                   help="in-vacuo modes of the modal basis (default 60, flutter.BASIS_MODES; checked against the full-order pencil)")
    p.add_argument("--full-order", action="store_true",
                   help="sweep the full-order pencil instead of the modal basis (slow; the check of the modal basis)")
    p.set_defaults(func=_cmd_flutter)
    p = sub.add_parser("design", help="modal reduction and RSS-LQR design: report and frequency-response plot")
    p.add_argument("config", nargs="?", help="case TOML file (default: the shipped paper wing)")
    p.add_argument("--out", default="design", help="folder for the report and plot (default: ./design)")
    p.add_argument("--spillover", action="store_true",
                   help="also close the sensor loop on truth plants of 30, 60, 120 and every mode below 5 kHz "
                        "(one reduction, ~1 min on the default wing), and the paper's law on the full-order "
                        "model where a dense solve fits (the 8 x 24 mesh, ~1.5 min)")
    p.add_argument("--no-plots", action="store_true", help="skip the frequency-response plot")
    p.set_defaults(func=_cmd_design)
    p = sub.add_parser("build", help="build the plant and controller FMUs, the SSP and the build summary")
    p.add_argument("config", nargs="?", help="case TOML file (default: the shipped paper wing)")
    p.add_argument("--out", default="fmus", help="output folder (default: ./fmus)")
    p.add_argument("--backend", choices=("auto", "native", "python"), default="auto",
                   help="native: C runtime, no Python needed in the host (needs a C compiler); python: pythonfmu "
                        "slaves; auto (default): native when a C compiler is found, else python with a warning")
    p.add_argument("--cross", action="store_true",
                   help="also build the Windows and macOS binaries with zig (pip install 'smartwing-fmu[cross]')")
    p.add_argument("--fmi", type=int, choices=(2, 3),
                   help="FMI version of the FMUs (default: [fmu] fmi_version of the case, 2): 3 writes FMI 3.0 "
                        "FMUs with array variables and no SSP")
    p.add_argument("--allow-failed-checks", action="store_true",
                   help="write the FMUs even when a design check fails (peak voltage over the limit, ...)")
    p.add_argument("--envelope-map", action="store_true",
                   help="also design and check a frozen-point controller at every point of the [envelope] grid "
                        "(one task each): envelope_map.png/.json")
    p.add_argument("--workers", type=int, default=None,
                   help="with --envelope-map: Dask LocalCluster workers (default 2; 0: in this process)")
    p.add_argument("--scheduler", help="with --envelope-map: address of a running Dask scheduler (tcp://host:8786)")
    p.set_defaults(func=_cmd_build)
    p = sub.add_parser("cosim", help="co-simulate the FMUs (roll manoeuvre, mode decay): CSV and plots")
    p.add_argument("fmu_dir", nargs="?", default="fmus", help="folder with the FMUs (default: ./fmus)")
    p.add_argument("--plot", action="store_true", help="write PNGs of the paper's Figs 13-17")
    p.add_argument("--out", default="cosim_results", help="folder for CSV and PNG (default: ./cosim_results)")
    p.add_argument("--stop-time", type=float, help="run length [s] (default: the build's, 4 s)")
    p.add_argument("--step", type=float, help="communication step [s] (default: the build's, 1 ms)")
    p.add_argument("--master", choices=ORDERINGS,
                   help="ordering of the master: gauss-seidel (controller first, the default), "
                        "gauss-seidel-plant-first, jacobi (libcosim, fmpy's SSP runner) or omsimulator (step both, "
                        "then connection by connection); the controller finds the timing class by itself")
    p.add_argument("--noise-seed", type=int, metavar="N",
                   help="drive the plant's sensor-noise inputs with the configured densities, seeded with N "
                        "(default: ideal sensors)")
    p.add_argument("--trajectory", metavar="FILE",
                   help="fly a flight path (CSV time_s,mach,altitude_m; linear between rows) with the plant's mach "
                        "and altitude inputs: the roll manoeuvre from rest with modes 1 and 2 disturbed, for the "
                        "path's duration (or --stop-time); cosim_trajectory.csv (and .png with --plot)")
    p.set_defaults(func=_cmd_cosim)
    p = sub.add_parser("study", help="a parameter or robustness study on Dask (LocalCluster or a scheduler)")
    p.add_argument("file", help="study file (TOML; docs/studies.md, builder/data/studies/)")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes of the LocalCluster (default 2; 0: run the cases in this process)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) to use instead")
    p.add_argument("--memory-limit", default="auto",
                   help="memory of each LocalCluster worker, e.g. 4GiB (default: the machine's memory / workers)")
    p.add_argument("--out", help="output folder (default: ./study_NAME); a rerun computes only the missing rows")
    p.set_defaults(func=_cmd_study)
    p = sub.add_parser("modes", help="export the mesh, mode shapes and trim twist (VTK/XDMF for ParaView, PNG)")
    p.add_argument("config", nargs="?", help="case TOML file (default: the shipped paper wing)")
    p.add_argument("--out", default="modes", help="output folder (default: ./modes)")
    p.set_defaults(func=_cmd_modes)
    args = parser.parse_args(argv)
    import warnings

    from .fe.mesh import MemoryWarning
    previous = warnings.showwarning

    def show(message, category, *rest):
        if issubclass(category, MemoryWarning):
            print(f"warning: {message}", file=sys.stderr)
        else:
            previous(message, category, *rest)
    warnings.showwarning = show
    try:
        return args.func(args)
    except SmartwingError as exc:
        print(f"smartwing {args.command}: {exc}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":
    sys.exit(main())
