"""Faults caught (issue 33 item 3): the controller FMU's health against injected faults.

Each fault is injected by the master (builder.fmi.faults, a test aid: the FMUs are not
changed) at FAULT_AT_S into the roll manoeuvre from rest, 1 ms, with the configured
sensor noise (NOISE_SEED), to STOP_S; Gauss-Seidel (the default) and Jacobi.  Measured
per fault: the time from the fault to the first doStep that reports health 1 and health
2, to the first doStep the controller refuses (fmi2Error), and to the wing's departure
(the roll rate beyond DIVERGENCE_FACTOR x the command or a tip deflection beyond 1 m,
where cosimulate would stop: the bounds are lifted here, so that the controller's own
checks are measured past them); the cause the controller's log names (its first warning
or error from the fault's doStep on); what it does after, in a conformant host (which
stops at fmi2Error) and in one that carries on past it.  TARGET_S: a fault is caught
when health >= 1 or a refused doStep comes within it.  A row is tolerated when the run
reaches STOP_S with no doStep refused and the roll rate stays within TOLERANCE of the
command over the last TAIL_S; a flight condition (or no fault) that is tolerated needs
no alarm (held by the design).

At FAULT_AT_S the roll is steady and the modes have decayed: a frozen or dead sensor then
reads what the live one would, and nothing in the signals can tell them apart.  The
'kicked' rows disturb the wing KICK_AFTER_S after the fault, as flight does (KICK: a
voltage pulse on an electrode that the master adds to the controller's voltage, so the
plant holds it and reports it in V_held; builder.fmi.faults.Kick), with a row of the kick
alone (no fault) to show that the kick raises nothing by itself.

    PYTHONPATH=. .venv/bin/python -m validation.fault_injection [--fmus fmus] [--out docs]

writes OUT/faults.md (the table) and OUT/faults.json (every figure and the controller's
messages); about 1 min.  Times are step counts x h, the noise is seeded: a second run on
the same FMUs writes the same files.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FAULT_AT_S = 3.0
STOP_S = 4.5
STEP_S = 1e-3
NOISE_SEED = 33
TARGET_S = 0.5
MASTERS = ("gauss-seidel", "jacobi")
SPREAD_SEEDS = (NOISE_SEED, 1, 2, 3, 4, 5)
"""The Gauss-Seidel rows with these noise seeds: how much the times depend on the noise."""
MID_WINDOW_S = 3.05
"""A fault half-way through the controller's 0.1 s innovation window (FAULT_AT_S is on its edge)."""
TAIL_S = 0.5
"""The roll rate after a fault is reported over the run's last TAIL_S."""
TOLERANCE = 0.02
"""Tolerated: the roll rate within this fraction of the command over the last TAIL_S."""
KICK_AFTER_S = 0.1
KICK = {"target": "V[1]", "value": 300.0, "duration_s": 0.01}
"""The kick of the 'kicked' rows, KICK_AFTER_S after the fault: +300 V on electrode 1 for
10 ms (the trim is 45 V, the field limit 15 kV), a roll excursion of about 3 % and tip
deflections of 0.5 mm on the sound wing; 100 V moves the filter's prediction of the
frozen accelerometer by about its noise std at a sample, the least its frozen-sensor
check can see."""
KICKED = ("none", "acc_frozen", "acc_dead", "altitude_minus_1km")
"""The faults that are run kicked too ('none': the kick alone)."""


@dataclass(frozen=True)
class Case:
    """One fault run: key (unique, for the tests and the JSON), what (the table's words),
    fault (builder.fmi.faults.Fault), master, seed: of the sensor noise (None: ideal sensors),
    kick: a builder.fmi.faults.Kick after the fault (None: the wing left in its steady roll)."""

    key: str
    what: str
    fault: object
    master: str = "gauss-seidel"
    seed: int | None = NOISE_SEED
    kick: object = None


