"""Bad input never gives a traceback, a silent default or a half-written build.

One table of probes: (what, command line, config edits, expected exit code, words the
one-line message must hold).  A new probe is one row.  Config edits are
("table.key", value) pairs applied to the default case file (value DELETE removes the
key; a table name alone replaces the whole table); "{tmp}" in an argument is the test's
temporary folder.
"""

import copy
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from builder import config
from builder.cli import main

ROOT = Path(__file__).resolve().parent.parent
from committed import FMUS
DELETE = object()


def _default() -> dict:
    return tomllib.loads(config.default_path().read_text())


def _edit(raw: dict, edits) -> dict:
    raw = copy.deepcopy(raw)
    for dotted, value in edits:
        parts = dotted.split(".")
        node = raw
        for p in parts[:-1]:
            node = node[int(p)] if isinstance(node, list) else node[p]
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = value
        elif value is DELETE:
            node.pop(last)
        else:
            node[last] = value
    return raw


def _toml(raw: dict) -> str:
    """A minimal TOML writer for the case files (tables, arrays of tables, scalars, lists)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + "}"
        return repr(v)
    lines = [f"{k} = {val(v)}" for k, v in raw.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and not all(isinstance(x, dict) for x in v))]
    for k, v in raw.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            for kk, vv in v.items():
                if isinstance(vv, dict) and k == "materials":
                    lines.append(f"[{k}.{kk}]")
                    lines += [f"{a} = {val(b)}" for a, b in vv.items()]
                else:
                    lines.append(f"{kk} = {val(vv)}")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines.append(f"[[{k}]]")
                lines += [f"{a} = {val(b)}" for a, b in x.items()]
    return "\n".join(lines) + "\n"


# (id, command, config edits or None (no case file), exit code, words)
CONFIG_PROBES = [
    ("mesh typo", ["info"], [("mesh.chordwize", 16)], 2, ["mesh.chordwize", "did you mean 'chordwise'"]),
    ("roll typo", ["info"], [("roll.rat", 3)], 2, ["roll.rat", "did you mean 'rate'"]),
    ("geometry typo", ["info"], [("geometry.semispan", 0.3)], 2, ["geometry.semispan", "did you mean 'semi_span'"]),
    ("aero typo", ["info"], [("aero.wetted_face", 2)], 2, ["aero.wetted_face", "did you mean 'wetted_faces'"]),
    ("flight typo", ["info"], [("flight.mac", 2.0)], 2, ["flight.mac", "did you mean 'mach'"]),
    ("layer thickness typo", ["info"], [("layers.0.thicknes", 5e-4), ("layers.0.thickness", DELETE)], 2,
     ["layers[0].thicknes", "did you mean 'thickness'", "layers[0].thickness = None: required"]),
    ("electrode side typo", ["info"], [("electrodes.2.sid", "right"), ("electrodes.2.side", DELETE)], 2,
     ["electrodes[2].sid", "did you mean 'side'"]),
    ("mesh not a table", ["info"], [("mesh", 5)], 2, ["mesh = 5: a table"]),
    ("layers not tables", ["info"], [("layers", [1, 2])], 2, ["layers[0] = 1: a table", "layers[1] = 2: a table"]),
    ("case not a table", ["info"], [("case", "x")], 2, ["case = 'x': a table"]),
    ("law unknown", ["info"], [("control.law", "digital")], 2, ["control.law", "'sampled'"]),
    ("material typo", ["info"], [("materials", {"pvdf_drawn": {"form": "engineering", "E": 2e9, "nu": 0.29,
                                                              "rho": 1780.0, "d31": 2.3e-11, "d32": 3e-12,
                                                              "d33": -3.3e-11, "d15": 0.0, "d24": 0.0,
                                                              "eps11_T_rel": 12.0, "eps22_T_rel": 12.0,
                                                              "eps33_T_rel": 12.0, "d13": 1.0}})], 2,
     ["materials.pvdf_drawn.d13", "did you mean"]),
    ("huge mesh", ["info"], [("mesh.chordwise", 2000), ("mesh.spanwise", 2000)], 2,
     ["2000 x 2000 per half", "needs about", "largest mesh of this aspect that fits"]),
]

CLI_PROBES = [
    ("flutter points 0", ["flutter", "--points", "0"], 2, ["--points = 0", ">= 2"]),
    ("flutter points -5", ["flutter", "--points", "-5"], 2, ["--points = -5", ">= 2"]),
    ("build onto a file", ["build", "--out", "{tmp}/a_file"], 2, ["is a file, not a folder"]),
    ("build into a read-only place", ["build", "--out", "/sys/smartwing_out"], 2, ["cannot write there"]),
    ("cosim on a corrupt FMU", ["cosim", "{tmp}/corrupt"], 2, ["plant FMU", "cannot be read", "BadZipFile"]),
    ("cosim on a stale pair", ["cosim", "{tmp}/stale"], 2, ["smartwing_plant.fmu is stale", "build_summary.json"]),
]


def _run_cli(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.err


@pytest.mark.parametrize("what,cmd,edits,code,words", CONFIG_PROBES, ids=[p[0] for p in CONFIG_PROBES])
def test_bad_config(tmp_path, capsys, what, cmd, edits, code, words):
    case = tmp_path / "case.toml"
    case.write_text(_toml(_edit(_default(), edits)))
    got, err = _run_cli(cmd + [str(case)], capsys)
    assert got == code, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    # one problem, one line; several problems: one line each under a count
    lines = err.strip().splitlines()
    assert len(lines) == 1 or lines[0].endswith("problems:"), err


@pytest.fixture
def prepared(tmp_path):
    (tmp_path / "a_file").write_text("not a folder")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    raw = (FMUS / "smartwing_plant.fmu").read_bytes()
    (corrupt / "smartwing_plant.fmu").write_bytes(raw[: len(raw) // 3])            # truncated
    (corrupt / "smartwing_controller.fmu").write_bytes((FMUS / "smartwing_controller.fmu").read_bytes())
    stale = tmp_path / "stale"
    stale.mkdir()
    for f in ("smartwing_plant.fmu", "smartwing_controller.fmu", "build_summary.json"):
        (stale / f).write_bytes((FMUS / f).read_bytes())
    # a plant from another build: same files, another GUID in its modelDescription
    with zipfile.ZipFile(FMUS / "smartwing_plant.fmu") as z, \
            zipfile.ZipFile(stale / "smartwing_plant.fmu", "w") as w:
        for n in z.namelist():
            data = z.read(n)
            if n == "modelDescription.xml":
                import re
                data = re.sub(rb'guid="\{[^}]+\}"', b'guid="{00000000-0000-0000-0000-000000000001}"', data, count=1)
            w.writestr(n, data)
    return tmp_path


@pytest.mark.parametrize("what,cmd,code,words", CLI_PROBES, ids=[p[0] for p in CLI_PROBES])
def test_bad_command_line(prepared, capsys, what, cmd, code, words):
    args = [a.replace("{tmp}", str(prepared)) for a in cmd]
    got, err = _run_cli(args, capsys)
    assert got == code, err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "smartwing-fmu 0." in capsys.readouterr().out


# ----------------------------------------------------------------------------------
# Atomic builds
# ----------------------------------------------------------------------------------

def _snapshot(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def built(tmp_path_factory, default_build):
    """A built set of the default case (a copy of the session's build, which these tests
    kill, fail and rebuild over) with a user's file beside it."""
    import shutil
    out = tmp_path_factory.mktemp("atomic") / "fmus"
    shutil.copytree(default_build, out)
    (out / "notes.txt").write_text("a user's file in the output folder")
    return out


