"""smartwing controller FMU: the reciprocal state-space (RSS) LQR, a sampled law.

Inputs: the roll-rate command P_cmd, the measured state derivative
m = [dP/dt, chi' (n), chi'' (n)] and the voltages V_held that the plant computed them
with (all plant outputs of the same names).  Outputs: the electrode voltages V, computed
in fmi2DoStep from the inputs at the start of the step and held over it (no direct
feedthrough at the FMI level, so no algebraic loop between the FMUs), clipped to the
field limit, and whether (and how often) they were clipped:

    V = clip(T P_cmd - K1 m + K2 V_held + K3 V_prev, +-V_limit)

V_prev is the controller's previous output.  The gains (defined in builder/control/sampled.py,
computed here for the host's step, see "Any step" below): for the "sampled" law the RSS-LQR
optimal for the sampled loop of that step and timing class (the paper's cost discretised
exactly over the hold; K3 != 0 in the Jacobi class); for the "continuous" law the paper's u = -K x', exact at the sampling
instants because the plant's feedthrough B (V - V_held) is removed:
K1 = (I + K B)^-1 K, K2 = K1 B, T = (I + K B)^-1 trim_per_rate.  compensate_feedthrough
= false uses the *_naive gains (the law on m as it is).  Before the first step
V = clip(trim_per_rate P_cmd).  A step outside step_range (the served steps; the
continuous law's end at its largest stable step) is refused.

Sensor feedback (n_est > 0; builder/control/estimator.py): m are the sensor signals, and a
discrete filter of x = [dP, chi, chi'] runs on them with dV = V_held - V_trim_d:
x^- = J (m - m_offset - D dV) on the first step, Phi x^ + Gamma dV after it;
x^ = x^- + L (m - m_offset - C x^- - D dV) (D dV dropped with compensate_feedthrough =
false); V = clip(T P_cmd + v0 - K_est x^ + K3 V_prev); roll_rate_estimate = x^[0] + P_d.

Any step, either ordering (docs/model.md): at the first doStep the controller designs its
law for the host's step h (refused outside step_range, and a step that changes later is
refused): the sampled LQR for both timing classes (sampled_lqr) and the steady Kalman
filter (kalman_design), then the port gains (law_gains).  It finds the timing class from
V_held: the voltage it output one step ago (a Gauss-Seidel master: held from t_k) or two
steps ago (Jacobi, OMSimulator: held from t_k+1), logs it once and uses that class's gains
(the data's `timing` until it knows).  A first sample of all zeros (a host that has not
propagated the plant yet, such as fmpy's SSP runner) is not filtered: the output stays.

Health (output `health`, docs/model.md "Health"): the mean normalised innovation squared
over a window of health_window s against nis_limits, the share of saturated steps, a
sensor with configured noise that repeats its value exactly, V_held that matches none of
the controller's outputs; one warning names the likely causes.  An estimate outside
estimate_bound returns fmi2Error (the loop has failed; going on would integrate to 1e188);
a doStep refused for the host's timing raises health too (host_fault).  Fault isolation
(the per-step and window w-tests, the drop of one sensor, the revocation of a window's
verdict by the drop of the sensor that explained it, the pair test of two sensors'
opposite innovations) and the growth test of a slowly diverging loop (the NIS of the window's
halves rising GROWTH_RUN times running) as in the native runtime.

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
from pythonfmu.enums import Fmi2Status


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
    hidden_state = ("xhat", "first", "run_state")
    TIMINGS = ("gauss-seidel", "jacobi")
    TIMING_TEXT = {"gauss-seidel": "voltages held from the sample's instant t_k (a Gauss-Seidel master, "
                                   "controller first or plant first)",
                   "jacobi": "voltages held from t_k+1, one step after the samples they were computed from (a "
                             "Jacobi master such as libcosim or fmpy's SSP runner, or OMSimulator's)"}
    FROZEN_S = 0.05                # a noisy sensor repeating its value this long is frozen [s],
    FROZEN_OTHERS = 1e-3           # or the others moved by more than this share of their noise std at a sample
                                   # (the native runtime's FROZEN_OTHERS says why)
    FROZEN_STEPS = 10              # and at least this many steps, while the filter's prediction of it moved
                                   # by more than its noise std at a sample
    UNMATCHED_S = 0.2              # V_held matching no output this long [s]: noted
    SATURATED_SHARE = 0.5          # more of a window's steps clipped: suspect
    ROUNDOFF_STEP = 1e-6           # a step below this fraction of the run's: round-off, no sample
    VOTES = 1                      # steps whose V_held matches one candidate and not the other
    ISOLATE_WINDOWS = 2            # consecutive windows with the same one candidate: isolated
    MAX_DROPPED = 1                # sensors the controller drops (one fault tolerated; a second is flagged)
    PERSIST_STEPS = 3              # consecutive steps the per-step test names the same sensor: isolated
    # the growth test (docs/model.md "Health", "A slowly diverging loop"; the native runtime derives
    # each): half-window ratios running, the slowest growth worth flagging [1/s] (ln 2 / 0.5 s), the
    # noise's bound on a ratio over GROWTH_RUN half-windows, the NIS a sensor and step judged from
    GROWTH_RUN = 4
    GROWTH_SIGMA = 1.386294361
    GROWTH_TOTAL = 5.5
    GROWTH_FLOOR = 1e-6

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = self.data = _common.load_data(self.resources, "controller.npz")
        self.trim_per_rate, self.V_limit = d["trim_per_rate"], float(d["V_limit"][0])
        self.h_min, self.h_max = (float(v) for v in d["step_range"])
        self.law, self.est_kind = str(d["law"]), str(d["est_kind"])
        self.default_timing = str(d["timing"])
        names = [v["name"] for v in self.table]
        ne = self.trim_per_rate.size
        self.nx = int(d["n_est"][0])
        if self.nx:
            self.P_design = float(d["P_design"][0])
            ins = [v["name"] for v in self.table if v["causality"] == "input"]
            if "roll_rate" in ins:            # the identity estimator: the plant's P, chi, chi'
                m = ["roll_rate"] + [n for n in ins if n.startswith("chi[")] + [n for n in ins if n.startswith("chi_dot[")]
            else:
                m = [n for n in ins if n.startswith("sensor_")]
            self.m_ix = np.array([names.index(n) for n in m], dtype=int)
            self.est_ix = names.index("roll_rate_estimate")
            self.nis_ix = names.index("innovation_ratio")
            self.sensor_names = m
        else:
            self.m_ix = np.array([names.index(n) for n in ["roll_acceleration"] +
                                  [n for n in names if n.startswith("chi_dot[")] +
                                  [n for n in names if n.startswith("chi_ddot[")]], dtype=int)
            self.sensor_names = [names[i] for i in self.m_ix]
        self.held_ix = np.array([names.index(f"V_held[{i + 1}]") for i in range(ne)], dtype=int)
        self.V_ix = np.array([names.index(f"V[{i + 1}]") for i in range(ne)], dtype=int)
        self.cmd_ix = names.index("roll_rate_command")
        self.in_ix = np.concatenate([self.m_ix, self.held_ix, self.V_ix])
        self.sat_ix, self.nsat_ix = names.index("saturated"), names.index("saturated_steps")
        self.health_ix = names.index("health")
        self.dropped_ix = names.index("dropped_sensors")
        # the sensor table's names (a port without its "sensor_" prefix)
        self.table_names = [n[7:] if n.startswith("sensor_") else n for n in self.sensor_names]
        self.index_ix = names.index("sample_index")
        self.noisy = d["noise_density"] > 0 if self.est_kind in ("kalman", "modal") else np.zeros(self.m_ix.size, bool)
        self.designs = {}              # h -> {timing: gains}, the estimator (first doStep)
        self.reset_state()

    # -- design for the host's step ------------------------------------------------------
    def _design(self, h):
        """Both timing classes' gains and the estimator at step h (module docstring)."""
        d, c = self.data, _common
        out = {}
        for timing in self.TIMINGS:
            if self.law == "sampled":
                K = c.sampled_lqr(d["design_A"], d["design_B"], d["design_Q"], d["design_R"], h, timing,
                                  d["design_Qx"])
                if K is None:
                    return None
            else:
                K = (d["K_x_fixed"], np.zeros((self.trim_per_rate.size,) * 2))
            if self.law == "continuous" and not self.nx:
                g = {k: d[k] for k in ("T", "K1", "K2", "K3", "T_naive", "K1_naive", "K2_naive", "K3_naive")}
            else:
                g = c.law_gains(d, *K)
            out[timing] = {flag: (g["T" + sfx], np.hstack([-g["K1" + sfx], g["K2" + sfx], g["K3" + sfx]]))
                           for flag, sfx in ((True, ""), (False, "_naive"))}
            out[timing]["K_est"], out[timing]["v0"] = g.get("K_est"), g.get("v0")
        if self.est_kind in ("kalman", "modal"):
            est = c.kalman_design(d, h)
            if est is None:
                return None
        else:
            est = {k: d[k] for k in ("est_Phi", "est_Gamma", "est_L", "est_J")}
            est["est_J_ahead"], est["innovation_cov"] = d["est_J"], None
        est.update({k: d[k] for k in ("est_C", "est_D", "m_offset", "V_trim_d")})
        S = est["innovation_cov"]
        out["est"] = est
        out["S_inv"] = np.linalg.inv(S) if S is not None else None
        out["S_diag"] = est.get("S_diag")
        return out

    def _filter_without(self, drop):
        """The estimator on the sensors not in drop (bit mask), or None (no steady design)."""
        est = _common.kalman_design(self.data, self.h_run, drop)
        if est is None:
            return None
        est.update({k: self.data[k] for k in ("est_C", "est_D", "m_offset", "V_trim_d")})
        return est

    def _designed(self):
        """The design of the run's step with the filter of the run's dropped sensors."""
        des = self.designs[self.h_run]
        if self.drop and self.est_kind in ("kalman", "modal"):
            key = ("drop", self.drop)
            if key not in des:
                est = self._filter_without(self.drop)
                if est is None:
                    return None
                des[key] = {"est": est, "S_inv": est["S_inv"], "S_diag": est["S_diag"]}
            return {**des, **des[key]}
        return des

    def reset_state(self):
        # Before the first step the output is the trim of the commanded rate, clipped.
        V = self.trim_per_rate * self.values[self.cmd_ix]
        self.values[self.V_ix] = np.clip(V, -self.V_limit, self.V_limit)
        self.values[self.sat_ix] = float(np.any(np.abs(V) > self.V_limit))
        self.values[self.nsat_ix] = 0.0
        self.values[self.health_ix] = 0.0
        self.values[self.dropped_ix] = 0.0
        self.drop = 0                  # the sensors dropped (bit j: input j + 1)
        self.cand = [0, 0]             # the isolation test's candidate (index + 1, 0: none), its windows running
        self.wsum = np.zeros(self.m_ix.size)   # the window's sum of w_j^2 / (S^-1)_jj
        nm = self.m_ix.size
        self.pair_i, self.pair_j = (np.array(x, dtype=int) for x in zip(*[(i, j) for i in range(nm)
                                                                          for j in range(i + 1, nm)])) \
            if nm > 1 else (np.zeros(0, dtype=int), np.zeros(0, dtype=int))
        self.psum = np.zeros(self.pair_i.size)  # the window's sums of the pair test's t_ij (pair_step in C)
        self.pcand = [0, 0]            # the pair test's candidate (pair index + 1, 0: none), its windows running
        self.sus = [0, 0]              # the per-step test's consecutive suspect steps, their sensor (index + 1)
        self.blame = 0                 # what the health raised so far is owed to (_revoke): 0 nothing, j + 1 the
                                       # window's verdicts alone, each best explained by sensor j, -1 anything else
        self.snap = np.zeros(self.nx)  # the prior of the run's first suspect step
        self.susbuf = np.zeros((self.PERSIST_STEPS, self.m_ix.size + self.V_ix.size))   # y - offset (- D dV), dV
        self.tprev = np.zeros(self.m_ix.size)      # the last step's w-test t_j
        # the growth test: the half-window's NIS sum, its steps, the ratios running, the last
        # GROWTH_RUN + 1 half-window means, the half-window's sums of w_j^2 / (S^-1)_jj (growth in C)
        self.grow = np.zeros(3 + self.GROWTH_RUN + 1 + self.m_ix.size)
        self.restarted = False
        self.xhat = np.zeros(self.nx)
        self.first = np.array(1.0)
        self.h_run = 0.0
        self.steps = 0                 # doSteps committed (sample_index of a plant that is not ahead)
        self.timing = self.default_timing
        self.timing_found = False
        self.prev = [self.values[self.V_ix].copy(), self.values[self.V_ix].copy()]   # c_k-1, c_k-2
        self.votes = {t: 0 for t in self.TIMINGS}
        self.unmatched = 0
        self.still = 0                 # unmatched steps with V_held unchanged while the outputs moved
        self.last_held = np.full(self.held_ix.size, np.nan)
        self.window = [0.0, 0, 0]      # NIS sum, steps, saturated steps
        self.last_m = np.full(self.m_ix.size, np.nan)
        self.repeats = np.zeros(self.m_ix.size, dtype=int)
        self.innov0 = np.zeros(self.m_ix.size)      # the innovation at the repeated value's first sample
        self.moved = np.zeros(self.m_ix.size)       # the largest change of the innovation since
        self.warned = set()
        self.nis_last = 0.0
        if self.nx:
            self.values[self.est_ix] = self.P_design
            self.values[self.nis_ix] = 0.0

    def _warn(self, key, msg):
        if key not in self.warned:
            self.warned.add(key)
            self.log(f"{self.instance_name}: {msg}", Fmi2Status.warning)

    def _flag(self, level, key, msg):
        # warned once per kind and on every change of health (a host that shows warnings sees each)
        self.blame = -1                # the window's verdict re-sets it (_window_verdict)
        changed = float(level) > self.values[self.health_ix]
        if changed:
            self.values[self.health_ix] = float(level)
            self.warned.discard(key)
        self._warn(key, msg + "; likely causes: the sensor or voltage connections are wired wrong, the master "
                   "ordering is not a fixed-step one this controller knows, the plant is not the truth plant "
                   f"this controller was built with, or a sensor has failed (health = {int(self.values[self.health_ix])})")

    def _window_verdict(self, level, key, best, msg):
        """The innovation window's verdict, best explained by sensor best (None: none): flagged, and
        the blame kept on that sensor where every verdict so far was its (window_verdict in C)."""
        before = self.blame
        self._flag(level, key, msg)
        self.blame = best + 1 if best is not None and before in (0, best + 1) else -1

    def _largest_active(self, score, skip=None):
        """The active sensor of the largest score, skip excepted (None: none); the first of equals."""
        best = None
        for j in range(self.m_ix.size):
            if not (j < 32 and (self.drop >> j) & 1) and j != skip and (best is None or score[j] > score[best]):
                best = j
        return best

    def _window_best(self, skip=None):
        """The active sensor with the largest w-test over the window, skip excepted (None: none)."""
        return self._largest_active(self.wsum, skip)

    def _revoke(self, evidence):
        """Health 2 -> 1 once the sensor the window's verdicts blamed is dropped and the loop on the
        other sensors is consistent (revoke() in the native runtime says why); once per run."""
        j = self.blame - 1
        self.blame = -1
        if self.values[self.health_ix] <= 1.0:
            return
        self.values[self.health_ix] = 1.0
        self.log(f"{self.instance_name}: t = {self.time:g} s: health 2 -> 1: the innovation window's verdict was "
                 f"sensor {self.table_names[j]}'s (its w-test the largest of the window), which is dropped, and "
                 f"{evidence}: the loop flies on the other sensors (health = 1)", Fmi2Status.warning)

    def host_fault(self, ahead):
        """A doStep refused for the host's timing (smw_model_host_fault in the native runtime says why):
        health 1 for a call behind the instance's time (a repeat), else 2; the words for the message."""
        level = 1.0 if ahead < 0 else 2.0
        self.values[self.health_ix] = max(level, float(self.values[self.health_ix]))
        self.blame = -1
        what = ("the host repeated a step this controller has served: its voltages are out and the next step in "
                "time is served" if ahead < 0 else "the host's clock is ahead of this controller's and every later "
                "doStep is refused: the voltages are no longer computed, the loop is open")
        return f"; {what} (health = {int(self.values[self.health_ix])})"

    def _find_timing(self, held):
        """Vote for the timing class whose output V_held repeats (module docstring)."""
        tol = 1e-9 * max(1.0, float(np.abs(held).max()))
        a = np.abs(held - self.prev[0]).max() <= tol
        b = np.abs(held - self.prev[1]).max() <= tol
        if a != b:
            t = "gauss-seidel" if a else "jacobi"
            self.votes[t] += 1
            other = "jacobi" if a else "gauss-seidel"
            self.votes[other] = 0
            if self.votes[t] >= self.VOTES and (not self.timing_found or t != self.timing):
                if self.timing_found:
                    self._flag(1, "timing-changed", f"the timing class changed during the run to {t}")
                self.timing, self.timing_found = t, True
                self.log(f"{self.instance_name}: timing class found at t = {self.time:g} s: {self.TIMING_TEXT[t]}; "
                         f"using the {t} design for h = {self.h_run:g} s (health unchanged)", Fmi2Status.warning)
        elif not a and not b:
            # a model between the FMUs (an actuator, a filter) whose voltages the plant reports: the
            # filter uses them as they are (the innovations judge them); V_held not connected: it
            # stays while the outputs move
            self.unmatched += 1
            if np.all(held == self.last_held) and np.abs(self.prev[0] - self.prev[1]).max() > tol:
                self.still += 1
            if self.still * self.h_run >= self.UNMATCHED_S:
                self._flag(1, "unmatched", f"V_held has stayed at its value in {self.still} steps while this "
                           "controller's voltages changed (V_held not connected, or connected to a signal that is "
                           "not the voltages the plant holds)")
            elif self.unmatched * self.h_run >= self.UNMATCHED_S:
                self._warn("unmatched-follows", f"V_held has matched none of the voltages this controller output for "
                           f"{self.unmatched} steps but follows them (a model between the FMUs, such as an actuator "
                           f"lag): the timing class is not known, the {self.timing} design for h = {self.h_run:g} s "
                           "is assumed and the voltages' path is not in it; the filter takes V_held as the voltages "
                           "the plant held, and health judges the loop by its innovations (health unchanged)")
        self.last_held = held.copy()

    def _estimate(self, est, compensate: bool):
        v = self.values
        du = v[self.held_ix] - est["V_trim_d"]
        y = v[self.m_ix] - est["m_offset"]
        if float(self.first):          # the first prior fits the signals without the voltage's feedthrough
            y0 = y - (est["est_D"] @ du if compensate else 0.0)
            # the sample follows the plant's first step (plant first, or a first exchange that gave
            # nothing, as fmpy's SSP runner, with 0 V held over that step)
            if self.values[self.index_ix] == 1.0:
                g = est["est_Gamma"] @ du                          # rest one step before, with V_held held since
                xp = g + est["est_J_ahead"] @ (y0 - est["est_C"] @ g)
            else:
                xp = est["est_J"] @ y0
        else:
            xp = est["est_Phi"] @ self.xhat + est["est_Gamma"] @ du
        innov = y - est["est_C"] @ xp - (est["est_D"] @ du if compensate else 0.0)
        self._xp, self._du, self._ys = xp, du, y - (est["est_D"] @ du if compensate else 0.0)
        return xp + est["est_L"] @ innov, innov

    def advance(self, t, h):
        why = self._advance(t, h)
        if not why:
            self.steps += 1
        return why

    def _advance(self, t, h):
        if self.h_run == 0.0:
            if not (self.h_min * (1 - 1e-9) <= h <= self.h_max * (1 + 1e-9)):
                return (f"communicationStepSize = {h!r} s is outside the steps this controller serves, "
                        f"[{self.h_min:g}, {self.h_max:g}] s ({self.law} law)")
            if h not in self.designs:
                des = self._design(h)
                if des is None:
                    return f"no stabilising design exists for h = {h!r} s (a Riccati equation did not converge)"
                self.designs = {h: des}
            self.h_run = h
        elif h < self.ROUNDOFF_STEP * self.h_run:
            # a host's remainder step to land on its stop time (OMSimulator: 3.3e-13 s after
            # 4000 steps of 1 ms): no sample, the voltages stay
            return ""
        elif abs(h - self.h_run) > 1e-9 * self.h_run:
            return (f"communicationStepSize = {h!r} s, but this run started with {self.h_run!r} s: the controller "
                    f"serves any fixed step in [{self.h_min:g}, {self.h_max:g}] s, not a step that changes"
                    + self.host_fault(1))
        des = self._designed()
        self._des = des
        if des is None:
            return f"no steady Kalman filter without the dropped sensors for h = {h!r} s"
        v = self.values
        held = v[self.held_ix]
        if float(self.first) and not held.any() and not v[self.m_ix].any() and self.prev[0].any():
            # a host that feeds zeros before it has propagated the plant: not a sample
            self._warn("zeros", f"fmi2DoStep at t = {t:g} s: every input is 0 (the plant's outputs not yet "
                       "propagated); the step keeps the trim voltages and the estimator waits for a sample")
            self.prev = [v[self.V_ix].copy(), self.prev[0]]
            return ""
        saved = (self.run_state, set(self.warned), float(v[self.health_ix]))   # a refused step changes nothing

        def refuse(msg, health=None):
            self.run_state, self.warned = saved[0], saved[1]
            v[self.health_ix] = saved[2] if health is None else health
            if health is not None:
                self.blame = -1
            return msg
        self._find_timing(held)
        compensate = self.flags["compensate_feedthrough"]
        T, G = des[self.timing][compensate]
        V = T * v[self.cmd_ix] + G @ v[self.in_ix]
        xi = innov = None
        if self.nx:
            xi, innov = self._estimate(des["est"], compensate)
            if not np.all(np.isfinite(xi)):
                return refuse("the estimate is not finite (a sensor signal or V_held is not finite)")
            bound = self.data["estimate_bound"]
            out = np.flatnonzero(np.abs(xi) > bound)
            if out.size:
                i = int(out[0])
                return refuse(f"the estimate has left the physical range: |x^[{i}]| = {abs(xi[i]):.4g} > {bound[i]:.4g} "
                        f"({'roll rate - P_d [rad/s]' if i == 0 else 'modal state'}); the loop has failed (health = 2); "
                        "likely causes: sensor or voltage connections wired wrong, a master ordering this "
                        "controller does not know, a plant that is not its truth plant, a failed sensor", 2.0)
            V = V + des[self.timing]["v0"] - des[self.timing]["K_est"] @ xi
        peak = float(np.abs(V).max())
        if not math.isfinite(peak):
            return refuse("the voltage is not finite")
        sat = peak > self.V_limit
        self.prev = [np.clip(V, -self.V_limit, self.V_limit) if sat else V, self.prev[0]]
        v[self.V_ix] = self.prev[0]
        v[self.sat_ix] = float(sat)
        v[self.nsat_ix] += float(sat)
        if xi is not None:
            self.xhat, self.first = xi, np.array(0.0)
            v[self.est_ix] = xi[0] + self.P_design
        self.restarted = False
        self._monitor(innov, des["S_inv"], des.get("S_diag"), sat)
        return ""

    def _dropped_names(self):
        return ", ".join(n for j, n in enumerate(self.table_names) if j < 32 and (self.drop >> j) & 1)

    def _active(self):
        return sum(1 for j in range(self.m_ix.size) if not (j < 32 and (self.drop >> j) & 1))

    def _gross_error(self, wv, nis):
        """The per-step test (docs/faults.md, "Fault tolerance"; gross_error in the native runtime):
        Baarda's w-test t_j = w_j^2 / (S^-1)_jj, w = S^-1 nu: the largest t_j jumping from within
        nis_limits[0] at the last step to above nis_limits[1] at a step where the others' NIS,
        nu' S^-1 nu - t_j, is within nis_limits[0] per sensor, and the same sensor's largest and above
        nis_limits[1] PERSIST_STEPS steps running, is isolated, with the estimate of those steps
        replayed without it; a jump with the others out too is more than one fault (health 2).  Not
        in the first window (the filter's settling)."""
        na = self._active()
        n_win = max(1, int(round(float(self.data["health_window"][0]) / self.h_run)))
        lim = self.data["nis_limits"]
        S_diag = self._des["S_diag"]
        tj = wv * wv * S_diag
        t = np.where(np.array([not (j < 32 and (self.drop >> j) & 1) for j in range(wv.size)]), tj, -1.0)
        best = int(np.argmax(t))
        tb = float(t[best])
        before = float(self.tprev[best])
        self.tprev = tj.copy()
        if self.steps + 1 < n_win or na < 2:
            return
        if self.sus[1] != best + 1 and tb > lim[1] and before <= lim[0] and nis - tb > lim[0] * (na - 1.0):
            # an abrupt jump that no one sensor explains (the others' NIS without the worst is out
            # too): more than one sensor fault at once, or a cause common to them
            self._flag(2, "multi", f"t = {self.time:g} s: the innovations jumped at one step, sensor "
                       f"{self.table_names[best]}'s to {tb:.3g} times its predicted variance and the other sensors' to "
                       f"{(nis - tb) / (na - 1.0):.3g} (limit {lim[0]:g}): more than one sensor has failed, or a cause "
                       "common to them (a voltage, the plant); no sensor is isolated: the loop has failed")
            self.sus = [0, 0]
            return
        if self.sus[1] == best + 1 and tb > lim[1]:
            pass
        elif tb > lim[1] and before <= lim[0] and nis - tb <= lim[0] * (na - 1.0):
            self.sus = [0, best + 1]
            self.snap = self._xp.copy()
        else:
            self.sus = [0, 0]
            return
        k = self.sus[0]
        nm = self.m_ix.size
        self.susbuf[k, :nm] = self._ys
        self.susbuf[k, nm:] = self._du
        self.sus[0] += 1
        if self.sus[0] >= self.PERSIST_STEPS:
            self._isolate(best, f"its innovation above {lim[1]:g} times its predicted variance in {self.PERSIST_STEPS} "
                                f"steps running (w-test; {tb:.3g} at the last), the other sensors' within {lim[0]:g} "
                                "at the first", replay=self.PERSIST_STEPS)
            self.sus = [0, 0]

    def _isolate(self, j, why, replay=0):
        """Fault isolation found sensor j faulty: drop it from the estimator and re-design the
        filter on the others (health = 1), or, where that is not allowed (a second fault, or a
        sensor without which a design mode is unobservable), health 2 naming it.  True if dropped."""
        t = self.time
        name = self.table_names[j]
        if j >= 32 or (self.drop >> j) & 1:
            return False
        if self._active() + self.MAX_DROPPED <= self.m_ix.size:
            self._flag(2, "second-fault", f"t = {t:g} s: a second sensor fault: sensor {name} ({why}), after sensor "
                       f"{self._dropped_names()} was dropped; it is not dropped (the controller tolerates one sensor "
                       "fault): the loop has failed")
            return False
        if self.data["drop_blind"][j] != 0.0:
            self._flag(2, "blind-drop", f"t = {t:g} s: sensor {name} is isolated as faulty ({why}), but without it a "
                       "design mode is unobservable (the build's drop test, docs/faults.md): it is not dropped; the "
                       "loop has failed")
            return False
        drop = self.drop | (1 << j)
        est = self._filter_without(drop)
        if est is None:
            self._flag(2, "blind-drop", f"t = {t:g} s: sensor {name} is isolated as faulty ({why}), but the filter "
                       "without it has no steady design (the Riccati equation did not converge): it is not dropped; "
                       "the loop has failed")
            return False
        self.designs[self.h_run][("drop", drop)] = {"est": est, "S_inv": est["S_inv"], "S_diag": est["S_diag"]}
        self.drop = drop
        self.values[self.dropped_ix] = float(drop)
        self.values[self.health_ix] = max(1.0, float(self.values[self.health_ix]))   # a drop never lowers health
        if replay:
            # the estimate of the filter without the sensor over the suspect steps: from the first
            # one's prior, the steps' samples again through the re-designed filter
            nm = self.m_ix.size
            x = self.xhat
            for k in range(replay):
                ys, dv = self.susbuf[k, :nm], self.susbuf[k, nm:]
                xp = self.snap.copy() if k == 0 else est["est_Phi"] @ x + est["est_Gamma"] @ dv
                x = xp + est["est_L"] @ (ys - est["est_C"] @ xp)
            if np.all(np.isfinite(x)):
                self.xhat = x
                self.values[self.est_ix] = x[0] + self.P_design
        self.sus = [0, 0]
        self.restarted = True
        self.warned.add("isolated")
        self.window = [0.0, 0, 0]
        self.cand = [0, 0]
        self.wsum = np.zeros(self.m_ix.size)
        self.psum = np.zeros(self.pair_i.size)
        self.pcand = [0, 0]
        self.grow[:3] = 0.0            # the growth test restarts too
        self.grow[4 + self.GROWTH_RUN:] = 0.0
        self.log(f"{self.instance_name}: t = {t:g} s: sensor {name} isolated as faulty ({why}): dropped from the "
                 f"estimator, the filter re-designed on the other {self._active()} sensors; the loop flies on them "
                 f"(health = {int(self.values[self.health_ix])})", Fmi2Status.warning)
        return True

    def _active_mask(self):
        return np.array([not (j < 32 and (self.drop >> j) & 1) for j in range(self.m_ix.size)])

    def _pair_step(self, wv, S_inv):
        """The pair test's statistic of this step (pair_step in the native runtime): Baarda's w-test
        along e_i - e_j for each pair of active sensors, added to the window's psum."""
        i, j = self.pair_i, self.pair_j
        den = S_inv[i, i] + S_inv[j, j] - 2.0 * S_inv[i, j]
        act = self._active_mask()
        ok = act[i] & act[j] & (den > 0.0)
        d = wv[i] - wv[j]
        self.psum = np.where(ok, self.psum + d * d / np.where(ok, den, 1.0), self.psum)

    def _pair_window(self, nwin, na, lim):
        """The window's pair test (pair_window in the native runtime says why): the pair whose
        connections look swapped, flagged (health 1) after ISOLATE_WINDOWS windows running."""
        act = self._active_mask()
        single = max([0.0] + [float(self.wsum[j]) for j in range(self.m_ix.size) if act[j]])
        ok = act[self.pair_i] & act[self.pair_j]
        best = None
        for p in range(self.pair_i.size):
            if ok[p] and (best is None or self.psum[p] > self.psum[best]):
                best = p
        if best is None or na < 3:
            self.pcand = [0, 0]
            return
        own = float(self.psum[best]) / nwin
        rest = (self.window[0] - float(self.psum[best])) / (nwin * (na - 1.0))
        if not (own > lim[0] and rest <= lim[0] and float(self.psum[best]) > single):
            self.pcand = [0, 0]
            return
        self.pcand = [self.pcand[0], self.pcand[1] + 1] if self.pcand[0] == best + 1 else [best + 1, 1]
        if self.pcand[1] < self.ISOLATE_WINDOWS:
            return
        a, b = self.table_names[int(self.pair_i[best])], self.table_names[int(self.pair_j[best])]
        self._flag(1, "pair", f"t = {self.time:g} s: sensors {a} and {b}: opposite innovations, {own:.3g} times "
                   f"their variance along their difference over {nwin} steps (one sensor's at most "
                   f"{single / nwin:.3g}, the others' {rest:.3g}, limit {lim[0]:g}): connections swapped?")

    def _growth(self, nis_k, t_j):
        """The growth test of this step (growth in C): the step's NIS and w-tests t_j added to the
        half-window's sums; at the half-window's end the others' NIS a sensor and step (the sensor of
        the largest w-test left out) judged against the last half-windows'."""
        na = self._active()
        if self.restarted or na < 2:
            return
        g, K = self.grow, self.GROWTH_RUN
        hs = g[4 + K:]
        n_win = max(1, int(round(float(self.data["health_window"][0]) / self.h_run)))
        n_half = max(1, n_win // 2)
        g[0] += nis_k
        g[1] += 1.0
        hs += t_j
        if g[1] < n_half:
            return
        best = self._largest_active(hs)
        mean = (g[0] - hs[best]) / (g[1] * (na - 1.0))
        g[0] = g[1] = 0.0
        hs[:] = 0.0
        g[3:3 + K] = g[4:4 + K].copy()
        g[3 + K] = mean
        x = g[3:4 + K]
        each = math.exp(2.0 * self.GROWTH_SIGMA * n_half * self.h_run)
        if self.steps + 1 <= n_win or not (x[K - 1] >= self.GROWTH_FLOOR and mean >= each * x[K - 1]):
            g[2] = 0.0
            return
        g[2] += 1.0
        if g[2] >= K and mean >= self.GROWTH_TOTAL * x[0]:
            self._flag(1, "growth", f"t = {self.time:g} s: the innovations grew in each of the last {K} half-windows "
                       f"of {n_half * self.h_run:g} s, each at least {each:.3g} times the one before, "
                       f"{mean / x[0]:.3g} times in all (limit {self.GROWTH_TOTAL:g}; NIS {x[0]:.3g} -> {mean:.3g} "
                       f"a sensor and step, sensor {self.table_names[best]}'s left out): the loop diverges")

    def _monitor(self, innov, S_inv, S_diag, sat):
        """The windowed checks of the module docstring."""
        nis_k = 0.0
        if innov is not None and S_inv is not None:
            wv = S_inv @ innov
            nis_k = float(innov @ wv)
            if S_diag is not None:
                self.wsum = self.wsum + wv * wv * S_diag
                self._pair_step(wv, S_inv)
                self._gross_error(wv, nis_k)
        # a sensor with noise that repeats its value exactly, either while the filter's prediction
        # of it (y - innovation) moved by more than its noise std at a sample (a live sensor would
        # have moved), or while at least half of the other live sensors (one at least) moved at
        # this step by more than FROZEN_OTHERS of their noise std at a sample: the plant's noise is
        # there, and a live sensor with noise does not repeat a value (the steady roll, where the
        # prediction is still).  A converged, noise-free loop repeats every value with the
        # prediction still, and its last changes are round-off, far below the noise: neither holds
        # (the native runtime, the same test; docs/model.md "Health").
        m = self.values[self.m_ix]
        live = self.noisy & (innov is not None) & ~np.array([j < 32 and bool((self.drop >> j) & 1)
                                                               for j in range(m.size)])
        d = self.data
        sd = np.sqrt(d["sample_noise_density"] ** 2 / (2.0 * self.h_run) + d["sample_noise_std"] ** 2) \
            if innov is not None else np.zeros(m.size)
        n_moving = int(np.count_nonzero(live & (np.abs(m - self.last_m) > self.FROZEN_OTHERS * sd)))
        others = int(np.count_nonzero(live)) - 1
        same = (m == self.last_m) & live
        nu = innov if innov is not None else np.zeros(m.size)
        self.repeats = np.where(same, self.repeats + 1, 0)
        self.moved = np.where(same, np.maximum(self.moved, np.abs(nu - self.innov0)), 0.0)
        self.innov0 = np.where(same, self.innov0, np.where(live, nu, 0.0))
        self.last_m = m.copy()
        long_enough = (self.repeats >= self.FROZEN_STEPS) & (self.repeats * self.h_run >= self.FROZEN_S)
        for j in (int(k) for k in np.flatnonzero(long_enough & live)):
            if self.moved[j] > sd[j]:
                why = (f"it has repeated the same value for {int(self.repeats[j])} steps while the filter's "
                       f"prediction of it moved by {float(self.moved[j]):.3g}, its noise std at a sample "
                       f"{float(sd[j]):.3g}: frozen")
            elif n_moving >= 1 and 2 * n_moving >= others:      # j repeats: not among the moving
                why = (f"it has repeated the same value for {int(self.repeats[j])} steps while {n_moving} of the "
                       f"{others} other live sensors moved by more than {self.FROZEN_OTHERS:g} of their noise std "
                       f"at this step (its own noise std at a sample {float(sd[j]):.3g}): frozen")
            else:
                continue
            if not self._isolate(j, why):
                self._flag(1, "frozen", f"sensor {self.table_names[j]}: {why}")
        if innov is not None and S_inv is not None and S_diag is not None:
            self._growth(nis_k, wv * wv * S_diag)
        w = self.window
        if not self.restarted:         # a window restarted by a drop at this step starts after it
            w[0] += nis_k
            w[1] += 1
            w[2] += int(sat)
        n_win = max(1, int(round(float(self.data["health_window"][0]) / self.h_run)))
        if w[1] >= n_win:
            na = self._active()
            nis = w[0] / (w[1] * max(1, na))
            if self.nx:
                self.values[self.nis_ix] = nis
            lim = self.data["nis_limits"]
            # the first window is the filter's settling from its first prior (an unknown start of
            # the wing gives innovations far above the steady prediction): reported, not judged
            settling = self.steps + 1 <= w[1]
            isolated = False
            # the window's test (docs/faults.md, "Fault tolerance"; the native runtime says why): the
            # sensor j that best explains the window as one sensor's fault, the largest own w-test over
            # the window (sum w_j^2 / (S^-1)_jj per step; equivalently the least NIS of the others, sum
            # (nu' S^-1 nu - w_j^2 / (S^-1)_jj), exactly), is the candidate when its own is above
            # nis_limits[0] and the others' NIS per step and sensor within it; the same candidate
            # ISOLATE_WINDOWS windows running is isolated
            if not settling and self.est_kind in ("kalman", "modal") and self.nx and na >= 2:
                best = self._window_best()
                e, o = (w[0] - float(self.wsum[best])) / (w[1] * (na - 1.0)), float(self.wsum[best]) / w[1]
                cands = [(best, e, o)] if o > lim[0] and e <= lim[0] else []
                if len(cands) == 1 and self.cand[0] == cands[0][0] + 1:
                    self.cand[1] += 1
                else:
                    self.cand = [cands[0][0] + 1, 1] if len(cands) == 1 else [0, 0]
                if len(cands) == 1 and self.cand[1] >= self.ISOLATE_WINDOWS:
                    j, rest, own = cands[0]
                    isolated = self._isolate(j, f"its innovations {own:.3g} times their predicted variance over the "
                                                f"last {w[1]} steps (w-test), those of the other sensors {rest:.3g} "
                                                f"(limit {lim[0]:g})")
                    if isolated and self.blame == j + 1:
                        self._revoke(f"the other sensors' NIS within {lim[0]:g} in each of the {self.ISOLATE_WINDOWS} "
                                     f"windows that isolated it ({rest:.3g} in the last)")
            elif not settling:
                self.cand = [0, 0]
            if not settling and not isolated and self.est_kind in ("kalman", "modal") and self.nx:
                self._pair_window(w[1], na, lim)
            w = self.window
            # a sensor on trial in the per-step test (a run of suspect steps under way) is left out of
            # the window's judgement: the others' NIS judges it, the sensor its run
            trial = self.sus[1] - 1 if self.sus[0] > 0 and na >= 2 else None
            judged = (w[0] - float(self.wsum[trial])) / (w[1] * (na - 1.0)) if trial is not None else nis
            if settling or isolated:
                pass
            elif S_inv is not None and judged > lim[1]:
                self._window_verdict(2, "nis2", self._window_best(trial), f"t = {self.time:g} s: the innovations are "
                                     f"{judged:.3g} times their predicted variance over the last {w[1]} steps (limit "
                                     f"{lim[1]:g}): the loop has failed")
            elif S_inv is not None and judged > lim[0]:
                self._window_verdict(1, "nis1", self._window_best(trial), f"t = {self.time:g} s: the innovations are "
                                     f"{judged:.3g} times their predicted variance over the last {w[1]} steps (limit "
                                     f"{lim[0]:g})")
            if w[2] > self.SATURATED_SHARE * w[1]:
                self._flag(1, "sat", f"t = {self.time:g} s: the voltage was clipped in {w[2]} of the last {w[1]} steps")
            # the blamed sensor dropped by another test (the per-step test, the frozen-sensor check): the
            # first window judged after the drop, on the other sensors, is the evidence (_revoke)
            if not settling and not isolated and self.blame > 0:
                b = self.blame - 1
                dropped = b < 32 and bool((self.drop >> b) & 1)
                if dropped and S_inv is not None and judged <= lim[0]:
                    self._revoke(f"the other sensors' NIS {judged:.3g} over the {w[1]} steps since (limit {lim[0]:g})")
                elif dropped:
                    self.blame = -1
            self.nis_last = nis
            self.window = [0.0, 0, 0]
            self.wsum = np.zeros(self.m_ix.size)
            self.psum = np.zeros(self.pair_i.size)

    def update_outputs(self):
        pass            # the outputs change only in fmi2DoStep (sampled law)

    # the run's state beyond the estimate as one vector, saved with the FMU state
    @property
    def run_state(self):
        return np.concatenate([[self.h_run, self.TIMINGS.index(self.timing), float(self.timing_found),
                                self.votes["gauss-seidel"], self.votes["jacobi"], self.unmatched, *self.window,
                                self.nis_last, self.steps, self.still, self.drop, *self.cand, *self.sus, self.blame, *self.pcand],
                               self.prev[0], self.prev[1], self.last_held, self.last_m, self.repeats, self.innov0,
                               self.moved, self.wsum, self.snap, self.susbuf.ravel(), self.tprev, self.psum,
                               self.grow])

    @run_state.setter
    def run_state(self, x):
        x = np.asarray(x, dtype=float)
        ne, nm = self.V_ix.size, self.m_ix.size
        self.h_run, self.timing = float(x[0]), self.TIMINGS[int(x[1])]
        self.timing_found = bool(x[2])
        self.votes = {"gauss-seidel": int(x[3]), "jacobi": int(x[4])}
        self.unmatched = int(x[5])
        self.window = [float(x[6]), int(x[7]), int(x[8])]
        self.nis_last = float(x[9])
        self.steps = int(x[10])
        self.still = int(x[11])
        self.drop = int(x[12])
        self.cand = [int(x[13]), int(x[14])]
        self.sus = [int(x[15]), int(x[16])]
        self.blame = int(x[17])
        self.pcand = [int(x[18]), int(x[19])]
        o = 20
        self.prev = [x[o:o + ne].copy(), x[o + ne:o + 2 * ne].copy()]
        self.last_held = x[o + 2 * ne:o + 3 * ne].copy()
        o += 3 * ne
        self.last_m = x[o:o + nm].copy()
        self.repeats = x[o + nm:o + 2 * nm].astype(int)
        self.innov0 = x[o + 2 * nm:o + 3 * nm].copy()
        self.moved = x[o + 3 * nm:o + 4 * nm].copy()
        self.wsum = x[o + 4 * nm:o + 5 * nm].copy()
        o += 5 * nm
        self.snap = x[o:o + self.nx].copy()
        self.susbuf = x[o + self.nx:o + self.nx + self.susbuf.size].reshape(self.susbuf.shape).copy()
        o += self.nx + self.susbuf.size
        self.tprev = x[o:o + nm].copy()
        o += nm
        self.psum = x[o:o + self.psum.size].copy()
        o += self.psum.size
        self.grow = x[o:o + self.grow.size].copy()
