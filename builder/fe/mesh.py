"""Structured hexahedral mesh of the plate wing.

Node numbering: node (i, j, k) with i along x (chord), j along y (span), k along z
(thickness) has index ``i + nx1 * (j + ny1 * k)`` where nx1, ny1 are the node counts
along x and y.  Element corner order is the usual hex8 order of the reference cube
(xi, eta, zeta) = (-,-,-), (+,-,-), (+,+,-), (-,+,-), then the same at zeta = +1,
with xi along x, eta along y, zeta along z, so every element has a positive Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import WingConfig, electrode_rows, span_stations, surface_plane, thickness_stations
from ..errors import SmartwingError

# Reference-cube corner signs of the hex8 nodes (xi, eta, zeta), in element node order.
HEX8_CORNERS = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                         [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Mesh:
    """A structured hex8 mesh.

    nodes          : (n_nodes, 3) coordinates [m]
    elements       : (n_elements, 8) node indices, hex8 order (see module docstring)
    element_layer  : (n_elements,) index of the layer each element belongs to
    shape          : (nx, ny, nz) element counts along x, y, z
    node_sets      : name -> sorted node indices.  Always present: 'root' (clamped nodes),
                     'lower_surface', 'upper_surface', 'plane:k' for every layer boundary
                     k = 0..n_layers (0 = bottom, n_layers = top), and 'electrode:NAME'
                     for every electrode of the configuration.
    """

    nodes: np.ndarray
    elements: np.ndarray
    element_layer: np.ndarray
    shape: tuple[int, int, int]
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        for a in (self.nodes, self.elements, self.element_layer, *self.node_sets.values()):
            a.setflags(write=False)

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_elements(self) -> int:
        return self.elements.shape[0]

    def with_nodes(self, nodes: np.ndarray) -> "Mesh":
        """The same topology on other node coordinates (e.g. the deformed wing)."""
        nodes = np.asarray(nodes, dtype=float)
        if nodes.shape != self.nodes.shape:
            raise ValueError(f"nodes: shape {nodes.shape} given, {self.nodes.shape} required")
        return Mesh(_frozen(nodes.copy()), self.elements, self.element_layer, self.shape, self.node_sets)


def grid(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, elements) of the tensor grid x (nx1,), y (ny1,), z (nz1,) [m]."""
    nx1, ny1, nz1 = len(x), len(y), len(z)
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    # index = i + nx1*(j + ny1*k): order the flat arrays with i fastest.
    nodes = np.stack([X.transpose(2, 1, 0).ravel(), Y.transpose(2, 1, 0).ravel(),
                      Z.transpose(2, 1, 0).ravel()], axis=1)
    i, j, k = np.meshgrid(np.arange(nx1 - 1), np.arange(ny1 - 1), np.arange(nz1 - 1), indexing="ij")
    i, j, k = (a.transpose(2, 1, 0).ravel() for a in (i, j, k))

    def nid(ii, jj, kk):
        return ii + nx1 * (jj + ny1 * kk)

    elements = np.stack([nid(i, j, k), nid(i + 1, j, k), nid(i + 1, j + 1, k), nid(i, j + 1, k),
                         nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1),
                         nid(i, j + 1, k + 1)], axis=1)
    return nodes, elements