SMALL = {"mesh.chordwise": 4, "mesh.spanwise": 12}
"""The builds that these tests fail, kill and redo over the default set: a coarse mesh of the
default case (about 10 s a build instead of a minute).  What they check (the set in place
is whole after a failure or a kill, the staging folder is cleaned, the user's files are
kept) is the publish step's (builder.fmi.publish), the same for any case; the coarse
design fails its checks, hence allow_failed_checks, which changes nothing in publishing."""


def test_a_failed_build_leaves_the_previous_set_intact(built, monkeypatch):
    """A failure while writing the controller (the issue's case): one named error, the
    previous plant, controller and summary untouched, no staging folder left.  The failing
    build is a coarse one (SMALL), as the killed ones below: it fails at the same point
    (the controller's native FMU, after the design, the checks and the plant FMU) and
    publishes nothing, whatever the case."""
    import builder.fmi.build as ex
    before = _snapshot(built)
    original = ex.build_native_fmu

    def flaky(kind, *args, **kwargs):
        if kind == "controller":
            raise OSError(28, "No space left on device (simulated)")
        return original(kind, *args, **kwargs)
    monkeypatch.setattr(ex, "build_native_fmu", flaky)
    with pytest.raises(ex.OutputError, match="No space left on device .*the previous set .* is unchanged"):
        ex.build(config.load_default(SMALL), built, progress=lambda *_: None, allow_failed_checks=True)
    assert _snapshot(built) == before
    assert not list(built.parent.glob(".fmus.*"))


