"""smartwing controller FMU: the reciprocal state-space (RSS) LQR, a sampled law.

Inputs: the roll-rate command P_cmd, the measured state derivative
m = [dP/dt, chi' (n), chi'' (n)] and the voltages V_held that the plant computed them
with (all plant outputs of the same names).  Outputs: the electrode voltages V, computed
in fmi2DoStep from the inputs at the start of the step and held over it (no direct
feedthrough at the FMI level, so no algebraic loop between the FMUs), clipped to the
field limit, and whether (and how often) they were clipped:

    V = clip(T P_cmd - K1 m + K2 V_held + K3 V_prev, +-V_limit)

V_prev is the controller's previous output.  The builder (builder/control/sampled.py) sets the
gains: for the "sampled" law the RSS-LQR optimal for the sampled loop of the design step
and master ordering (the paper's cost discretised exactly over the hold; K3 != 0 for a
Jacobi master); for the "continuous" law the paper's u = -K x', exact at the sampling
instants because the plant's feedthrough B (V - V_held) is removed:
K1 = (I + K B)^-1 K, K2 = K1 B, T = (I + K B)^-1 trim_per_rate.  compensate_feedthrough
= false uses the *_naive gains (the law on m as it is).  Before the first step
V = clip(trim_per_rate P_cmd).  A step outside step_range (a sampled law holds at its
design step only; the continuous law up to its largest stable step) is refused.

Sensor feedback (n_est > 0; builder/control/estimator.py): m are the sensor signals, and a
discrete filter of x = [dP, chi, chi'] runs on them with dV = V_held - V_trim_d:
x^- = J (m - m_offset) on the first step, Phi x^ + Gamma dV after it;
x^ = x^- + L (m - m_offset - C x^- - D dV) (D dV dropped with compensate_feedthrough =
false); V = clip(T P_cmd + v0 - K_est x^ + K3 V_prev); roll_rate_estimate = x^[0] + P_d.

Data: resources/controller.npz (the arrays of builder.fmi.interface.MODEL_DATA
["controller"] without the value references) and resources/variables.json.  Runtime:
standard library, numpy, pythonfmu.  The native runtime (native/smartwing_controller.c)
implements the same equations.
"""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np


def _load_common():
    # A module name of this FMU's own (see smartwing_plant.py).
    path = Path(__file__).with_name("smartwing_fmu_common.py")
    name = f"_smartwing_common_{__name__}_{abs(hash(str(path.resolve())))}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


_common = _load_common()


class SmartwingController(_common.TableSlave):
    """RSS-LQR controller (module docstring)."""

    description = "smartwing-fmu: reciprocal state-space LQR (state-derivative feedback) of the smart wing"
    author = "smartwing-fmu"
    hidden_state = ("xhat", "first")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = _common.load_data(self.resources, "controller.npz")
        # V = T P_cmd + G [m; V_held; V_prev] with G = [-K1, K2, K3]: one product per step
        self.gains = {flag: (d["T" + sfx], np.hstack([-d["K1" + sfx], d["K2" + sfx], d["K3" + sfx]]))
                      for flag, sfx in ((True, ""), (False, "_naive"))}
        self.trim_per_rate, self.V_limit = d["trim_per_rate"], float(d["V_limit"][0])
        self.h_min, self.h_max = (float(v) for v in d["step_range"])
        self.law, self.master = str(d["law"]), str(d["master"])
        names = [v["name"] for v in self.table]
        ne = self.trim_per_rate.size
        self.nx = int(d["n_est"][0])
        if self.nx:
            self.est = {k: d[k] for k in ("est_Phi", "est_Gamma", "est_C", "est_D", "est_L", "est_J", "m_offset",
                                          "K_est", "v0", "V_trim_d")}
            self.P_design = float(d["P_design"][0])
            ins = [v["name"] for v in self.table if v["causality"] == "input"]
            if "roll_rate" in ins:            # the identity estimator: the plant's P, chi, chi'
                m = ["roll_rate"] + [n for n in ins if n.startswith("chi[")] + [n for n in ins if n.startswith("chi_dot[")]
            else:
                m = [n for n in ins if n.startswith("sensor_")]
            self.m_ix = np.array([names.index(n) for n in m], dtype=int)
            self.est_ix = names.index("roll_rate_estimate")
        else:
            self.m_ix = np.array([names.index(n) for n in ["roll_acceleration"] +
                                  [n for n in names if n.startswith("chi_dot[")] +
                                  [n for n in names if n.startswith("chi_ddot[")]], dtype=int)
        self.held_ix = np.array([names.index(f"V_held[{i + 1}]") for i in range(ne)], dtype=int)
        self.V_ix = np.array([names.index(f"V[{i + 1}]") for i in range(ne)], dtype=int)
        self.cmd_ix = names.index("roll_rate_command")
        self.in_ix = np.concatenate([self.m_ix, self.held_ix, self.V_ix])
        self.sat_ix, self.nsat_ix = names.index("saturated"), names.index("saturated_steps")
        self.reset_state()

    def reset_state(self):
        # Before the first step the output is the trim of the commanded rate, clipped.
        V = self.trim_per_rate * self.values[self.cmd_ix]
        self.values[self.V_ix] = np.clip(V, -self.V_limit, self.V_limit)
        self.values[self.sat_ix] = float(np.any(np.abs(V) > self.V_limit))
        self.values[self.nsat_ix] = 0.0
        self.xhat = np.zeros(self.nx)
        self.first = np.array(1.0)
        if self.nx:
            self.values[self.est_ix] = self.P_design

    def _estimate(self, compensate: bool):
        e, v = self.est, self.values
        du = v[self.held_ix] - e["V_trim_d"]
        y = v[self.m_ix] - e["m_offset"]
        xp = e["est_J"] @ y if float(self.first) else e["est_Phi"] @ self.xhat + e["est_Gamma"] @ du
        innov = y - e["est_C"] @ xp - (e["est_D"] @ du if compensate else 0.0)
        return xp + e["est_L"] @ innov

    def advance(self, t, h):
        if not (self.h_min <= h <= self.h_max):
            if self.law == "sampled":
                return (f"communicationStepSize = {h!r} s, but this sampled controller is designed for h = "
                        f"{0.5 * (self.h_min + self.h_max)!r} s (relative tolerance 1e-9); rebuild it with "
                        f"[fmu] step_size = {h:g}")
            return (f"communicationStepSize = {h!r} s exceeds {self.h_max!r} s, the largest step at which this "
                    f"controller ({self.law} law, {self.master} master) is stable")
        T, G = self.gains[self.flags["compensate_feedthrough"]]
        v = self.values
        V = T * v[self.cmd_ix] + G @ v[self.in_ix]
        xi = None
        if self.nx:
            xi = self._estimate(self.flags["compensate_feedthrough"])
            if not np.all(np.isfinite(xi)):
                return "the estimate is not finite (a sensor signal or V_held is not finite)"
            V = V + self.est["v0"] - self.est["K_est"] @ xi
        peak = float(np.abs(V).max())
        if not math.isfinite(peak):
            return "the voltage is not finite"
        sat = peak > self.V_limit
        v[self.V_ix] = np.clip(V, -self.V_limit, self.V_limit) if sat else V
        v[self.sat_ix] = float(sat)
        v[self.nsat_ix] += float(sat)
        if xi is not None:
            self.xhat, self.first = xi, np.array(0.0)
            v[self.est_ix] = xi[0] + self.P_design
        return ""

    def update_outputs(self):
        pass            # the outputs change only in fmi2DoStep (sampled law)
