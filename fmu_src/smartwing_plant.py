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

Flight envelope (docs/model.md, "Flight envelope"; n_terms P = 5): every array above is
affine in the flight basis of the inputs mach and altitude (held over a step like V),

    X(mach, z) = X_0 + sum_k>=1 (phi_k - 1) X_k  (X_0: the reference condition's arrays),
    phi = [1, theta_K / theta_K,ref, theta_C / theta_C,ref, theta_a / theta_a,ref, U_ref / U],
    theta_K = 2 q / beta,  theta_C = 2 q (M^2 - 2) / (beta^3 U),  theta_a = 2 q / (beta U),

q = rho U^2 / 2 and U = M a from the 1976 standard atmosphere at the geometric altitude z.
The arrays and (Phi, Gamma) are computed again whenever the held condition changes (cached
per h and condition); a condition outside the envelope is refused with a message naming
the input.  P = 1: the arrays as they are.  A condition that changes every step (a flight
path) is stepped with (Phi, Gamma) interpolated between exact anchors on the path's line
(FlightPath below; the native runtime's path_step, the same rules and constants): held
conditions and jumps stay exact.

Data: resources/plant.npz (A, B, c, V_trim, C_out, D_out, y0, x0_map, x0_offset, each as P
stacked blocks, roll_rate_design, n_terms, envelope, flight_reference) and
resources/variables.json.  Runtime: standard library, numpy, pythonfmu.
"""

import importlib.util
import sys
from pathlib import Path

import math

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


# the flight path (smartwing_plant.c, path_step: the same constants and rules)
TOL = 5e-4                   # the interpolation's error bound, relative to each row's one-step change
MACH_SCALE = 5000.0          # m of altitude per unit Mach in the path's plane
SEG0, SEG_MIN, SEG_MAX = 50.0, 50.0 / 64, 50.0 * 64
OFF_LINE = 1e-4
JUMP = 0.0625                # a change longer than JUMP of the segment is a jump (exact)


def segment_estimate(Ea, Eb, Ec, l1, l2):
    """The interpolation error's estimate on [b, c]: l2^2 / 8 |E''| with E'' the divided
    second difference through a, b, c, row by row relative to |(E_b - [I 0])_i|_1."""
    N = Eb.shape[0]
    d = np.abs((Ec - Eb) / l2 - (Eb - Ea) / l1).sum(axis=1) * (l2 * l2 / (4.0 * (l1 + l2)))
    R = np.abs(Eb - np.eye(N, Eb.shape[1])).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(d > 0.0, d / R, 0.0)
    return float(q.max()) if q.size else 0.0


class FlightPath:
    """The anchors of a flight path (smartwing_plant.c, path_step): b (behind), c (ahead),
    a (the one before b, for the estimate), each (point (mach, z), E[:N])."""

    def __init__(self, plant, h, Phi, Gamma):
        self.plant, self.h, self.seg, self.est = plant, h, SEG0, None
        self.b = (plant.condition, np.hstack([Phi, Gamma]))
        self.a = self.c = None

    def place_c(self, dirn, l):
        """c at b + l dir inside the envelope (False: b is on the edge along dir)."""
        (m_lo, m_hi, z_lo, z_hi), (bm, bz) = self.plant.envelope, self.b[0]
        if dirn[0] > 0 and bm + l * dirn[0] / MACH_SCALE > m_hi:
            l = (m_hi - bm) * MACH_SCALE / dirn[0]
        if dirn[0] < 0 and bm + l * dirn[0] / MACH_SCALE < m_lo:
            l = (m_lo - bm) * MACH_SCALE / dirn[0]
        if dirn[1] > 0 and bz + l * dirn[1] > z_hi:
            l = (z_hi - bz) / dirn[1]
        if dirn[1] < 0 and bz + l * dirn[1] < z_lo:
            l = (z_lo - bz) / dirn[1]
        if not l > 0:
            return False
        mach = min(max(bm + l * dirn[0] / MACH_SCALE, m_lo), m_hi)
        z = min(max(bz + l * dirn[1], z_lo), z_hi)
        self.c = ((mach, z), self.plant.zoh_at(mach, z, self.h))
        self.D = self.c[1] - self.b[1]       # (the native runtime keeps its nonzero columns only)
        return True

    def position(self, r):
        """(s, distance from the line b-c, |c - b|) of the scaled point r."""
        (bm, bz), (cm, cz) = self.b[0], self.c[0]
        bx = MACH_SCALE * bm
        cx, cz, px, pz = MACH_SCALE * cm - bx, cz - bz, r[0] - bx, r[1] - bz
        l2 = cx * cx + cz * cz
        ln = math.sqrt(l2)
        if not l2 > 0:
            return math.inf, math.inf, ln
        return (px * cx + pz * cz) / l2, abs(px * cz - pz * cx) / ln, ln

    def step(self, dirn):
        """E[:N] at the plant's condition, interpolated, or None (an exact step instead)."""
        plant = self.plant
        mach, z = plant.condition
        r = (MACH_SCALE * mach, z)
        if self.c is None and not self.place_c(dirn, self.seg):
            return None
        tries = 0
        while True:
            s, off, ln = self.position(r)
            if not off <= OFF_LINE * ln or not s >= 0.0 or tries > 1:
                return None
            if s <= 1.0:
                break
            l1 = ln                          # past c: a <- b, b <- c, the next c
            self.a, self.b, self.c = self.b, self.c, None
            if not self.place_c(dirn, self.seg):
                return None
            s, off, ln = self.position(r)
            est = segment_estimate(self.a[1], self.b[1], self.c[1], l1, ln)
            while est > 0.5 * TOL and self.seg > SEG_MIN:
                self.seg *= 0.5
                if not self.place_c(dirn, self.seg):
                    return None
                s, off, ln = self.position(r)
                est = segment_estimate(self.a[1], self.b[1], self.c[1], l1, ln)
            self.est = est
            if 4.0 * est <= 0.5 * TOL and 2.0 * self.seg <= SEG_MAX:
                self.seg *= 2.0
            tries += 1
        return s


class SmartwingPlant(_common.TableSlave):
    """Reduced smart-wing plant (module docstring)."""

    description = "smartwing-fmu: reduced piezo-actuated aeroelastic wing (roll + nonorthogonal modes)"
    author = "smartwing-fmu"
    hidden_state = ("x",)        # the inputs (V) are registered values, saved with them
    CACHE = 8

    TERMS = ("A", "B", "c", "V_trim", "C_out", "D_out", "y0", "x0_map", "x0_offset")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = _common.load_data(self.resources, "plant.npz")
        self.P = int(d["n_terms"][0]) if "n_terms" in d else 1
        if self.P not in (1, 5):
            raise ValueError(f"plant data: n_terms = {self.P}, 1 or 5 expected")
        # the terms, (P, rows[, cols]) each
        self.terms = {k: np.asarray(d[k], dtype=float).reshape((self.P, -1) + np.shape(d[k])[1:]) for k in self.TERMS}
        self.envelope = np.asarray(d["envelope"], dtype=float) if self.P > 1 else None
        self.reference = np.asarray(d["flight_reference"], dtype=float) if self.P > 1 else None
        self.condition = None
        self._assemble_terms(np.ones(1))
        self.P_d = float(d["roll_rate_design"])
        self.N, self.ne = self.B.shape
        self.n = (self.x0_map.shape[1] - 2) // 2
        names = [v["name"] for v in self.table]
        self.flight_ix = [names.index(k) for k in ("mach", "altitude")] if self.P > 1 else []
        self.in_ix = np.array([i for i, v in enumerate(self.table) if v["causality"] == "input"
                               and i not in self.flight_ix])
        self.p_x0 = np.array([names.index(k) for k in ["roll_angle_0", "roll_rate_0"] +
                              [f"chi_0[{i + 1}]" for i in range(self.n)] +
                              [f"chi_dot_0[{i + 1}]" for i in range(self.n)]], dtype=int)
        self.x = np.zeros(self.N)
        self._u = np.ones(self.ne + 1)       # [dV; 1], reused every step
        self._xn = np.zeros(self.N)
        self._cache = {}
        self._path = None            # FlightPath: the anchors of a condition changing every step
        self._prev = None            # the previous step's condition, and whether it changed it
        self._prev_changed = False
        self.last_s = None           # the last step's interpolation weight (None: the exact ZOH)
        self.index_ix = names.index("sample_index")
        self.y_ix = np.array([i for i in self.output_ix if names[i] != "sample_index"], dtype=int)

    def _assemble_terms(self, phi):
        for k, X in self.terms.items():
            setattr(self, k, np.tensordot(phi, X[:phi.size], axes=1) if self.P > 1 else X[0].copy())
        self.B_aug = np.column_stack([self.B, self.c])

    def flight_error(self):
        """The message naming an input outside the envelope, or None."""
        if self.P == 1:
            return None
        (m_lo, m_hi, z_lo, z_hi), (mach, z) = self.envelope, self.values[self.flight_ix]
        if not m_lo <= mach <= m_hi:
            return f"input mach = {mach:g} is outside the envelope [{m_lo:g}, {m_hi:g}] of this plant FMU"
        if not z_lo <= z <= z_hi:
            return f"input altitude = {z:g} m is outside the envelope [{z_lo:g}, {z_hi:g}] m of this plant FMU"
        return None

    def _assemble(self):
        """The arrays at the inputs' flight condition, when it changed (inside the envelope)."""
        if self.P == 1 or self.flight_error() is not None:
            return
        mach, z = (float(v) for v in self.values[self.flight_ix])
        if self.condition == (mach, z):
            return
        self._assemble_terms(self._phi(mach, z))
        self.condition = (mach, z)

    def _phi(self, mach, z):
        """The flight basis at (mach, z), phi_k - 1 for k >= 1."""
        rho, a = _common.atmosphere(z)
        U = mach * a
        q, beta = 0.5 * rho * U * U, math.sqrt(mach * mach - 1.0)
        r = self.reference
        phi = np.array([1.0, 2 * q / beta / r[0],
                        2 * q * (mach * mach - 2) / (beta ** 3 * U) / r[1] if r[1] != 0 else 0.0,
                        2 * q / (beta * U) / r[2], r[3] / U])
        phi[1:] -= 1.0
        return phi

    def zoh_at(self, mach, z, h):
        """The exact E[:N] = [Phi Gamma] at (mach, z) for step h (the cache untouched)."""
        phi = self._phi(mach, z)
        A = np.tensordot(phi, self.terms["A"], axes=1)
        B_aug = np.column_stack([np.tensordot(phi, self.terms["B"], axes=1), np.tensordot(phi, self.terms["c"], axes=1)])
        return np.hstack(_common.zoh(A, B_aug, h))

    def reset_state(self):
        self._path, self._prev, self._prev_changed = None, None, False
        self._assemble()
        self.x = self.x0_map @ self.values[self.p_x0] + self.x0_offset
        self._latch()
        self.values[self.index_ix] = 0.0

    def _latch(self):
        dV = self.values[self.in_ix] - self.V_trim
        self.values[self.y_ix] = self.C_out @ self.x + self.D_out @ dV + self.y0

    def _matrices(self, h):
        key = (h, self.condition)
        m = self._cache.get(key)
        if m is None:
            if len(self._cache) >= self.CACHE:
                self._cache.clear()
            m = self._cache[key] = _common.zoh(self.A, self.B_aug, h)
        return m

    def advance(self, t, h):
        bad = self.flight_error()
        if bad is not None:
            return bad
        self._assemble()
        np.subtract(self.values[self.in_ix], self.V_trim, out=self._u[:-1])
        changed, s = False, None
        if self.P > 1:
            prev = self._prev or (-1.0, -1.0)
            mach, z = self.condition
            d = (MACH_SCALE * mach - MACH_SCALE * prev[0], z - prev[1])
            dist = math.sqrt(d[0] * d[0] + d[1] * d[1])
            changed = self.condition != self._prev
            path = self._path
            if changed and self._prev_changed and path is not None and h == path.h and 0.0 < dist <= JUMP * path.seg:
                s = path.step((d[0] / dist, d[1] / dist))
        self.last_s = s
        if s is not None:            # along a path: between the anchors b and c
            w = np.concatenate([self.x, self._u])
            self._xn = path.b[1] @ w + s * (path.D @ w)        # E_b w + s (E_c - E_b) w
        else:                        # exact: the cached ZOH at the condition
            Phi, Gamma = self._matrices(h)
            np.dot(Phi, self.x, out=self._xn)
            self._xn += Gamma @ self._u
            self._path = FlightPath(self, h, Phi, Gamma) if changed else None
        if self.P > 1:
            self._prev, self._prev_changed = self.condition, changed
        self.x, self._xn = self._xn, self.x
        self._latch()                # t_k+1 minus: the new state with the inputs held over the step
        self.values[self.index_ix] += 1.0            # sample_index: the steps behind these outputs

    def update_outputs(self):
        pass                         # latched in advance() and at the end of initialisation
