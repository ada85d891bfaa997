"""smartwing plant FMU: the reduced aeroelastic wing of one case, stepped exactly.

State x = [phi, dP, chi (n), chi' (n), z] (z: the sensors' low-pass states), input V (ne
electrode voltages) and the sensor noise, dV = V - V_trim (V_trim = u* p, the trim of the
design roll rate P_d):

    phi'  = dP + P_d                                    roll angle (P = dP + P_d)
    dP'   = -a dP + b . dV                               roll (Section III corrected)
    chi'' = -Lambda chi - C_chi chi' + F_chi dV           retained modes (Eqs 94-98)
    z'    = A_f z + b_f (raw sensor signal + noise)      each sensor's Butterworth low-pass

i.e. x' = A x + B dV + c.  Over a communication step the input is held (zero-order
hold), so the step is exact for any step size h:

    x(t + h) = Phi(h) x(t) + Gamma(h) [dV; 1],   [[Phi, Gamma], [0, I]] = expm([[A, [B c]], [0, 0]] h)

(Phi, Gamma cached per h).  Outputs y = C_out x + D_out u + y0 (u = [dV; noise], table
order of variables.json): roll angle, rate and acceleration, chi, chi', chi'', the right
tip's vertical displacement (trim twist + T chi + R_s dV) and acceleration (T chi'') at the
leading and trailing edges, V_held and the sensor signals.  They are latched
(docs/model.md, "Ports that do not depend on the master's ordering"): computed at the end
of initialisation and then only at the end of each doStep, from the new state and the
inputs held over that step (the left limit at t_k+1); setting V between steps does not
change them.

The start: x0 = x0_map p + x0_offset, p = [roll_angle_0, roll_rate_0, chi_0, chi_dot_0] (each
low-pass at the steady state of its signal).

Data: resources/plant.npz (A, B, c, V_trim, C_out, D_out, y0, x0_map, x0_offset,
roll_rate_design) and
resources/variables.json.  Runtime: standard library, numpy, pythonfmu.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np


def _load_common():
    # A module name of this FMU's own: pythonfmu caches modules by name, and another
    # smartwing FMU (another build) in the same process must not lend us its copy.
    path = Path(__file__).with_name("smartwing_fmu_common.py")
    name = f"_smartwing_common_{__name__}_{abs(hash(str(path.resolve())))}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


_common = _load_common()


class SmartwingPlant(_common.TableSlave):
    """Reduced smart-wing plant (module docstring)."""

    description = "smartwing-fmu: reduced piezo-actuated aeroelastic wing (roll + nonorthogonal modes)"
    author = "smartwing-fmu"
    hidden_state = ("x",)        # the inputs (V) are registered values, saved with them
    CACHE = 8

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = _common.load_data(self.resources, "plant.npz")
        self.A, self.B, self.c = d["A"], d["B"], d["c"]
        self.V_trim, self.C_out, self.D_out, self.y0 = d["V_trim"], d["C_out"], d["D_out"], d["y0"]
        self.P_d = float(d["roll_rate_design"])
        self.x0_map, self.x0_offset = d["x0_map"], d["x0_offset"]
        self.N, self.ne = self.B.shape
        self.n = (self.x0_map.shape[1] - 2) // 2
        names = [v["name"] for v in self.table]
        self.in_ix = np.array([i for i, v in enumerate(self.table) if v["causality"] == "input"])
        self.p_x0 = np.array([names.index(k) for k in ["roll_angle_0", "roll_rate_0"] +
                              [f"chi_0[{i + 1}]" for i in range(self.n)] +
                              [f"chi_dot_0[{i + 1}]" for i in range(self.n)]], dtype=int)
        self.x = np.zeros(self.N)
        self._u = np.ones(self.ne + 1)       # [dV; 1], reused every step
        self._xn = np.zeros(self.N)
        self._cache = {}
        self.B_aug = np.column_stack([self.B, self.c])
        self.index_ix = names.index("sample_index")
        self.y_ix = np.array([i for i in self.output_ix if names[i] != "sample_index"], dtype=int)

    def reset_state(self):
        self.x = self.x0_map @ self.values[self.p_x0] + self.x0_offset
        self._latch()
        self.values[self.index_ix] = 0.0

    def _latch(self):
        dV = self.values[self.in_ix] - self.V_trim
        self.values[self.y_ix] = self.C_out @ self.x + self.D_out @ dV + self.y0

    def _matrices(self, h):
        m = self._cache.get(h)
        if m is None:
            if len(self._cache) >= self.CACHE:
                self._cache.clear()
            m = self._cache[h] = _common.zoh(self.A, self.B_aug, h)
        return m

    def advance(self, t, h):
        Phi, Gamma = self._matrices(h)
        np.subtract(self.values[self.in_ix], self.V_trim, out=self._u[:-1])
        np.dot(Phi, self.x, out=self._xn)
        self._xn += Gamma @ self._u
        self.x, self._xn = self._xn, self.x
        self._latch()                # t_k+1 minus: the new state with the inputs held over the step
        self.values[self.index_ix] += 1.0            # sample_index: the steps behind these outputs

    def update_outputs(self):
        pass                         # latched in advance() and at the end of initialisation
