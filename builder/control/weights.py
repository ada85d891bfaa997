"""The design's weights from [control]: the paper's Q and R, the weight on x added to the
paper's cost (roll rate, the design modes' energy) and the structured factors of the
multi-model synthesis, one per cluster of design modes (docs/model.md, "Robustness against
the flight point")."""

from __future__ import annotations

import numpy as np

from ..config import WingConfig
from ..errors import ModelError
from .reduction import ReducedModel


def weights(cfg: WingConfig, reduced: ReducedModel) -> tuple[np.ndarray, np.ndarray]:
    """Q = diag(q_P, q_v I_n, q_a I_n) on x' = [dP', chi', chi''] and R = r I on dV."""
    c, n = cfg.control, reduced.n_modes
    q = np.concatenate([[c.roll_weight], np.full(n, c.modal_velocity_weight), np.full(n, c.modal_acceleration_weight)])
    return np.diag(q), c.voltage_weight * np.eye(len(reduced.electrode_names))


def state_weight(cfg: WingConfig, reduced: ReducedModel, strict: bool = True) -> np.ndarray:
    """Qx = diag(w_P, w_E |lambda_i|, w_E) on x = [dP, chi, chi'], added to the paper's cost of
    the sampled law: w_P dP^2 (the roll rate itself, which the paper's weight on dP' leaves
    free) and w_E times the design modes' energy |lambda_i| chi_i^2 + chi_i'^2 (|lambda_i| =
    omega_i^2 of the mass-normalised coordinate; a complex pair's two coordinates share it).
    The paper's weights alone are the minimum-energy design: they mirror the flutter pair and
    leave the disk margin at about 0.6 (docs/model.md, "Margins")."""
    c = cfg.control
    w = c.modal_energy_weight * design_mode_factors(c.modal_energy_scale, reduced, "modal_energy_scale", strict=strict)
    return np.diag(np.concatenate([[c.roll_rate_weight], w * np.abs(reduced.eigenvalues), w]))


MODE_CLUSTER_GAP = 1e-3
"""Relative gap |lambda_i - lambda_j| / |lambda_i| below which two design modes form one
cluster (mode_clusters)."""


def mode_clusters(reduced: ReducedModel, gap: float = MODE_CLUSTER_GAP) -> list[list[int]]:
    """The design modes' clusters (0-based indices, in order): the two real coordinates of a
    complex pair, and modes whose eigenvalues lie within `gap` of each other (the two halves'
    twins of the whole wing: 4e-5 to 1.4e-4 apart on the default wing).  Inside a cluster the
    real basis the reduction picks is a convention (a complex eigenvector's phase, a rotation
    of near-twins), so a weight per coordinate would depend on it; one factor per cluster
    does not."""
    lam = np.asarray(reduced.eigenvalues)
    n = lam.size
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i
    for i in range(n):
        for j in range(i + 1, n):
            near = abs(lam[i] - lam[j]) <= gap * max(abs(lam[i]), abs(lam[j]))
            pair = lam[i].imag != 0.0 and abs(lam[i] - np.conj(lam[j])) <= gap * abs(lam[i])
            if near or pair:
                parent[root(j)] = root(i)
    groups: dict = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def design_mode_factors(scale: tuple, reduced: ReducedModel, field: str, lead: int = 0,
                        strict: bool = True) -> np.ndarray:
    """(lead + n,) the [control] factors `field` (module docstring of builder.config.case), all 1
    when none are given; ModelError when their number is not the design model's (a complex
    pair that [reduction] n_modes cuts is completed: one more mode) or when they differ inside
    a cluster of mode_clusters (a weight that would depend on the reduction's basis).
    strict = False (the envelope map's frozen points away from the case's own, where modes
    the case keeps apart may meet): a cluster whose factors differ takes their geometric
    mean instead."""
    n = reduced.n_modes
    if not scale:
        return np.ones(lead + n)
    if len(scale) != lead + n:
        raise ModelError(f"control.{field}: {len(scale)} factors given; the design model has {n} modes, so "
                         f"{lead + n} are required")
    f = np.asarray(scale, dtype=float)
    for g in mode_clusters(reduced):
        vals = f[lead + np.asarray(g)]
        if np.any(vals != vals[0]) and not strict:
            f[lead + np.asarray(g)] = np.exp(np.mean(np.log(vals)))
        elif np.any(vals != vals[0]):
            modes = ", ".join(str(i + 1) for i in g)
            raise ModelError(f"control.{field}: design modes {modes} form one cluster (a complex pair or modes within "
                             f"{MODE_CLUSTER_GAP:g} of each other: their real coordinates are a convention of the "
                             f"reduction), and their factors differ ({', '.join(f'{v:g}' for v in vals)}); give them "
                             f"one factor")
    return f
