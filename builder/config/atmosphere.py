"""U.S. Standard Atmosphere 1976 (NOAA/NASA/USAF, NOAA-S/T 76-1562), 0 to 86 km.

Seven layers of constant temperature lapse rate in geopotential altitude H; the
geometric altitude z [m] is converted with H = r0 z / (r0 + z), r0 = 6356766 m.  Below
86 km the molecular-weight correction is 1, so T_M = T.

    T = T_b + L_b (H - H_b)
    p = p_b (T_b / T)^(g0 M / (R* L_b))          (L_b != 0)
    p = p_b exp(-g0 M (H - H_b) / (R* T_b))      (L_b == 0)
    rho = p M / (R* T),   a = sqrt(gamma R* T / M)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G0 = 9.80665            # m/s^2
R_STAR = 8.31432        # J/(mol K), the 1976 standard's value
M0 = 0.0289644          # kg/mol
GAMMA = 1.4
R0 = 6356766.0          # m, effective Earth radius for geopotential altitude
Z_MAX = 86000.0         # m, geometric: top of the model's validity here

# (H_b [m geopotential], T_b [K], L_b [K/m], p_b [Pa])
_LAYERS = ((0.0, 288.15, -0.0065, 101325.0),
           (11000.0, 216.65, 0.0, 22632.06),
           (20000.0, 216.65, 0.001, 5474.889),
           (32000.0, 228.65, 0.0028, 868.0187),
           (47000.0, 270.65, 0.0, 110.9063),
           (51000.0, 270.65, -0.0028, 66.93887),
           (71000.0, 214.65, -0.002, 3.956420))


@dataclass(frozen=True)
class AtmosphereState:
    """Air at one altitude: temperature [K], pressure [Pa], density [kg/m^3], speed of sound [m/s]."""

    temperature: float
    pressure: float
    density: float
    speed_of_sound: float


def standard_atmosphere(z: float) -> AtmosphereState:
    """State of the 1976 standard atmosphere at geometric altitude z [m], 0 <= z <= 86 km."""
    if not (0.0 <= z <= Z_MAX):
        raise ValueError(f"altitude: {z!r} m given, the 1976 standard atmosphere covers [0, {Z_MAX:g}] m")
    H = R0 * z / (R0 + z)
    Hb, Tb, Lb, pb = next(layer for layer in reversed(_LAYERS) if H >= layer[0])
    T = Tb + Lb * (H - Hb)
    if Lb == 0.0:
        p = pb * math.exp(-G0 * M0 * (H - Hb) / (R_STAR * Tb))
    else:
        p = pb * (Tb / T) ** (G0 * M0 / (R_STAR * Lb))
    return AtmosphereState(T, p, p * M0 / (R_STAR * T), math.sqrt(GAMMA * R_STAR * T / M0))
