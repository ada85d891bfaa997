"""Fault tolerance (issue 33 item 4): one failed sensor isolated, dropped, and the wing flying on.

Each single sensor fault (frozen, dead, sign-flipped, biased, noisy; on the first
accelerometer of the layout and on the gyro) is injected by the master
(builder.fmi.faults, a test aid: the FMUs are not changed) at FAULT_AT_S into the steady
roll, with the configured sensor noise (NOISE_SEED), and a kick (KICK: +300 V on V[1] for
10 ms, the master adding it to the controller's voltage) KICK_AFTER_S later, which excites
the modes, so that the modes' decay with the sensor dropped is measured, and that a
frozen or dead sensor, which reads what the live one would in the steady hold
(docs/faults.md, "Why a frozen or dead sensor in a steady hold is not seen"), shows.
Measured per run: the time from the fault to the doStep that drops a sensor
(dropped_sensors != 0) and which one (by its name in the controller's log, from the
sensor table), the health from then to the end, the roll rate's largest error over the
run's last TAIL_S, and the modes' decay: max |chi_1|, |chi_2| over the last TAIL_S
against their peak in the KICK_WINDOW_S after the kick (DECAY_LIMIT: the fraction
tests/fmi/test_hosts.py asks after 1 s), beside the same kick on the sound wing.
Two simultaneous faults (two accelerometers, or an accelerometer and the gyro, at the
same step): flagged (health 2, or health 1 naming both) and never a silent divergence.

    PYTHONPATH=. .venv/bin/python -m validation.fault_tolerance [--fmus fmus] [--out docs]

writes OUT/fault_tolerance.md and OUT/fault_tolerance.json.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FAULT_AT_S = 3.0
KICK_AFTER_S = 0.5
"""The kick comes this long after the fault: after the 0.5 s detection target of item 3."""
KICK = {"target": "V[1]", "value": 300.0, "duration_s": 0.01}
KICK_WINDOW_S = 0.1
STOP_S = 5.0
TAIL_S = 0.5
TOLERANCE = 0.02
DECAY_LIMIT = 0.10
NOISE_SEED = 33
MASTERS = ("gauss-seidel", "jacobi", "gauss-seidel-plant-first", "omsimulator")
STEPS_S = (0.5e-3, 1e-3, 5e-3, 10e-3)
"""Every ordering of builder.fmi.cosim at the ends and inside of the served steps (0.5-10 ms)."""

ACC_BIAS = 1.0
"""An accelerometer bias [m/s^2] (45 x its noise std at 1 ms, as the gyro's 0.1 rad/s)."""
GYRO_BIAS = 0.1
ACC_NOISE = 0.2
"""Std of the noise a noisy accelerometer adds [m/s^2] (about 9 x its own at 1 ms)."""
GYRO_NOISE = 0.02
"""Std of the noise a noisy gyro adds [rad/s] (about 9 x its own at 1 ms)."""


@dataclass(frozen=True)
class Run:
    key: str
    what: str
    faults: tuple
    master: str = "gauss-seidel"
    step_s: float = 1e-3
    kick: bool = True


def sensors(fmu_dir: Path) -> list[dict]:
    return json.loads((Path(fmu_dir) / "build_summary.json").read_text())["sensors"]


def single_faults(fmu_dir: Path, t: float = FAULT_AT_S) -> list[tuple[str, str, object, str]]:
    """(key, what, Fault, the sensor's table name) of each single fault."""
    from builder.fmi.faults import Fault
    sens = sensors(fmu_dir)
    gyro = [s for s in sens if s["kind"] == "gyro"][0]
    acc = [s for s in sens if s["kind"] == "accelerometer"][0]
    out = []
    for s, bias, noise in ((acc, ACC_BIAS, ACC_NOISE), (gyro, GYRO_BIAS, GYRO_NOISE)):
        tag = "acc" if s is acc else "gyro"
        p, u = s["port"], s["unit"]
        out += [(f"{tag}_frozen", f"{s['name']} frozen", Fault("freeze", t, p), s["name"]),
                (f"{tag}_dead", f"{s['name']} dead (0)", Fault("constant", t, p, 0.0), s["name"]),
                (f"{tag}_sign", f"{s['name']} sign flipped", Fault("gain", t, p, -1.0), s["name"]),
                (f"{tag}_bias", f"{s['name']} bias {bias:+g} {u}", Fault("bias", t, p, bias), s["name"]),
                (f"{tag}_noisy", f"{s['name']} noisy (+{noise:g} {u} std)", Fault("noise", t, p, noise), s["name"])]
    return out


def double_faults(fmu_dir: Path, t: float = FAULT_AT_S) -> list[tuple[str, str, tuple]]:
    """(key, what, (Fault, Fault)): two sensors failing at the same step."""
    from builder.fmi.faults import Fault
    sens = sensors(fmu_dir)
    gyro = [s for s in sens if s["kind"] == "gyro"][0]
    acc = [s for s in sens if s["kind"] == "accelerometer"]
    return [("two_acc_sign", f"{acc[0]['name']} and {acc[1]['name']} sign flipped",
             (Fault("gain", t, acc[0]["port"], -1.0), Fault("gain", t, acc[1]["port"], -1.0))),
            ("acc_bias_gyro_bias", f"{acc[0]['name']} bias {ACC_BIAS:+g} and {gyro['name']} bias {GYRO_BIAS:+g}",
             (Fault("bias", t, acc[0]["port"], ACC_BIAS), Fault("bias", t, gyro["port"], GYRO_BIAS))),
            ("acc_sign_gyro_sign", f"{acc[0]['name']} and {gyro['name']} sign flipped",
             (Fault("gain", t, acc[0]["port"], -1.0), Fault("gain", t, gyro["port"], -1.0)))]


def runs(fmu_dir: Path, masters=MASTERS, steps=STEPS_S) -> list[Run]:
    out = []
    for h in steps:
        for m in masters:
            out.append(Run(f"none/{m}/{h * 1e3:g}ms", "no fault (the kick alone)", (), m, h))
            out += [Run(f"{k}/{m}/{h * 1e3:g}ms", what, (f,), m, h) for k, what, f, _ in single_faults(fmu_dir)]
    out += [Run(f"{k}/{m}/1ms", what, fs, m) for m in ("gauss-seidel", "jacobi") for k, what, fs in double_faults(fmu_dir)]
    return out


class _Both:
    """Two injectors' faults in one run (the first one records)."""

    def __init__(self, injectors):
        self.injectors = injectors

    def wrap(self, ops, ctx):
        for inj in reversed(self.injectors):
            ops = inj.wrap(ops, ctx)
        return ops


def run(fmu_dir: Path, r: Run) -> dict:
    from builder.fmi.cosim import CoSimulationError, cosimulate
    from builder.fmi.faults import Fault, Injector, Kick
    kick = Kick(round(FAULT_AT_S + KICK_AFTER_S, 9), **KICK) if r.kick else None
    faults = r.faults or (Fault("gain", FAULT_AT_S, sensors(fmu_dir)[0]["port"], 1.0),)
    injs = [Injector(f, kick=kick if i == 0 else None) for i, f in enumerate(faults)]
    # the outermost injector (the last wrap) records; the first fault's kick only once
    driver = injs[0] if len(injs) == 1 else _Both(injs)
    t0 = time.perf_counter()
    try:
        res = cosimulate(fmu_dir, STOP_S, r.step_s, master=r.master, noise_seed=NOISE_SEED,
                         record=("roll_rate", "chi[1]", "chi[2]"), injector=driver, watch_divergence=False)
        stop = ""
    except CoSimulationError as exc:
        res, stop = exc.result, str(exc)
    wall = time.perf_counter() - t0
    return {"injector": injs[0], "result": res, "stop": stop, "wall_s": wall}


def _command(fmu_dir: Path) -> float:
    return float(json.loads((Path(fmu_dir) / "build_summary.json").read_text())["roll_rate_design_rad_per_s"])


def measure(fmu_dir: Path, r: Run) -> dict:
    out = run(fmu_dir, r)
    inj, res, h = out["injector"], out["result"], r.step_s
    k_f = inj.k_fault
    log = [m for m in (res.controller_log if res is not None else [])]
    log = [m[1] if isinstance(m, tuple) else m for m in log]
    drop = inj.dropped
    k_drop = next((k for k in range(k_f, drop.size) if drop[k] > 0), None)
    iso = [m for m in log if "isolated as faulty" in m]
    named = sorted({x for m in iso for x in re.findall(r"sensor (\S+) (?:isolated|is isolated)", m)})
    seen = inj.health[inj.health >= 0]
    health_after = inj.health[k_drop:] if k_drop is not None else inj.health[k_f:]
    health_after = health_after[health_after >= 0]
    cmd = _command(fmu_dir)
    row = {"key": r.key, "fault": r.what, "master": r.master, "step_ms": r.step_s * 1e3,
           "pre_fault_health": int(inj.health[:k_f][inj.health[:k_f] >= 0].max()),
           "isolated_s": None if k_drop is None else round((k_drop - k_f) * h, 6),
           "dropped_mask": int(drop[drop >= 0][-1]) if np.any(drop >= 0) else None,
           "named": named,
           "health_1_s": _first(inj.health, k_f, 1, h), "health_2_s": _first(inj.health, k_f, 2, h),
           "health_after_drop": sorted({int(x) for x in health_after}),
           "end_health": int(seen[-1]) if seen.size else -1, "refused_s": None,
           "stop": out["stop"][:200], "messages": [m for m in log if "t = " in m][:6]}
    refused = [k for k in inj.refused if k >= k_f]
    row["refused_s"] = None if not refused else round((refused[0] - k_f) * h, 6)
    if res is not None and len(res.time) and res.time[-1] >= STOP_S - 1e-9 and not refused:
        tail = res.time >= STOP_S - TAIL_S - 1e-9
        P = res["roll_rate"][tail]
        row["roll_error_tail"] = float(f"{np.abs(P - cmd).max() / abs(cmd):.3g}")
        kt = FAULT_AT_S + KICK_AFTER_S
        win = (res.time >= kt - 1e-9) & (res.time <= kt + KICK_WINDOW_S + 1e-9)
        ratio = [float(np.abs(res[c][tail]).max() / max(np.abs(res[c][win]).max(), 1e-300))
                 for c in ("chi[1]", "chi[2]")]
        row["modes_tail_over_peak"] = [float(f"{x:.3g}") for x in ratio]
    else:
        row["roll_error_tail"] = row["modes_tail_over_peak"] = None
    row["flies_on"] = bool(row["roll_error_tail"] is not None and row["roll_error_tail"] <= TOLERANCE)
    row["modes_decay"] = bool(row["modes_tail_over_peak"] is not None and
                              max(row["modes_tail_over_peak"]) <= DECAY_LIMIT)
    row["wall_s"] = round(out["wall_s"], 2)
    return row


def _first(health, k_f, level, h):
    hits = np.flatnonzero(health[k_f:] >= level)
    return None if not hits.size else round(float(hits[0]) * h, 6)


def timing(fmu_dir: Path, repeats: int = 3) -> dict:
    """The controller's doStep wall time [us], median over the steady roll before a fault and
    after the gyro is dropped, and the doStep that drops it (the filter's re-design) [ms], at
    1 ms Gauss-Seidel (the best of `repeats` runs; the machine's load shows in them)."""
    from builder.fmi.cosim import cosimulate
    from builder.fmi.faults import Fault, Injector
    gyro = [s for s in sensors(fmu_dir) if s["kind"] == "gyro"][0]["port"]

    class Timed(Injector):
        def wrap(self, ops, ctx):
            get_y, set_cin, get_v, set_v, ctrl_step, plant_step = super().wrap(ops, ctx)
            self.ns, self.plant_ns = [], []

            def timed(t):
                t0 = time.perf_counter_ns()
                status = ctrl_step(t)
                self.ns.append(time.perf_counter_ns() - t0)
                return status

            def plant_timed(t):
                t0 = time.perf_counter_ns()
                status = plant_step(t)
                self.plant_ns.append(time.perf_counter_ns() - t0)
                return status
            return get_y, set_cin, get_v, set_v, timed, plant_timed

    best = None
    for _ in range(repeats):
        inj = Timed(Fault("gain", FAULT_AT_S, gyro, -1.0))
        cosimulate(fmu_dir, FAULT_AT_S + 1.0, 1e-3, noise_seed=NOISE_SEED, record=("roll_rate",), injector=inj)
        ns, k_f = np.array(inj.ns) / 1e3, inj.k_fault
        k_drop = next(k for k in range(k_f, inj.dropped.size) if inj.dropped[k] > 0)
        row = {"step_us_before": float(np.median(ns[k_f // 2:k_f])), "step_us_dropped": float(np.median(ns[k_drop + 1:])),
               "redesign_ms": float(ns[k_drop] / 1e3), "first_step_design_ms": float(ns[0] / 1e3),
               "plant_step_us": float(np.median(np.array(inj.plant_ns) / 1e3))}
        best = row if best is None else {k: min(best[k], row[k]) for k in row}
    return {k: float(f"{v:.3g}") for k, v in best.items()}


def _s(x) -> str:
    return "-" if x is None else f"{x:.3f} s"


def table(rows: list[dict]) -> list[str]:
    lines = ["| fault | master | step | isolated after | sensor dropped | health after | roll error, last 0.5 s | "
             "modes after the kick (chi_1, chi_2, of their peak) | flies on |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        modes = "-" if r["modes_tail_over_peak"] is None else ", ".join(f"{x:.1%}" for x in r["modes_tail_over_peak"])
        roll = "- (refused at " + _s(r["refused_s"]) + ")" if r["roll_error_tail"] is None else f"{r['roll_error_tail']:.2%}"
        health = "/".join(str(h) for h in r["health_after_drop"])
        if r["key"].startswith("none"):
            ok = "yes (nothing dropped)" if r["flies_on"] and r["modes_decay"] and r["end_health"] == 0 else "no"
        else:
            ok = "yes" if r["flies_on"] and r["modes_decay"] and r["end_health"] == 1 and r["named"] else "no"
        lines.append(f"| {r['fault']} | {r['master']} | {r['step_ms']:g} ms | {_s(r['isolated_s'])} | "
                     f"{', '.join(r['named']) or '-'} | {health} (end {r['end_health']}) | {roll} | {modes} | {ok} |")
    return lines


def markdown(rows: list[dict], t: dict, fmu_dir: Path) -> str:
    summary = json.loads((Path(fmu_dir) / "build_summary.json").read_text())
    blind = [s["name"] for s in summary["sensors"] if s.get("droppable") is False]
    singles = [r for r in rows if not r["key"].startswith(("none", "two_", "acc_bias_gyro", "acc_sign_gyro"))]
    ok = [r for r in singles if r["flies_on"] and r["modes_decay"] and r["end_health"] == 1 and r["named"]]
    head = [
        "# Fault tolerance (issue 33 item 4)", "",
        "Generated by `validation/fault_tolerance.py` (do not edit by hand); reproduce with", "",
        "    PYTHONPATH=. .venv/bin/python -m validation.fault_tolerance --fmus fmus --out docs", "",
        f"FMUs: `{summary.get('case')}`, controller GUID `{summary.get('guid', {}).get('controller')}`. Each fault "
        f"is injected by the master at t = {FAULT_AT_S:g} s into the steady roll, with the configured sensor noise "
        f"(seed {NOISE_SEED}); {KICK['value']:g} V on {KICK['target']} for {KICK['duration_s'] * 1e3:g} ms "
        f"{KICK_AFTER_S:g} s after it excites the modes; run to {STOP_S:g} s. 'isolated after': from the fault to the "
        "doStep that drops the sensor (dropped_sensors != 0); 'sensor dropped': the name the controller's warning "
        "gives; 'health after': the values health takes from the drop on (from the fault where nothing is dropped); "
        f"'roll error': max |P - P_cmd| / P_cmd over the last {TAIL_S:g} s; 'modes': max |chi_1|, |chi_2| over the "
        f"last {TAIL_S:g} s against their peak in the {KICK_WINDOW_S:g} s after the kick (decaying: below "
        f"{DECAY_LIMIT:.0%}, the criterion of the hosts' mode-decay test). Flies on: isolated, health 1, the roll "
        f"within {TOLERANCE:.0%} and the modes decaying.", "",
        f"{len(ok)} of the {len(singles)} single-fault rows fly on. Sensors the build found not droppable (a design "
        f"mode unobservable without them, `build_summary.json` 'droppable'): "
        f"{', '.join(blind) if blind else 'none (any one of the 11 may be dropped)'}.", "",
        f"Run-time cost (1 ms, Gauss-Seidel; the best of 3 runs on the machine that ran this script, a shared "
        f"2-core VM whose speed moves by tens of percent with its load): the "
        f"controller's doStep {t['step_us_before']:g} us in the steady roll with the isolation tests, "
        f"{t['step_us_dropped']:g} us with the gyro dropped (the plant's doStep {t['plant_step_us']:g} us); the doStep "
        f"that drops a sensor and re-designs the filter {t['redesign_ms']:g} ms, once (the first doStep, which designs "
        f"the law and the filter, {t['first_step_design_ms']:g} ms).", ""]
    return "\n".join(head + table(rows)) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", type=Path, default=ROOT / "fmus")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", default="", help="run the keys containing this text only (no files written)")
    args = ap.parse_args(argv)
    rows = []
    for r in runs(args.fmus):
        if args.only and args.only not in r.key:
            continue
        row = measure(args.fmus, r)
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("key", "isolated_s", "named", "health_1_s", "health_2_s",
                                              "health_after_drop", "end_health", "refused_s", "roll_error_tail",
                                              "modes_tail_over_peak", "wall_s")}), flush=True)
    if args.out is None or args.only:
        return 0
    t = timing(args.fmus)
    summary = json.loads((args.fmus / "build_summary.json").read_text())
    args.out.mkdir(parents=True, exist_ok=True)
    for row in rows:
        row.pop("wall_s", None)
    (args.out / "fault_tolerance.json").write_text(json.dumps({"guid": summary["guid"], "timing": t, "rows": rows},
                                                              indent=1) + "\n")
    (args.out / "fault_tolerance.md").write_text(markdown(rows, t, args.fmus))
    print(f"wrote {args.out / 'fault_tolerance.md'}, {args.out / 'fault_tolerance.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