def sensor_ports(fmu_dir: Path) -> tuple[str, str]:
    """(the gyro's port, the first accelerometer's port) from build_summary.json."""
    sensors = json.loads((Path(fmu_dir) / "build_summary.json").read_text()).get("sensors") or []
    gyro = [s["port"] for s in sensors if s["kind"] == "gyro"]
    acc = [s["port"] for s in sensors if s["kind"] == "accelerometer"]
    if not gyro or not acc:
        raise SystemExit(f"--fmus: {fmu_dir} has no gyro and accelerometer in build_summary.json 'sensors' "
                         "(a build with [sensors] is required)")
    return gyro[0], acc[0]


def faults(fmu_dir: Path, t: float = FAULT_AT_S) -> list[tuple]:
    """(key, what, Fault) of every fault of issue 33 item 3, at t [s]."""
    from builder.fmi.faults import Fault
    gyro, acc = sensor_ports(fmu_dir)
    faults = [("acc_frozen", f"{acc} frozen", Fault("freeze", t, acc)),
              ("acc_dead", f"{acc} dead (0)", Fault("constant", t, acc, 0.0)),
              ("gyro_bias", f"{gyro} bias +0.1 rad/s", Fault("bias", t, gyro, 0.1)),
              ("gyro_sign", f"{gyro} sign flipped", Fault("gain", t, gyro, -1.0)),
              ("acc_sign", f"{acc} sign flipped", Fault("gain", t, acc, -1.0)),
              ("electrode_1", "electrode 1 disconnected (V[1] = 0 V to the plant)", Fault("constant", t, "V[1]", 0.0)),
              ("altitude_1km", "plant altitude +1 km", Fault("plant_step", t, "altitude", 1000.0)),
              ("altitude_minus_1km", "plant altitude -1 km", Fault("plant_step", t, "altitude", -1000.0)),
              ("altitude_minus_2km", "plant altitude -2 km", Fault("plant_step", t, "altitude", -2000.0)),
              ("mach", "plant Mach -0.1", Fault("plant_step", t, "mach", -0.1)),
              ("mach_edge", "plant Mach -0.4 (to the envelope's edge)", Fault("plant_step", t, "mach", -0.4)),
              ("repeat_step", "host repeats a doStep (same time twice)", Fault("repeat_step", t)),
              ("double_step", "host steps 2 h once", Fault("double_step", t)),
              ("missed_step", "host skips one doStep", Fault("missed_step", t))]
    return faults


FLIGHT_KEYS = ("altitude", "mach", "none")
"""Faults whose key starts so are a flight condition (or none): tolerated, they need no alarm."""


def kick(t: float = FAULT_AT_S):
    """The Kick KICK_AFTER_S after a fault at t."""
    from builder.fmi.faults import Kick
    return Kick(round(t + KICK_AFTER_S, 9), **KICK)


def kicked_faults(fmu_dir: Path, t: float = FAULT_AT_S) -> list[tuple]:
    """(key, what, Fault, Kick) of the KICKED faults at t, each with the kick after it."""
    from builder.fmi.faults import Fault
    gyro, _ = sensor_ports(fmu_dir)
    rows = {key: (what, fault) for key, what, fault in faults(fmu_dir, t)}
    rows["none"] = ("no fault (the kick alone)", Fault("gain", t, gyro, 1.0))
    words = f"kicked {KICK_AFTER_S:g} s after ({KICK['value']:g} V on {KICK['target']} for {KICK['duration_s'] * 1e3:g} ms)"
    return [(f"{key}_kicked", f"{rows[key][0]}, {words}", rows[key][1], kick(t)) for key in KICKED]


