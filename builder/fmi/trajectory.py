"""A flight path for co-simulation: Mach number and altitude against time, read from a CSV
table and sampled at the communication points (`smartwing cosim --trajectory FILE`).

The file has the header ``time_s,mach,altitude_m`` and one row per knot; between knots the
path is linear in time, after the last knot it holds the last values.  The master sets
the plant FMU's inputs ``mach`` and ``altitude`` to the path at t_k before the plant's step
from t_k (held over the step, like the voltages); a condition that changes every step is
stepped with the plant's ZOH interpolated between exact anchors along the path, within
5e-4 of each state's change per step (docs/model.md, "Flight envelope").

    time_s,mach,altitude_m
    0,1.7,44000
    20,2.0,31000
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SmartwingError

HEADER = ("time_s", "mach", "altitude_m")


class TrajectoryError(SmartwingError, ValueError):
    """A flight-path file that cannot be read, or a row outside what the plant FMU allows
    (the message names the file, the row and the column, and the allowed range)."""


@dataclass(frozen=True)
class FlightPath:
    """time (n,) [s], strictly increasing from 0; mach (n,) [1]; altitude (n,) [m,
    geometric]; source: where it came from (for messages)."""

    time: np.ndarray
    mach: np.ndarray
    altitude: np.ndarray
    source: str = "trajectory"

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    def at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(mach, altitude [m]) at the times t [s]: linear between knots, held after the last."""
        t = np.asarray(t, dtype=float)
        return np.interp(t, self.time, self.mach), np.interp(t, self.time, self.altitude)

    def check_envelope(self, mach_range, altitude_range) -> None:
        """TrajectoryError naming the first knot outside [mach_range] x [altitude_range]
        (the path is linear between knots, so the knots bound it)."""
        for name, values, (lo, hi), unit in (("mach", self.mach, mach_range, ""),
                                             ("altitude_m", self.altitude, altitude_range, " m")):
            bad = np.flatnonzero((values < lo * (1 - 1e-12)) | (values > hi * (1 + 1e-12)))
            if bad.size:
                k = int(bad[0])
                raise TrajectoryError(f"{self.source}: row {k + 2} (t = {self.time[k]:g} s): {name} = {values[k]:g}"
                                      f"{unit} is outside the plant FMU's envelope [{lo:g}, {hi:g}]{unit}")


def flight_path(time, mach, altitude, source: str = "trajectory") -> FlightPath:
    """A FlightPath from three sequences, checked: at least 2 knots, finite, time strictly
    increasing from 0, Mach > 1 (supersonic: piston theory), altitude in [0, 86000] m
    (the 1976 standard atmosphere)."""
    arrays = {}
    for name, v in (("time_s", time), ("mach", mach), ("altitude_m", altitude)):
        a = np.asarray(v, dtype=float).ravel()
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise TrajectoryError(f"{source}: row {bad[0] + 2}: {name} is not a finite number")
        arrays[name] = a
    t = arrays["time_s"]
    if not (t.size == arrays["mach"].size == arrays["altitude_m"].size):
        raise TrajectoryError(f"{source}: time_s, mach and altitude_m have different lengths")
    if t.size < 2:
        raise TrajectoryError(f"{source}: {t.size} row(s); a flight path needs at least 2 (time_s from 0)")
    if t[0] != 0.0:
        raise TrajectoryError(f"{source}: row 2: time_s = {t[0]:g} s; the path starts at time_s = 0")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        k = int(step[0]) + 1
        raise TrajectoryError(f"{source}: row {k + 2}: time_s = {t[k]:g} s is not after the row before "
                              f"({t[k - 1]:g} s); time_s must increase strictly")
    for name, (lo, hi), unit in (("mach", (1.0, 10.0), ""), ("altitude_m", (0.0, 86000.0), " m")):
        a = arrays[name]
        bad = np.flatnonzero((a <= lo) | (a > hi)) if name == "mach" else np.flatnonzero((a < lo) | (a > hi))
        if bad.size:
            k = int(bad[0])
            rng = f"({lo:g}, {hi:g}]" if name == "mach" else f"[{lo:g}, {hi:g}]"
            raise TrajectoryError(f"{source}: row {k + 2}: {name} = {a[k]:g}{unit}; allowed {rng}{unit}")
    return FlightPath(t, arrays["mach"], arrays["altitude_m"], source)


