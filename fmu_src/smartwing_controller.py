"""smartwing controller FMU: the reciprocal state-space (RSS) LQR, u = -K x'.

Inputs: the roll-rate command P_cmd, the measured state derivative
m = [dP/dt, chi' (n), chi'' (n)] and the voltages V_held that the plant computed them
with (all plant outputs of the same names).  Output: the electrode voltages V (ne),
computed in fmi2DoStep from the inputs at the start of the step and held over it (a
sampled law; no direct feedthrough at the FMI level, so no algebraic loop between the
FMUs):

    V = V_trim(P_cmd) - K x',   V_trim(P_cmd) = P_cmd (u* p / P_d)     (paper Eq 120, ERRATA 11)

The acceleration loop.  The plant's accelerations depend directly on V, and a
conformant master (no fmi2GetReal after fmi2SetReal without a step) reads them after the
plant's step, computed with the voltages held over that step, V_held:
m = x'(x, V_held).  The controller knows that feedthrough (B, the plant's input matrix
of x'), so it uses x' = m + B (V - V_held), which solved for V gives

    (I + K B) V = V_trim(P_cmd) - K m + K B V_held          (compensate_feedthrough = true)

exactly u = -K x'(x, V) at the sampling instants, whatever the master's ordering
(Gauss-Seidel or Jacobi), because V_held comes from the plant itself.  With
compensate_feedthrough = false the law uses m as it is: with a Gauss-Seidel master the
map V_held -> V is then -K B, a one-step-delayed algebraic loop that is stable only
when the sampled loop is (the builder reports the condition, rho(K B) < 1 for small
steps, and the spectral radius at the configured step).

Data: resources/controller.npz (K, B, W = (I + K B)^-1, trim_per_rate) and
resources/variables.json.  Runtime: standard library, numpy, pythonfmu.
"""

import importlib.util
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
    hidden_state = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = _common.load_data(self.resources, "controller.npz")
        self.K, self.Bm, self.W, self.trim_per_rate = d["K"], d["B"], d["W"], d["trim_per_rate"]
        self.KB = self.K @ self.Bm
        names = [v["name"] for v in self.table]
        ne = self.K.shape[0]
        self.m_ix = np.array([i for i, v in enumerate(self.table) if v["causality"] == "input"
                              and v["name"] != "roll_rate_command" and not v["name"].startswith("V_held")], dtype=int)
        self.held_ix = np.array([names.index(f"V_held[{i + 1}]") for i in range(ne)], dtype=int)
        self.cmd_ix = names.index("roll_rate_command")
        self.reset_state()

    def reset_state(self):
        # Before the first step the output is the trim of the commanded rate.
        self.values[self.output_ix] = self.trim_per_rate * self.values[self.cmd_ix]

    def advance(self, t, h):
        u = self.trim_per_rate * self.values[self.cmd_ix] - self.K @ self.values[self.m_ix]
        if self.flags["compensate_feedthrough"]:
            u += self.KB @ self.values[self.held_ix]
            self.values[self.output_ix] = self.W @ u
        else:
            self.values[self.output_ix] = u

    def update_outputs(self):
        pass            # the outputs change only in fmi2DoStep (sampled law)
