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
        for nz in sorted({c["mesh"][2] for c in rows}):      # one line per through-thickness division
            sub = [c for c in rows if c["mesh"][2] == nz]
            n = np.array([int(np.prod(c["mesh"])) for c in sub])
            err = np.array([float(np.nanmax(np.abs(c["error"]))) for c in sub])
            order = np.argsort(n)
            ax.loglog(n[order], err[order], style if len(sub) > 1 else style[0],
                      label=f"{element}, {nz} element{'s' if nz > 1 else ''} through the thickness")
    ax.set_xlabel("elements")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
