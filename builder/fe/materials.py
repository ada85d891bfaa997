"""Lamina rotation by the skew angle and poling (paper Eqs 11-16).

A lamina is rotated about the thickness axis z by its skew angle theta: the material
1-axis (draw direction) lies at +theta from the global x axis, measured towards +y.
The rotation is done on the full tensors (C_ijkl, e_kij, eps_ij), which is exactly the
paper's [c_bar] = [T_t]^-1 [c] [T_s], [e_bar] = [e][T_s] (Eqs 15-16) without having to
get the Bond matrices' factors of two right by hand.  For a film poled along z it gives
the twisting constant

    e36 = (e31 - e32) sin(theta) cos(theta),

which is nonzero only when e31 != e32 (drawn film): the reason a +-theta pair twists.
Reversing the poling (poling = "-z") is a 180 degree turn about the 1-axis, which flips
the sign of every e_kI and leaves c and eps unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.library import VOIGT, Material

def _voigt_to_tensor4(c: np.ndarray) -> np.ndarray:
    C = np.zeros((3, 3, 3, 3))
    for I, (i, j) in enumerate(VOIGT):
        for J, (k, l) in enumerate(VOIGT):
            C[i, j, k, l] = C[j, i, k, l] = C[i, j, l, k] = C[j, i, l, k] = c[I, J]
    return C


def _voigt_to_tensor3(e: np.ndarray) -> np.ndarray:
    T = np.zeros((3, 3, 3))
    for I, (i, j) in enumerate(VOIGT):
        T[:, i, j] = T[:, j, i] = e[:, I]
    return T


def rotation_about_z(theta_rad: float) -> np.ndarray:
    """R with x_global = R x_material; material 1-axis at +theta from x towards y."""
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])


def rotate(mat: Material, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(c, e, eps) of ``mat`` expressed in the global axes, x_global = R x_material."""
    C = np.einsum("ia,jb,kc,ld,abcd->ijkl", R, R, R, R, _voigt_to_tensor4(mat.c))
    E3 = np.einsum("ka,ib,jc,abc->kij", R, R, R, _voigt_to_tensor3(mat.e))
    c = np.array([[C[i, j, k, l] for (k, l) in VOIGT] for (i, j) in VOIGT])
    e = np.array([[E3[k, i, j] for (i, j) in VOIGT] for k in range(3)])
    eps = R @ mat.eps @ R.T
    return 0.5 * (c + c.T), e, 0.5 * (eps + eps.T)


def lamina(mat: Material, skew_deg: float, poling: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global (c, e, eps) of a lamina with skew angle [deg] and poling "+z" or "-z"."""
    c, e, eps = rotate(mat, rotation_about_z(math.radians(skew_deg)))
    if poling == "-z":
        e = -e
    return c, e, eps




def layer_tables(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-layer global material tables of a WingConfig, indexed like ``Mesh.element_layer``:
    c (n_layers, 6, 6) [Pa], e (n_layers, 3, 6) [C/m^2], eps (n_layers, 3, 3) [F/m],
    rho (n_layers,) [kg/m^3]."""
    cs, es, epss, rhos = [], [], [], []
    for layer in cfg.layers:
        mat = cfg.materials[layer.material]
        c, e, eps = lamina(mat, layer.skew_deg, layer.poling)
        cs.append(c), es.append(e), epss.append(eps), rhos.append(mat.rho)
    return np.array(cs), np.array(es), np.array(epss), np.array(rhos)