def cases(fmu_dir: Path) -> list[Case]:
    """Every fault in both orderings, the wing left in its steady roll; the KICKED faults in
    both orderings, kicked after the fault; then, Gauss-Seidel: the sensor faults with ideal
    sensors (what a steady roll leaves the sensors to tell) and the faults the innovation
    window judges, half-way through a window."""
    rows = faults(fmu_dir)
    out = [Case(f"{key}/{m}", what, fault, m) for m in MASTERS for key, what, fault in rows]
    out += [Case(f"{key}/{m}", what, fault, m, kick=k) for m in MASTERS
            for key, what, fault, k in kicked_faults(fmu_dir)]
    out += [Case(f"{key}_ideal_sensors/gauss-seidel", f"{what}, ideal sensors", fault, seed=None)
            for key, what, fault in rows[:2]]
    out += [Case(f"{key}_mid_window/gauss-seidel", f"{what}, at {MID_WINDOW_S:g} s", fault)
            for key, what, fault in faults(fmu_dir, MID_WINDOW_S) if key in ("gyro_bias", "gyro_sign", "mach")]
    return out


def run(fmu_dir: Path, case: Case, carry_on: bool = False) -> dict:
    """One co-simulation with the case's fault: the injector, the result (up to the stop),
    the stop's message ('' if the run reached STOP_S)."""
    from builder.fmi.cosim import CoSimulationError, cosimulate
    from builder.fmi.faults import Injector
    injector = Injector(case.fault, carry_on=carry_on, kick=case.kick)
    try:
        result = cosimulate(fmu_dir, STOP_S, STEP_S, master=case.master, noise_seed=case.seed,
                            record=("roll_rate", "tip_w_le", "tip_w_te"), injector=injector, watch_divergence=False)
        stop = ""
    except CoSimulationError as exc:
        result, stop = exc.result, str(exc)
    return {"injector": injector, "result": result, "stop": stop}


def _after(k, k_fault: int) -> float | None:
    return None if k is None else round((k - k_fault) * STEP_S, 6)


def _departure(result, k_fault: int, command: float) -> int | None:
    """The first step from the fault on where cosimulate's bounds would have stopped the run
    (command: the roll-rate command [rad/s])."""
    from builder.fmi.cosim import DIVERGENCE_FACTOR, DIVERGENCE_TIP_M
    from builder.fmi.faults import first_step
    P = result["roll_rate"]
    tip = np.maximum(np.abs(result["tip_w_le"]), np.abs(result["tip_w_te"]))
    gone = ~(np.abs(P) <= DIVERGENCE_FACTOR * abs(command)) | ~(tip <= DIVERGENCE_TIP_M)
    return first_step(gone, k_fault, lambda g: g)


def measure(fmu_dir: Path, case: Case, carry_on: bool = False) -> dict:
    """The figures of one case (module docstring); times in s after the fault."""
    from builder.fmi.faults import first_step
    r = run(fmu_dir, case, carry_on)
    inj, res = r["injector"], r["result"]
    k_f, health = inj.k_fault, inj.health
    log = list(res.controller_log) if res is not None else []
    after_fault = log[inj.log_start:] if inj.log_start is not None else []
    refused = [k for k in inj.refused if k >= k_f]
    seen = health[health >= 0]
    row = {"pre_fault_health": int(health[:k_f].max()),
           "health_1_s": _after(first_step(health, k_f, lambda h: h >= 1), k_f),
           "health_2_s": _after(first_step(health, k_f, lambda h: h >= 2), k_f),
           "refused_s": _after(refused[0] if refused else None, k_f),
           "refused_steps": len(refused),
           "departs_s": _after(_departure(res, k_f, _command(fmu_dir)), k_f) if res is not None and
           len(res.time) > k_f else None,
           "end_s": round(float(res.time[-1]), 6) if res is not None and len(res.time) else 0.0,
           "end_health": int(seen[-1]) if seen.size else -1,
           "innovation_ratio_peak": _peak(inj.innovation[k_f:]),
           "messages": after_fault[:6], "stop": r["stop"]}
    row["roll_rate_tail"] = _tail(res, _command(fmu_dir)) if not r["stop"] or carry_on else None
    tail = row["roll_rate_tail"]
    row["tolerated"] = bool(tail is not None and not refused and tail["max_error"] <= TOLERANCE)
    row["alarm_needed"] = not (row["tolerated"] and case.key.startswith(FLIGHT_KEYS))
    flagged = [x for x in (row["health_1_s"], row["refused_s"]) if x is not None]
    row["flagged_s"] = min(flagged) if flagged else None
    row["meets_target"] = row["flagged_s"] is not None and row["flagged_s"] <= TARGET_S
    return row


