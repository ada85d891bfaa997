"""The validation report: every case's figure against its reference, and the plots.

``smartwing validate`` (no case name) runs every case and calls write_report, which
writes ``report.md`` (per case: quantity, value, reference and its source, tolerance,
pass/fail, time), ``results.json`` (the cases' one-line records plus details) and the
PNGs: each case's own plots (mesh convergence, frequency responses, the RSS cost check,
the co-simulated Figs 13-17) and the flutter root locus and V-g plot of the wing.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np

from .common import CaseResult, wing_model


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return str(v)


def _cell(text) -> str:
    """A markdown table cell: '|' (as in |x|) would end the cell."""
    return str(text).replace("|", "\\|")


def flutter_plots(fast: bool, out: Path) -> tuple[list[Path], str]:
    """Root locus and V-g plot of the wing (the default, or the paper mesh when fast)."""
    from builder.aero.flutter import flutter_analysis, plot_flutter
    cfg, model = wing_model(fast)
    res = flutter_analysis(model, n=30 if fast else 60)
    paths = plot_flutter(res, out, cfg.name)
    qf = "none in the sweep" if res.flutter_q is None else f"{res.flutter_q:.1f} Pa ({res.flutter_frequency:.2f} Hz)"
    return [Path(p) for p in paths], f"flutter of `{cfg.name}`: q_F = {qf}, flight q = {res.flight_q:.1f} Pa"


MESH_STUDY_FILES = ("mesh_convergence.png",)


def mesh_study_section(out: Path) -> list[str]:
    """The mesh and modal-basis studies (python -m validation.mesh_study [--basis]) when
    their files are in out: they take minutes, so the report includes their last run."""
    lines = []
    conv, basis = out / "mesh_convergence.md", out / "modal_basis.md"
    if conv.is_file():
        lines += ["## Mesh convergence of the default wing", "",
                  "Written by `python -m validation.mesh_study` (not by this command; docs/model.md explains the "
                  "study): flutter q_F and trim voltage u* against the mesh, Richardson-extrapolated; the default "
                  "mesh is the coarsest within 2 % (q_F) and 1 % (u*) of the extrapolation.", "",
                  conv.read_text(), ""]
        if (out / "mesh_convergence.png").is_file():
            lines += ["![mesh_convergence](mesh_convergence.png)", ""]
    if basis.is_file():
        lines += ["## Modal-basis size for flutter", "", "Written by `python -m validation.mesh_study --basis`.", "",
                  basis.read_text(), ""]
    return lines


def write_report(rows: list[tuple[object, CaseResult, float]], out_dir, fast: bool, log=print) -> Path:
    """rows: (case module, result, seconds).  Returns the path of report.md."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.png"):
        if old.name not in MESH_STUDY_FILES:        # written by python -m validation.mesh_study, not here
            old.unlink()
    figures: list[tuple[str, Path]] = []
    for mod, res, _ in rows:
        hook = getattr(mod, "plots", None)
        if hook is None:
            continue
        try:
            for p in hook(res, out):
                figures.append((res.case, Path(p)))
        except Exception as exc:       # a plot must not hide the numbers; say so in the report
            figures.append((res.case, Path(f"(plot failed: {exc})")))
            log(f"# {res.case}: plot failed: {exc}")
    fl_paths, fl_line = flutter_plots(fast, out)
    figures += [("flutter", p) for p in fl_paths]
    n_pass = sum(r.passed for _, r, _ in rows)
    lines = [f"# smartwing-fmu validation report", "",
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.platform()}, Python "
             f"{platform.python_version()}; {'fast (CI) variants' if fast else 'full cases'}.", "",
             f"**{n_pass} of {len(rows)} cases passed.** {fl_line}.", "",
             "Tolerance: the allowed relative deviation |value/reference - 1| (per entry), or for a reference "
             "of 0 the allowed value itself; each case's module docstring (`validation/cases/`) derives its "
             "reference and justifies its tolerance.", "",
             "| case | quantity | value | reference | source | tolerance | unit | result | time |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for mod, r, sec in rows:
        lines.append(f"| `{r.case}` | {_cell(r.quantity)} | {_fmt(r.value)} | {_fmt(r.reference)} | "
                     f"{_cell(getattr(mod, 'SOURCE', ''))} | {_fmt(r.tolerance)} | {r.unit} | "
                     f"{'pass' if r.passed else '**FAIL**'} | {sec:.1f} s |")
    lines += [""] + mesh_study_section(out)
    lines += ["## Figures", ""]
    for case, p in figures:
        if p.suffix == ".png":
            lines += [f"### {case}: {p.stem.replace('_', ' ')}", "", f"![{p.stem}]({p.name})", ""]
        else:
            lines += [f"### {case}", "", str(p), ""]
    lines += ["## Details", ""]
    for mod, r, _ in rows:
        lines += [f"<details><summary>{r.case}</summary>", "", "```json",
                  json.dumps(r.details, indent=1, default=_json_default), "```", "</details>", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(
        [{**json.loads(r.json_line()), "seconds": round(sec, 2), "details": r.details} for _, r, sec in rows],
        indent=1, default=_json_default) + "\n")
    return md


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, complex):
        return [o.real, o.imag]
    return str(o)
