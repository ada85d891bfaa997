"""Plot helpers of the validation report (matplotlib, Agg, PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def convergence(details: dict, path, title: str, ylabel: str, dof_of=None) -> Path:
    """|error| against the number of elements, one line per element formulation."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    for element, style in (("trilinear", "s--"), ("incompatible", "o-")):
        rows = [c for c in details["convergence"] if c["element"] == element]
        n = [int(np.prod(c["mesh"])) for c in rows]
        err = [float(np.nanmax(np.abs(c["error"]))) for c in rows]
        order = np.argsort(n)
        ax.loglog(np.asarray(n)[order], np.asarray(err)[order], style, label=element)
    ax.set_xlabel("elements")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