def build_mesh(cfg: WingConfig) -> Mesh:
    """The structured mesh of a validated wing case, with its named node sets."""
    g, m = cfg.geometry, cfg.mesh
    x = np.linspace(0.0, g.chord, m.chordwise + 1)
    y = span_stations(g, m)
    z, plane_index = thickness_stations(cfg.layers)
    nodes, elements = grid(x, y, z)
    nx1, ny1 = len(x), len(y)
    nx, ny, nz = len(x) - 1, len(y) - 1, len(z) - 1

    # Layer of each element from its k index (elements are ordered with k slowest).
    k_of_element = np.repeat(np.arange(nz), nx * ny)
    layer_of_k = np.searchsorted(plane_index[1:], np.arange(nz), side="right")
    element_layer = layer_of_k[k_of_element]

    j_of_node = (np.arange(len(nodes)) // nx1) % ny1
    k_of_node = np.arange(len(nodes)) // (nx1 * ny1)
    sets: dict[str, np.ndarray] = {}
    tol = 1e-9 * g.semi_span
    root_rows = np.flatnonzero(np.any(np.abs(y[:, None] - np.asarray(cfg.boundary.clamp_y)[None, :]) <= tol,
                                      axis=1))
    sets["root"] = np.flatnonzero(np.isin(j_of_node, root_rows))
    for p, kk in enumerate(plane_index):
        sets[f"plane:{p}"] = np.flatnonzero(k_of_node == kk)
    sets["lower_surface"] = sets["plane:0"]
    sets["upper_surface"] = sets[f"plane:{len(cfg.layers)}"]
    for el in cfg.electrodes:
        kk = plane_index[surface_plane(el.surface, len(cfg.layers))]
        rows = np.flatnonzero(electrode_rows(el, g, y))
        sets[f"electrode:{el.name}"] = np.flatnonzero((k_of_node == kk) & np.isin(j_of_node, rows))
    sets = {k: _frozen(v.astype(np.int64)) for k, v in sets.items()}
    return Mesh(_frozen(nodes), _frozen(elements.astype(np.int64)), _frozen(element_layer.astype(np.int64)),
                (nx, ny, nz), sets)


# ----------------------------------------------------------------------------------
# Memory guard: estimate before anything is allocated
# ----------------------------------------------------------------------------------

MEMORY_BASE = 64 * 2 ** 20
MEMORY_PER_ELEMENT = 160 * 2 ** 10
"""Peak memory of the whole chain (`smartwing build`: assembly, aerodynamics, trim, the
deformed structure, two shift-invert eigen-solves, the design) ~ MEMORY_BASE +
MEMORY_PER_ELEMENT x bricks.  Calibrated on the default wing's builds on this project's
machine (/usr/bin/time -v smartwing build, maximum resident set): 462 MiB at 16 x 48 per
half (3,072 bricks), 1,065 MiB at 24 x 72 (6,912 bricks); the estimate (544, 1,144 MiB) is
7-18 % above, and the sparse factorisations' fill grows a little faster than linear."""


class MemoryLimitError(SmartwingError, MemoryError):
    """A mesh too large for the memory this process can get."""


class MemoryWarning(UserWarning):
    """A mesh that will use more than half of the available memory."""


def brick_count(cfg: WingConfig) -> int:
    halves = 2 if cfg.geometry.model == "whole" else 1
    return cfg.mesh.chordwise * cfg.mesh.spanwise * halves * sum(l.divisions for l in cfg.layers)


def memory_estimate(cfg: WingConfig) -> int:
    """Estimated peak memory [bytes] of the chain for this mesh (see MEMORY_PER_ELEMENT)."""
    return MEMORY_BASE + MEMORY_PER_ELEMENT * brick_count(cfg)


def available_memory() -> tuple[int, str] | None:
    """(bytes this process can still allocate, what limits it): the smallest of the
    machine's available memory (/proc/meminfo MemAvailable), the cgroup's limit less its
    usage, and the address-space limit (ulimit -v) less what is mapped; None where none
    of them can be read."""
    import resource
    found = []

    def meminfo(key, path="/proc/meminfo"):
        try:
            for line in Path(path).read_text().splitlines():
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            return None
        return None
    avail = meminfo("MemAvailable")
    if avail:
        found.append((avail, "the machine's available memory"))
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            limit = Path(limit_file).read_text().strip()
            if limit != "max" and int(limit) < 2 ** 60:
                found.append((int(limit) - int(Path(usage_file).read_text().strip()), "the cgroup's memory limit"))
            break
        except (OSError, ValueError):
            continue
    for rlim, what in ((resource.RLIMIT_AS, "the address-space limit (ulimit -v)"),
                       (resource.RLIMIT_DATA, "the data-segment limit (ulimit -d)")):
        soft = resource.getrlimit(rlim)[0]
        if soft != resource.RLIM_INFINITY:
            mapped = meminfo("VmSize", "/proc/self/status") if rlim == resource.RLIMIT_AS else \
                meminfo("VmData", "/proc/self/status")
            found.append((soft - (mapped or 0), what))
    return min(found) if found else None


def check_memory(cfg: WingConfig, limits=()) -> None:
    """Refuse a mesh whose estimated peak exceeds the available memory (naming the
    estimate, the limit and the largest mesh of the same aspect that fits); warn
    (MemoryWarning) above half of it.  limits: further (bytes, what) bounds of the
    caller's (a Dask worker's memory limit, builder.study); the smallest counts."""
    import math
    import warnings
    found = [a for a in (available_memory(), *limits) if a is not None]
    if not found:
        return
    free, what = min(found)
    need = memory_estimate(cfg)
    gib = lambda b: f"{b / 2 ** 30:.3g} GiB"
    m = cfg.mesh
    if need > free:
        f = math.sqrt(max(free - MEMORY_BASE, 0) / (need - MEMORY_BASE))
        cw, sw = max(1, int(m.chordwise * f)), max(1, int(m.spanwise * f))
        raise MemoryLimitError(
            f"mesh {m.chordwise} x {m.spanwise} per half ({brick_count(cfg):,} bricks) needs about {gib(need)}, "
            f"more than the {gib(free)} of {what}; the largest mesh of this aspect that fits is chordwise = {cw}, "
            f"spanwise = {sw}")
    if need > 0.5 * free:
        warnings.warn(f"mesh {m.chordwise} x {m.spanwise} per half needs about {gib(need)}, more than half of "
                      f"the {gib(free)} of {what}", MemoryWarning, stacklevel=3)