def test_a_killed_build_leaves_the_previous_set_intact(built):
    """Killed right after the SSP step (the issue's case): the set in place is the old one.
    The killed build is a coarse one (SMALL): a build that wrote into the set in place
    before its last step would change the default set's bytes, which the snapshot sees."""
    before = _snapshot(built)
    code = ("import os, sys; sys.path.insert(0, %r); from builder import config; from builder.fmi.build import build; "
            "build(config.load_default(%r), %r, allow_failed_checks=True, "
            "progress=lambda m: os._exit(9) if 'stability map' in m else None)"
            % (str(ROOT), SMALL, str(built)))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 9, proc.stderr[-2000:]
    assert _snapshot(built) == before
    assert list(built.parent.glob(".fmus.building-*"))      # the kill left its staging folder
    # the next build cleans the killed one's staging folder and replaces the set whole
    from builder.fmi.build import build
    build(config.load_default(SMALL), built, progress=lambda *_: None, allow_failed_checks=True)
    assert not list(built.parent.glob(".fmus.building-*"))
    assert _snapshot(built) != before
    assert (built / "notes.txt").read_text() == "a user's file in the output folder"


def test_a_build_killed_between_its_renames_is_recovered(built):
    before = _snapshot(built)
    aside = built.parent / ".fmus.previous-12345"
    os.rename(built, aside)                     # the state a kill between the two renames leaves
    from builder.fmi.build import build
    build(config.load_default(SMALL), built, progress=lambda *_: None, allow_failed_checks=True)
    assert _snapshot(built).keys() == before.keys()
    assert not aside.exists()


@pytest.mark.slow                            # a full build of the default case
def test_rebuilding_the_committed_case_changes_no_committed_file(tmp_path, default_build):
    """No timings, paths or host data in fmus/: the default case rebuilt over a copy of the
    committed set, in another folder than the session's build of it, writes the same bytes
    as that build (the FMUs' binaries included; both on this machine), and the same figures
    as the committed set to round-off (tests/figures.py: the committed set was computed on
    whichever machine committed it): build_summary.json to 1e-5, the margins' frequencies
    to their grid's spacing (figures.summary_rtol), design_report.json to 1e-4."""
    import json
    import shutil

    from matplotlib.image import imread

    from figures import same_json_text, same_text, summary_rtol
    out = tmp_path / "fmus"
    shutil.copytree(FMUS, out)
    from builder.fmi.build import build
    build(config.load_default(), out, progress=lambda *_: None)
    for name in ("build_summary.json", "design_report.json", "design_summary.txt", "interface.md",
                 "stability_map.png", "smartwing_plant.fmu", "smartwing_controller.fmu", "smartwing.ssp"):
        assert (out / name).read_bytes() == (default_build / name).read_bytes(), name
    committed = (FMUS / "build_summary.json").read_text()
    same_json_text((out / "build_summary.json").read_text(), committed, summary_rtol(json.loads(committed)))
    same_json_text((out / "design_report.json").read_text(), (FMUS / "design_report.json").read_text())
    for name in ("design_summary.txt", "interface.md"):
        same_text((out / name).read_text(), (FMUS / name).read_text())
    a, b = imread(out / "stability_map.png"), imread(FMUS / "stability_map.png")
    assert a.shape == b.shape and (abs(a - b) > 0.05).mean() < 1e-3     # a few antialiased pixels at most
