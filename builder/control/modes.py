"""Mode-shape export for ParaView: the mesh, the retained modal shapes and the static
twist at trim, as VTK (.vtu) and XDMF (.xdmf + .h5 is not needed: meshio writes the
XDMF with its data inline in XML) through meshio, plus a PNG of each shape.

Shapes: the columns of the reduction's right basis T (builder.control.reduction: real
nonorthogonal coordinates; a complex pair gives its real and imaginary parts), i.e. the
displacement field per unit modal coordinate chi_i [m / (kg^0.5 m)], and the same
normalised to a largest vertical displacement of 1 (``mode_i_unit``); the static twist
at the trim voltage q_tw [m] (builder.aero.deformed).  Point data are (n_nodes, 3) vectors
(u, v, w) on the undeformed mesh; hex8 corner order is VTK's (builder.fe.mesh).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..aero.aeroelastic import AeroelasticModel, build_aeroelastic
from ..config import WingConfig
from .reduction import ReducedModel, modal_reduction


def shapes(model: AeroelasticModel, red: ReducedModel) -> dict[str, np.ndarray]:
    s = model.structure_undeformed
    out = {}
    for i in range(red.n_modes):
        field = s.nodal(red.right[:, i])
        out[f"mode_{i + 1}"] = field
        out[f"mode_{i + 1}_unit"] = field / np.abs(field[:, 2]).max()
    out["twist_at_trim"] = np.asarray(model.twist_displacement)
    return out


def labels(red: ReducedModel) -> list[str]:
    out = []
    for i, lam in enumerate(red.eigenvalues):
        s = np.sqrt(complex(lam))
        out.append(f"mode {i + 1}: lambda = {lam.real:.4g}{lam.imag:+.4g}j 1/s^2 (|omega| = "
                   f"{abs(s) / (2 * np.pi):.2f} Hz{', complex pair part' if abs(lam.imag) > 0 else ''})")
    return out


def export_modes(cfg: WingConfig, out_dir, progress=print) -> list[Path]:
    """Write <case>_modes.vtu, <case>_modes.xdmf and one PNG per shape; returns the paths."""
    import meshio
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    progress("building the aeroelastic model ...")
    model = build_aeroelastic(cfg)
    red = modal_reduction(model, cfg.reduction.n_modes, cfg.reduction.static_correction)
    mesh = model.structure_undeformed.mesh
    data = shapes(model, red)
    m = meshio.Mesh(np.asarray(mesh.nodes), [("hexahedron", np.asarray(mesh.elements))],
                    point_data=data, cell_data={"layer": [np.asarray(mesh.element_layer)]})
    paths = [out / f"{cfg.name}_modes.vtu", out / f"{cfg.name}_modes.xdmf"]
    m.write(paths[0])
    m.write(paths[1])                              # XDMF + HDF5 heavy data (.h5)
    titles = labels(red) + ["static twist at the trim voltage"]
    keys = [f"mode_{i + 1}_unit" for i in range(red.n_modes)] + ["twist_at_trim"]
    for key, title in zip(keys, titles):
        paths.append(_plot(mesh, data[key], out / f"{cfg.name}_{key.replace('_unit', '')}.png", title,
                           "w / max|w| [-]" if key != "twist_at_trim" else "w [m]"))
    return paths


def _plot(mesh, field: np.ndarray, path: Path, title: str, label: str) -> Path:
    """Vertical displacement of the top surface over the planform."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    nx, ny, nz = mesh.shape
    nx1, ny1 = nx + 1, ny + 1
    top = np.arange(nx1 * ny1) + nx1 * ny1 * nz
    X = mesh.nodes[top, 0].reshape(ny1, nx1)
    Y = mesh.nodes[top, 1].reshape(ny1, nx1)
    W = field[top, 2].reshape(ny1, nx1)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    lim = np.abs(W).max() or 1.0
    pc = ax.pcolormesh(Y, X, W, shading="gouraud", cmap="RdBu_r", vmin=-lim, vmax=lim)
    ax.contour(Y, X, W, levels=9, colors="k", linewidths=0.4)
    ax.set_xlabel("span y [m]")
    ax.set_ylabel("chord x [m] (flow down)")
    ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    fig.colorbar(pc, ax=ax, label=label, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
