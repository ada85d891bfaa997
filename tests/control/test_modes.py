"""Mode-shape export (meshio VTK/XDMF, PNG) on the paper mesh."""

import meshio
import numpy as np

from builder import config
from builder.control.modes import export_modes


def test_export_writes_readable_vtk_and_xdmf(tmp_path):
    cfg = config.load_paper_mesh()
    paths = export_modes(cfg, tmp_path, progress=lambda *_: None)
    names = {p.name for p in paths}
    assert {f"{cfg.name}_modes.vtu", f"{cfg.name}_modes.xdmf", f"{cfg.name}_twist_at_trim.png"} <= names
    assert sum(n.startswith(f"{cfg.name}_mode_") and n.endswith(".png") for n in names) == cfg.reduction.n_modes
    for f in (f"{cfg.name}_modes.vtu", f"{cfg.name}_modes.xdmf"):
        m = meshio.read(tmp_path / f)
        assert m.cells[0].type == "hexahedron" and m.cells[0].data.shape[1] == 8
        n = m.points.shape[0]
        for i in range(cfg.reduction.n_modes):
            shape = m.point_data[f"mode_{i + 1}_unit"]
            assert shape.shape == (n, 3)
            assert np.abs(shape[:, 2]).max() == 1.0
        root = np.isclose(m.points[:, 1], 0.0)
        assert np.all(m.point_data["mode_1"][root] == 0.0)      # clamped root
        assert np.abs(m.point_data["twist_at_trim"]).max() > 0
