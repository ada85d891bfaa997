"""Node stations of a case (span rows, thickness planes, electrode rows, electrode
surfaces): shared by the case-file validation (an electrode must select rows of the real
mesh) and by builder.fe.mesh, which builds the mesh on them."""

from __future__ import annotations

import numpy as np

from .case import Electrode, Geometry, Layer, MeshSpec

def span_stations(geometry: Geometry, mesh: MeshSpec) -> np.ndarray:
    """y coordinates [m] of the node rows, increasing."""
    half = np.linspace(0.0, geometry.semi_span, mesh.spanwise + 1)
    if geometry.model == "whole":
        return np.concatenate([-half[:0:-1], half])
    return half


def thickness_stations(layers: tuple[Layer, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(z [m] of the node planes, index of the plane at each layer boundary)."""
    h = sum(l.thickness for l in layers)
    z = [-0.5 * h]
    bounds = [0]
    for layer in layers:
        z0 = z[-1]
        z.extend(z0 + layer.thickness * np.arange(1, layer.divisions + 1) / layer.divisions)
        bounds.append(len(z) - 1)
    return np.asarray(z), np.asarray(bounds)


def electrode_rows(electrode: Electrode, geometry: Geometry, y: np.ndarray) -> np.ndarray:
    """Boolean mask over the span stations ``y`` selected by an electrode."""
    frac = np.abs(y) / geometry.semi_span
    tol = 1e-9
    mask = (frac >= electrode.span[0] - tol) & (frac <= electrode.span[1] + tol)
    if electrode.side == "right":
        mask &= y > tol * geometry.semi_span
    elif electrode.side == "left":
        mask &= y < -tol * geometry.semi_span
    return mask


def surface_plane(surface: str, n_layers: int) -> int | None:
    """Index of the layer boundary (0 = bottom, n_layers = top) named by ``surface``."""
    if surface == "bottom":
        return 0
    if surface == "top":
        return n_layers
    if surface.startswith("interface:"):
        try:
            i = int(surface.split(":", 1)[1])
        except ValueError:
            return None
        return i if 1 <= i < n_layers else None
    return None