def _command(fmu_dir: Path) -> float:
    """The roll-rate command of the runs: the design rate of the build [rad/s]."""
    return float(json.loads((Path(fmu_dir) / "build_summary.json").read_text())["roll_rate_design_rad_per_s"])


def _peak(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(f"{finite.max():.3g}") if finite.size else None


def _tail(res, command: float) -> dict | None:
    """Mean and std of the roll rate over the run's last TAIL_S and its largest error
    |P - P_cmd| / |P_cmd| there (None: the run ended early)."""
    if res is None or len(res.time) == 0 or res.time[-1] < STOP_S - 1e-9:
        return None
    P = res["roll_rate"][res.time >= STOP_S - TAIL_S - 1e-9]
    return {"mean": float(f"{P.mean():.4g}"), "std": float(f"{P.std():.3g}"),
            "max_error": float(f"{np.abs(P - command).max() / abs(command):.3g}")}


def study(fmu_dir: Path) -> list[dict]:
    """Every case measured; those whose controller refused a doStep again with a host that
    carries on past fmi2Error."""
    rows = []
    for case in cases(fmu_dir):
        row = {"key": case.key, "fault": case.what, "master": case.master, "noise_seed": case.seed,
               "fault_at_s": case.fault.at_s,
               "kick": None if case.kick is None else {"at_s": case.kick.at_s, "target": case.kick.target,
                                                       "value": case.kick.value, "duration_s": case.kick.duration_s},
               **measure(fmu_dir, case)}
        if row["refused_s"] is not None:
            row["carry_on"] = measure(fmu_dir, case, carry_on=True)
        rows.append(row)
    return rows


def spread(fmu_dir: Path) -> list[dict]:
    """Each fault (and each kicked one), Gauss-Seidel, with every seed of SPREAD_SEEDS: the
    range of the time to the first flag and to the wing's departure, and how often it was
    tolerated."""
    out = []
    rows = [(key, what, fault, None) for key, what, fault in faults(fmu_dir)] + kicked_faults(fmu_dir)
    for key, what, fault, k in rows:
        runs = [measure(fmu_dir, Case(key, what, fault, seed=seed, kick=k)) for seed in SPREAD_SEEDS]
        flagged = [r["flagged_s"] for r in runs]
        out.append({"key": key, "fault": what, "seeds": list(SPREAD_SEEDS), "flagged_s": flagged,
                    "departs_s": [r["departs_s"] for r in runs], "caught": [r["meets_target"] for r in runs],
                    "before_departure": [_before_departure(r) for r in runs],
                    "tolerated": [r["tolerated"] for r in runs], "alarm_needed": [r["alarm_needed"] for r in runs]})
    return out


def _before_departure(row: dict) -> bool:
    """The controller flagged the loop no later than the step the wing departed on (or it never did)."""
    return row["flagged_s"] is not None and (row["departs_s"] is None or row["flagged_s"] <= row["departs_s"])


# -- the tables ------------------------------------------------------------------------

def short_cause(message: str) -> str:
    """The finding of a controller message, without its call and time prefix and its list
    of likely causes (the JSON has the message whole)."""
    text = message
    for _ in range(2):                              # "fmi2DoStep at t = ... s[, h = ...]: " and "t = ... s: "
        head, sep, rest = text.partition(": ")
        if sep and (head.startswith("t = ") or head.startswith("fmi")):
            text = rest
    text, sep, _ = text.partition("; likely causes")
    return text + (" (names likely causes)" if sep else "")


def _s(x) -> str:
    return "never" if x is None else f"{x:.3f} s"


def _flight(row: dict) -> str:
    tail = row["roll_rate_tail"]
    return (f"health {row['end_health']} at {STOP_S:g} s, roll rate {tail['mean']:.3g} +- {tail['std']:.2g} rad/s over "
            f"the last {TAIL_S:g} s")


def then_text(row: dict) -> str:
    """What the controller (and the loop) did after the fault, in a conformant host."""
    if row["refused_s"] is not None:
        return f"refuses the doStep (fmi2Error), health {row['end_health']}: a conformant host stops"
    if row["stop"]:
        return f"the run stops at {row['end_s']:.3f} s: {row['stop'][:80]}"
    if row["tolerated"]:
        return f"keeps flying within {TOLERANCE:.0%} of the command: " + _flight(row)
    return (f"runs on, not within {TOLERANCE:.0%} of the command (largest error "
            f"{row['roll_rate_tail']['max_error']:.1%}): " + _flight(row))


def carry_on_text(row: dict) -> str:
    """What it did in a host that carries on past fmi2Error ('-': it refused nothing)."""
    c = row.get("carry_on")
    if c is None:
        return "-"
    later = int(round((STOP_S - FAULT_AT_S) / STEP_S)) - int(round((c["refused_s"] or 0) / STEP_S))
    if c["refused_steps"] == 1:
        text = "refuses only that call, then flies on: " + _flight(c) if c["roll_rate_tail"] else "refuses only that call"
    else:
        text = f"refuses {c['refused_steps']} of the {later} doSteps from the first on, health {c['end_health']}"
    if c["departs_s"] is not None:
        text += f"; the wing departs at {c['departs_s']:.3f} s"
    if c["stop"]:
        text += f"; the run stops at {c['end_s']:.3f} s ({c['stop'][:60]})"
    return text


def verdict(row: dict) -> str:
    """Caught within TARGET_S or not, with the figure; whether the wing departed first."""
    if row["flagged_s"] is None and not row["alarm_needed"]:
        text = "none needed: held (no alarm)"
    elif row["flagged_s"] is None:
        text = "no: never flagged" + (" (silent: the wing flies on)" if row["tolerated"] else "")
    elif not row["meets_target"]:
        text = f"no: flagged after {row['flagged_s']:.3f} s"
    else:
        text = "yes"
    if row["flagged_s"] is not None and not _before_departure(row):
        text += f", but after the wing departed ({row['departs_s']:.3f} s)"
    if row["pre_fault_health"]:
        text += f" (health {row['pre_fault_health']} before the fault)"
    return text


def table(rows: list[dict]) -> list[str]:
    lines = ["| fault | master | health 1 | health 2 | refused | wing departs (before the run stops) | cause the "
             "controller names | then | "
             "a host carrying on past fmi2Error | caught within 0.5 s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        cause = short_cause(r["messages"][0]) if r["messages"] else "(nothing logged)"
        master = r["master"] + ("" if r["noise_seed"] is not None else ", ideal sensors")
        lines.append(f"| {r['fault']} | {master} | {_s(r['health_1_s'])} | {_s(r['health_2_s'])} | "
                     f"{_s(r['refused_s'])} | {_s(r['departs_s'])} | {cause.replace('|', chr(92) + '|')} | {then_text(r)} | "
                     f"{carry_on_text(r)} | {verdict(r)} |")
    return lines


def spread_table(rows: list[dict]) -> list[str]:
    seeds = ", ".join(map(str, SPREAD_SEEDS))
    lines = [f"| fault (gauss-seidel, seeds {seeds}) | first flag | wing departs (before the run stops) | caught within "
             "0.5 s | flagged no later "
             f"than the departure | flies on within {TOLERANCE:.0%} |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['fault']} | {_range(r['flagged_s'])} | {_range(r['departs_s'])} | "
                     f"{sum(r['caught'])} of {len(r['caught'])} | {sum(r['before_departure'])} of "
                     f"{len(r['before_departure'])} | {sum(r['tolerated'])} of {len(r['tolerated'])} |")
    return lines


def _range(values: list) -> str:
    """'a-b s' over the values, with how many were None ('never')."""
    hit = [v for v in values if v is not None]
    never = len(values) - len(hit)
    text = (f"{min(hit):.3f} s" if min(hit) == max(hit) else f"{min(hit):.3f}-{max(hit):.3f} s") if hit else ""
    return (text + (", " if text else "") + f"never in {never}") if never else text


def markdown(rows: list[dict], spread_rows: list[dict], fmu_dir: Path) -> str:
    summary = json.loads((Path(fmu_dir) / "build_summary.json").read_text())
    need = [r for r in rows if r["alarm_needed"]]
    caught = [r for r in need if r["meets_target"]]
    first = [r for r in caught if _before_departure(r)]
    held = [r for r in rows if not r["alarm_needed"]]
    silent = [r for r in need if r["flagged_s"] is None and r["tolerated"]]
    head = [
        "# Faults caught (issue 33 item 3)", "",
        "Generated by `validation/fault_injection.py` (do not edit by hand); reproduce with", "",
        "    PYTHONPATH=. .venv/bin/python -m validation.fault_injection --fmus fmus --out docs", "",
        f"FMUs: `{summary.get('case')}` ({summary.get('backend')}, FMI {summary.get('fmi_version')}.0), controller GUID "
        f"`{summary.get('guid', {}).get('controller')}`. Each fault is injected by the master "
        "(`builder.fmi.faults`, a test aid: the FMUs are not changed) at "
        f"t = {FAULT_AT_S:g} s into the roll manoeuvre from rest, h = {STEP_S * 1e3:g} ms, with the configured sensor "
        f"noise (seed {NOISE_SEED}) unless 'ideal sensors', run to {STOP_S:g} s. At {FAULT_AT_S:g} s the roll is steady "
        "and the modes have decayed (a steady hold); the rows 'kicked' disturb the wing "
        f"{KICK_AFTER_S:g} s after the fault, as flight does: the master adds {KICK['value']:g} V to the controller's "
        f"voltage {KICK['target']} for {KICK['duration_s'] * 1e3:g} ms (the trim is 45 V), which the plant holds and "
        "reports in V_held, a roll excursion of about 3 % on the sound wing ('no fault (the kick alone)': nothing "
        "flagged).", "",
        "Times are from the fault to the first doStep(t_k) (t_k - t_fault; 0 = the doStep that read the first faulty "
        "sample or made the faulty call) that reports health 1 / health 2, that the controller refuses (fmi2Error), "
        "and to the wing's departure: the roll rate beyond 10 x the command or a tip deflection beyond 1 m, where "
        "smartwing's master stops a run (lifted here, so that the controller's own checks are measured past it; "
        "'never': not before the run stopped, which a conformant host does at the first refused doStep). "
        "'cause': the controller's first warning or error from the fault's doStep on, its finding without the call "
        "prefix and the list of likely causes (whole in `faults.json`). 'then': what it does after, in a conformant "
        "host, which stops at fmi2Error; the next column: in a host that logs fmi2Error and carries on (not "
        "conformant; one C++ engine does). Caught: health >= 1 or a refused doStep within 0.5 s. Held: a flight "
        f"condition (or no fault) with which the run reaches {STOP_S:g} s, nothing refused, the roll rate within "
        f"{TOLERANCE:.0%} of the command over the last {TAIL_S:g} s: no alarm is needed.", "",
        "Times of the 'kicked' rows are from the fault too: the kick comes "
        f"{KICK_AFTER_S:.3f} s after it.", "",
        f"{len(caught)} of the {len(need)} rows that need an alarm caught within 0.5 s; {len(first)} of them flagged no "
        f"later than the wing departed; {len(silent)} silent (never flagged, the wing flies on within "
        f"{TOLERANCE:.0%}); {len(held)} rows held by the design (no alarm needed).", ""]
    spread_head = ["", "The Gauss-Seidel faults with other noise seeds (how much the times depend on the noise):", ""]
    return "\n".join(head + table(rows) + spread_head + spread_table(spread_rows) + notes(rows)) + "\n"


def notes(rows: list[dict]) -> list[str]:
    """How to read the tables, with the rows each note is about."""
    late = [f"{r['fault']} ({r['master']}: flagged {r['flagged_s']:.3f} s, departed {r['departs_s']:.3f} s)"
            for r in rows if r["flagged_s"] is not None and not _before_departure(r)]
    host = [r for r in rows if r["key"].split("/")[0] in ("repeat_step", "double_step", "missed_step")]
    host_health = sorted({r["end_health"] for r in host} | {r["carry_on"]["end_health"] for r in host if
                                                            r.get("carry_on")})
    def named(r):
        return r["fault"] + f" ({r['master']}" + ("" if r["noise_seed"] is not None else ", ideal sensors") + ")"
    need = [r for r in rows if r["alarm_needed"] and not r["meets_target"]]
    silent = [named(r) for r in need if r["flagged_s"] is None and r["tolerated"]]
    missed = [named(r) + (f": flagged {r['flagged_s']:.3f} s" if r["flagged_s"] is not None else ": never flagged")
              for r in need if not (r["flagged_s"] is None and r["tolerated"])]
    held = [named(r) + f": {r['roll_rate_tail']['mean']:.4g} +- {r['roll_rate_tail']['std']:.2g} rad/s"
            for r in rows if not r["alarm_needed"]]
    kicked = [r for r in rows if r["kick"] is not None and r["key"].split("/")[0] != "none_kicked"]
    return [
        "", "## Reading the tables", "",
        "* **Not caught within 0.5 s** (the wing does not fly on within the tolerance, or is flagged late): "
        + ("; ".join(missed) if missed else "none of the rows") + ".",
        "* **Silent** (never flagged while the wing flies on within the tolerance): "
        + ("; ".join(silent) if silent else "none of the rows") + ".",
        "* **Held by the design** (no alarm needed; the roll over the last 0.5 s): "
        + ("; ".join(held) if held else "none of the rows") + ".",
        "* **A frozen or dead sensor in a steady hold:** at 3 s the roll rate is steady and the modes have decayed, "
        "so every accelerometer's true signal is constant: y dP/dt = 0 in a steady roll and the elastic part has "
        "died out, so it is 0 up to the sensor's noise (gravity is excluded). A sensor frozen at its sample or dead "
        "at 0 then reads what the live sensor reads, less its noise, and the filter's prediction of it does not "
        "move: the fault changes nothing the wing does or the other sensors see, and the one trace left is the "
        "missing noise. The frozen-sensor check uses that trace where the plant's noise is there: the value repeats "
        "exactly for 10 steps and 0.05 s while at least half of the other live sensors moved by more than 1e-3 of "
        "their noise std at that step (docs/model.md, \"Health\"; a sound noise-free loop repeats every value and "
        "its last changes are round-off, so it is not flagged). The 'ideal sensors' rows are the noise-free hold: "
        "there the frozen and the live value are the same to the last bit, and no check on the signals can tell "
        "them (silent); the loop flies on within the tolerance on the other ten sensors.",
        "* **The kicked rows** make the faults observable as flight does: the kick moves the roll and the modes, the "
        "filter (which takes V_held as the voltages held) predicts the sensors' response, and a sensor that does "
        "not follow is flagged (a stuck sensor with the plant's noise on is flagged before the kick, by the "
        "frozen-sensor check above): "
        + "; ".join(f"{named(r)}: health 1 {_s(r['health_1_s'])}, health 2 {_s(r['health_2_s'])} after the fault"
                    for r in kicked)
        + f" (the kick {KICK_AFTER_S:g} s after the fault; at -1 km the kick starts the unstable loop's growth from a "
        "larger amplitude). The same kick on the sound wing raises nothing.",
        "* **Caught, but after the wing departed** (the loop diverges faster than the check that sees it): "
        + ("; ".join(late) if late else "none") + ". The seed table says how often.",
        "* **The host's faults** are refused at the call with fmi2Error naming the argument and the value the "
        "controller expected, and the refusal raises health (the one change a refused doStep makes), so that a host "
        "that logs fmi2Error and carries on sees it: health 1 for a repeated step (a time the controller has served: "
        "its voltages are out, and the next step in time is served again), health 2 for a step of another size or "
        "a skipped one (the controller's clock is then behind the host's, every later doStep is refused and the "
        "wing departs on the held voltages: the loop is open); health at the end of these rows (and in a host that "
        f"carries on): {', '.join(map(str, host_health))}.",
        "* **The innovation window:** the controller judges its innovations over 0.1 s windows from t = 0, at each "
        "window's end. A fault at 3 s is on a window's edge; the rows 'at 3.05 s' put it half-way through one, judged "
        "with half a window of faulty samples.",
        "* **Not injected:** an electrode that fails after the plant's voltage sense (the plant FMU reports in "
        "V_held the voltage it held, so a disconnected electrode shows 0 there); drift and scale-factor errors "
        "(docs/model.md, \"Limits of validity\": the sensor model has none).",
        "* **Determinism:** times are step counts x h and the noise is seeded; the physical-range check compares the "
        "estimate with its bound at each step, and its message gives the margin at the step it fired.",
        "", "## Fault tolerance", "",
        "The controller isolates a single failed sensor (Baarda's w-test on its innovations, per step for abrupt "
        "faults with a persistence of 3 steps and per 0.1 s window for the faults its filter absorbs; the "
        "frozen-sensor check names its sensor), drops it from its estimator, re-designs the filter without it in the "
        "FMU, reports health 1 naming it (output dropped_sensors: which) and flies on; a second fault, or one no "
        "single sensor explains, is health 2 (docs/model.md, \"Fault tolerance: isolating and dropping a failed "
        "sensor\"). The rows above where a sensor is named 'isolated as faulty' are such drops. Each fault kind on "
        "the tip accelerometer and the gyro, at 1 and 5 ms in both timing classes, with the modes' decay after a "
        "kick, two faults at once, the sensors the build found not droppable and the run-time cost: "
        "docs/fault_tolerance.md (validation/fault_tolerance.py).",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m validation.fault_injection", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmus", type=Path, default=ROOT / "fmus", help="the folder of the FMU pair (default fmus/)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs", help="where faults.md and faults.json go (docs/)")
    args = ap.parse_args(argv)
    if not (args.fmus / "build_summary.json").is_file():
        ap.error(f"--fmus: {args.fmus} has no build_summary.json (the folder smartwing build writes is required)")
    t0 = time.perf_counter()
    rows, spread_rows = study(args.fmus), spread(args.fmus)
    args.out.mkdir(parents=True, exist_ok=True)
    guid = json.loads((args.fmus / "build_summary.json").read_text()).get("guid", {})
    (args.out / "faults.json").write_text(json.dumps({"guid": guid, "fault_at_s": FAULT_AT_S, "stop_s": STOP_S,
                                                      "step_s": STEP_S,
                                                      "noise_seed": NOISE_SEED, "target_s": TARGET_S, "rows": rows,
                                                      "seeds": spread_rows},
                                                     indent=1) + "\n")
    (args.out / "faults.md").write_text(markdown(rows, spread_rows, args.fmus))
    print(f"{args.out / 'faults.md'}, {args.out / 'faults.json'} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