def load_trajectory(path) -> FlightPath:
    """Read a flight-path CSV (module docstring); TrajectoryError names what is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TrajectoryError(f"--trajectory {path}: cannot be read ({exc.strerror or exc})") from None
    rows = [r for r in csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#"))]
    if not rows:
        raise TrajectoryError(f"{path.name}: empty; the header {','.join(HEADER)} and at least 2 rows are required")
    head = tuple(c.strip() for c in rows[0])
    if head != HEADER:
        raise TrajectoryError(f"{path.name}: header {','.join(head)!r}; required {','.join(HEADER)} (units: s, "
                              "1, m geometric)")
    cols = [[], [], []]
    for k, r in enumerate(rows[1:], start=2):
        if len(r) != 3:
            raise TrajectoryError(f"{path.name}: row {k}: {len(r)} values; required 3 ({','.join(HEADER)})")
        for j, c in enumerate(r):
            try:
                cols[j].append(float(c))
            except ValueError:
                raise TrajectoryError(f"{path.name}: row {k}: {HEADER[j]} = {c.strip()!r} is not a number") from None
    return flight_path(*cols, source=path.name)


ROLL_TOLERANCE = 0.02
"""A trajectory run meets the roll command when |P / P_d - 1| <= this after the settling time."""
MODE_LIMIT = 0.10
"""... and every disturbed mode when |chi_i(t >= 1 s)| <= this x |chi_i(0)|."""


def trajectory_figures(run, command: float, settle_s: float = 2.0, modes=(1, 2)) -> dict:
    """The issue's criteria on a trajectory run (a CoSimResult with mach and altitude
    columns, possibly cut at a divergence): the largest |P / P_d - 1| after settle_s, and
    per modal coordinate chi[i] its largest |chi_i(t >= 1 s)| / |chi_i(0)|; None where the
    run is shorter.  "met": both within ROLL_TOLERANCE and MODE_LIMIT (False when the roll
    is not assessed)."""
    t = run.time
    out = {"duration_s": float(t[-1]) if t.size else 0.0, "roll_deviation_after_settling": None, "mode_ratio": {}}
    if t.size and t[-1] > settle_s:
        P = run["roll_rate"]
        out["roll_deviation_after_settling"] = float(np.max(np.abs(P[t >= settle_s] / command - 1)))
    for i in modes:
        name = f"chi[{i}]"
        if name in run.names and t.size and t[-1] > 1.0 and run[name][0] != 0:
            out["mode_ratio"][name] = float(np.max(np.abs(run[name][t >= 1.0])) / abs(run[name][0]))
    dev = out["roll_deviation_after_settling"]
    out["met"] = dev is not None and dev <= ROLL_TOLERANCE and all(r <= MODE_LIMIT for r in out["mode_ratio"].values())
    return out


def plot_trajectory_run(run, path_out, command: float, title: str = "", diverged: str | None = None,
                        path: FlightPath | None = None, flutter=None):
    """One PNG of a trajectory run: the flight path (the planned path where given, the part
    flown solid, and flutter = (mach (n,), altitude [m] (n,)), the plant's open-loop flutter
    altitude, linear in Mach between the points), the roll rate against the command, the
    electrode voltages and |chi_1|, |chi_2| on a log scale; diverged: the reason, drawn
    where the run stopped."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = run.time
    t_end = float(t[-1]) if t.size else 0.0
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    a = ax[0, 0]
    if path is not None:
        tt = np.linspace(0.0, path.duration, 400)
        m_plan, z_plan = path.at(tt)
        a.plot(tt, z_plan / 1e3, "C0:", lw=1, label="altitude (planned)")
        if flutter is not None:
            zf = np.interp(m_plan, flutter[0], [np.nan if z is None else z for z in flutter[1]]) / 1e3
            a.plot(tt, zf, "C3--", lw=1, label="open-loop flutter altitude at that Mach")
    if t.size:
        a.plot(t, run["altitude"] / 1e3, "C0", lw=2, label="altitude (flown)")
    a.set_ylabel("altitude [km]")
    a.set_xlabel("time [s]")
    a.legend(fontsize=7, loc="upper right")
    b = a.twinx()
    if path is not None:
        b.plot(tt, m_plan, "C1:", lw=1)
    if t.size:
        b.plot(t, run["mach"], "C1", lw=2)
    b.set_ylabel("Mach number", color="C1")
    for axis in (a, b):
        axis.ticklabel_format(useOffset=False, axis="y")
    a.set_title("flight path", fontsize=9)
    span = max(t_end, 0.05)
    a = ax[0, 1]
    if t.size:
        a.plot(t, run["roll_rate"], "C0")
    a.axhline(command, color="k", lw=0.8, ls="--")
    if t_end > 2.0:
        a.fill_between([2.0, t_end], command * 0.98, command * 1.02, color="0.85")
    a.set_ylabel("roll rate [rad/s]")
    a.set_title("roll rate and the command (2 % band after 2 s)", fontsize=9)
    a = ax[1, 0]
    for n in (n for n in run.names if n.startswith("V[")):
        a.plot(t, run[n], lw=0.8, label=n)
    a.set_ylabel("voltage [V]")
    a.legend(fontsize=7)
    a = ax[1, 1]
    for n in ("chi[1]", "chi[2]"):
        if n in run.names and t.size:
            a.semilogy(t, np.maximum(np.abs(run[n]), 1e-16), lw=0.8, label=f"|{n}|")
            if run[n][0] != 0:
                a.axhline(0.1 * abs(run[n][0]), color="k", lw=0.6, ls=":")
    a.set_ylabel("modal coordinate [kg^0.5 m]")
    a.legend(fontsize=7)
    a.set_title("modes (dotted: 10 % of the initial amplitude)", fontsize=9)
    for a in (ax[0, 1], ax[1, 0], ax[1, 1]):
        a.set_xlim(0.0, span)
        a.set_xlabel("time [s]")
    if diverged:
        for a in ax.ravel():
            a.axvline(t_end, color="r", lw=1)
        fig.text(0.5, 0.005, "stopped at t = %g s: %s" % (t_end, diverged), ha="center", fontsize=7, color="r",
                 wrap=True)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06 if diverged else 0.0, 1, 1))
    fig.savefig(path_out, dpi=110)
    plt.close(fig)
    return Path(path_out)
