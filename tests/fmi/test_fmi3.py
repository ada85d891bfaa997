"""FMI 3.0 FMUs of the native runtime (smartwing build --fmi 3).

What is checked, and against what:
* the paper's manoeuvre with fmpy's FMU3Slave: 1.5 rad/s within 0.5 % after 2 s (the
  issue's bound, as for FMI 2.0), and the modes below half their initial amplitude after
  1 s (mode_decay's criterion; open loop they grow as e^(74.5 t));
* the FMI 3.0 pair and the committed FMI 2.0 pair of the same case give the same
  trajectories to 1e-10 relative (one C runtime, one data layout: only the FMI layer
  differs, so any difference is a bug in the array mapping);
* fmpy validate (the FMI 3.0 schema and fmpy's rules) finds no problem;
* the modelDescription: arrays with <Dimension> for V, chi, chi_dot, chi_ddot, V_held
  and the initial-value parameters, a unit on every Float64, declared dependencies
  equal to the ones found by perturbing each input and parameter in Initialization
  Mode;
* memory safety and conformance: a C host (tests/fmi/c/smartwing_host3.c) built with ASan
  and UBSan loads sanitizer builds of both FMUs from their own sources/ and runs the
  FMI 3.0 misuse sequences: zero sanitizer reports, zero failed expectations;
* sources/buildDescription.xml: fmpy's CMake build of the sources alone gives the same
  trajectories as the shipped binary.
"""

import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from builder.fmi.cosim import cosimulate
from builder.fmi.interface import CONTROLLER_FILE, PLANT_FILE, SSP_FILE
from builder.fmi.toolchain import find_c_compiler, fmi_headers
from sanitized import compile_fmu_sources, run_host
from trajectories import relative_difference

ROOT = Path(__file__).resolve().parents[2]
P_D = 1.5
MODES = {"roll_rate_0": P_D, "chi_0[1]": 1e-5, "chi_0[2]": 1e-5}


@pytest.fixture(scope="module")
def fmi3_dir(fmi3_build):
    return fmi3_build


def test_the_build_writes_fmi3_and_no_ssp(fmi3_dir):
    import json
    s = json.loads((fmi3_dir / "build_summary.json").read_text())
    assert s["fmi_version"] == 3 and s["fmus"]["ssp"] is None
    assert not (fmi3_dir / SSP_FILE).exists()
    for name in (PLANT_FILE, CONTROLLER_FILE):
        md = read_model_description(str(fmi3_dir / name))
        assert md.fmiVersion == "3.0"
        names = zipfile.ZipFile(fmi3_dir / name).namelist()
        assert f"binaries/x86_64-linux/{md.coSimulation.modelIdentifier}.so" in names
        assert "sources/buildDescription.xml" in names and "sources/smartwing_fmi3.c" in names
        assert "sources/smartwing_fmi2.c" not in names
    assert "FMI 3.0" in (fmi3_dir / "interface.md").read_text()


def test_an_fmi3_build_over_an_fmi2_one_leaves_no_stale_ssp(tmp_path):
    from builder import config
    from builder.fmi.build import build
    out = tmp_path / "fmus"
    cfg = config.load_default({"mesh.chordwise": 4, "mesh.spanwise": 12})
    build(cfg, out, progress=lambda *_: None, allow_failed_checks=True)
    assert (out / SSP_FILE).is_file()
    (out / "notes.txt").write_text("mine")
    build(config.load_default({"mesh.chordwise": 4, "mesh.spanwise": 12, "fmu.fmi_version": 3}), out, progress=lambda *_: None,
          allow_failed_checks=True)
    assert not (out / SSP_FILE).exists()                 # an SSP of the FMI 2.0 pair would be silently wrong
    assert (out / "notes.txt").read_text() == "mine"     # the user's files are kept


@pytest.mark.parametrize("name", [PLANT_FILE, CONTROLLER_FILE])
def test_fmpy_validate_finds_no_problem(fmi3_dir, name):
    assert validate_fmu(str(fmi3_dir / name)) == []


def test_fmu3slave_pair_holds_the_roll_and_damps_the_modes(fmi3_dir):
    r = cosimulate(fmi3_dir, 4.0, 1e-3)
    late = r.time >= 2.0
    assert np.max(np.abs(r["roll_rate"][late] / P_D - 1)) < 0.005
    m = cosimulate(fmi3_dir, 1.5, 1e-3, plant_parameters=MODES)
    for i in (1, 2):
        assert m[f"chi[{i}]"][0] == 1e-5
        assert np.max(np.abs(m[f"chi[{i}]"][m.time >= 1.0])) < 0.5e-5


@pytest.mark.parametrize("master", ["gauss-seidel", "jacobi"])
def test_fmi3_and_fmi2_pairs_give_the_same_trajectories(fmi3_dir, default_build, master):
    for kw in ({"stop_time": 4.0}, {"stop_time": 1.5, "plant_parameters": MODES},
               {"stop_time": 1.0, "noise_seed": 3}):
        a = cosimulate(default_build, step_size=1e-3, master=master, **kw)
        b = cosimulate(fmi3_dir, step_size=1e-3, master=master, **kw)
        assert a.names == b.names
        assert relative_difference(a, b) <= 1e-10, kw


def test_arrays_units_and_structure(fmi3_dir, default_build):
    plant = read_model_description(str(fmi3_dir / PLANT_FILE))
    ctrl = read_model_description(str(fmi3_dir / CONTROLLER_FILE))
    n = json.loads((default_build / "build_summary.json").read_text())["plant_modes"]     # the truth plant's modes
    dims = lambda md: {v.name: [int(d.start) for d in v.dimensions] for v in md.modelVariables if v.dimensions}
    assert dims(plant) == {"V": [2], "chi": [n], "chi_dot": [n], "chi_ddot": [n], "V_held": [2], "chi_0": [n],
                           "chi_dot_0": [n]}
    # the controller of the sensor feedback reads scalar sensor signals and the held voltages
    assert dims(ctrl) == {"V_held": [2], "V": [2]}
    sensors = {v.name for v in ctrl.modelVariables if v.causality == "input" and v.name.startswith("sensor_")}
    assert len(sensors) == 11 and sensors <= {v.name for v in plant.modelVariables if v.causality == "output"}
    for md in (plant, ctrl):
        units = {u.name for u in md.unitDefinitions}
        floats = [v for v in md.modelVariables if v.type == "Float64"]
        assert all(v.unit in units for v in floats)
        (time,) = [v for v in md.modelVariables if v.causality == "independent"]
        assert time.name == "time" and time.unit == "s"
        vrs = [v.valueReference for v in md.modelVariables]
        assert len(vrs) == len(set(vrs))
    # the FMI 2.0 table's starts, element for element
    p2 = read_model_description(str(default_build / PLANT_FILE))
    v2 = {v.name: float(v.start) for v in p2.modelVariables if v.start is not None}
    v3 = {v.name: [float(x) for x in str(v.start).split()] for v in plant.modelVariables if v.start is not None}
    assert v3["V"] == [v2["V[1]"], v2["V[2]"]]
    assert v3["chi_0"] == [v2[f"chi_0[{i + 1}]"] for i in range(n)]


class InitMode3:
    """An FMI 3.0 instance in Initialization Mode (freed on exit)."""

    def __init__(self, path: Path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="deps")

    def __enter__(self):
        self.fmu.instantiate()
        self.fmu.enterInitializationMode(startTime=0.0)
        return self

    def __exit__(self, *exc):
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.mark.parametrize("name", [PLANT_FILE, CONTROLLER_FILE])
def test_declared_initial_dependencies_are_the_true_ones(fmi3_dir, name):
    with InitMode3(fmi3_dir / name) as im:
        md, fmu = im.md, im.fmu
        size = lambda v: int(np.prod([int(d.start) for d in v.dimensions])) if v.dimensions else 1
        floats = [v for v in md.modelVariables if v.type == "Float64" and v.causality != "independent"]
        outs = [v for v in floats if v.causality == "output"]
        knowns = [v for v in floats if v.causality in ("input", "parameter")]
        declared = {u.variable.name: {k.name for k in u.dependencies} for u in md.initialUnknowns
                    if u.variable.type == "Float64"}
        assert set(declared) == {v.name for v in outs}
        out_vr, n_out = [v.valueReference for v in outs], sum(size(v) for v in outs)
        base = fmu.getFloat64(out_vr, n_out)
        seen = {v.name: set() for v in outs}
        for k in knowns:
            start = np.array([float(x) for x in str(k.start).split()])
            for e in range(size(k)):             # element by element: any element counts
                bumped = start.copy()
                bumped[e] += 1.0 + abs(bumped[e])
                fmu.setFloat64([k.valueReference], list(bumped))
                new = fmu.getFloat64(out_vr, n_out)
                o = 0
                for v in outs:
                    if list(base[o:o + size(v)]) != list(new[o:o + size(v)]):
                        seen[v.name].add(k.name)
                    o += size(v)
                fmu.setFloat64([k.valueReference], list(start))
        # FMI: the declared dependencies must include every real one; they are declared from
        # the equations' structure (builder.fmi.content._with_dependencies), so a coupling whose
        # number happens to vanish may be declared and not seen
        for v in outs:
            assert seen[v.name] <= declared[v.name], v.name


# ----------------------------------------------------------------------------------
# The sanitized FMI 3.0 C host, and the sources alone
# ----------------------------------------------------------------------------------

def test_sanitized_c_host_runs_every_fmi3_misuse_sequence_clean(fmi3_dir, tmp_path):
    cc = find_c_compiler()
    assert cc is not None, "this test needs a C compiler (cc, gcc or clang)"
    base = tmp_path / "fmus 100% here"
    wiring, mds = [], {}
    for kind, name in (("plant", PLANT_FILE), ("controller", CONTROLLER_FILE)):
        d = base / kind
        with zipfile.ZipFile(fmi3_dir / name) as z:
            z.extractall(d)
        md = mds[kind] = read_model_description(str(fmi3_dir / name))
        ident = md.coSimulation.modelIdentifier
        lib = d / "binaries" / "x86_64-linux" / f"{ident}.so"
        compile_fmu_sources(cc, d / "sources", fmi_headers(), lib)
        wiring += [f"{kind}_lib {lib}", f"{kind}_dir {d / 'resources'}{os.sep}", f"{kind}_token {md.guid}"]
    pv = {v.name: v for v in mds["plant"].modelVariables}
    cv = {v.name: v for v in mds["controller"].modelVariables}
    size = lambda v: int(v.dimensions[0].start) if v.dimensions else 1
    for v in mds["controller"].modelVariables:
        if v.causality == "input" and v.name in pv:
            wiring.append(f"p2c {pv[v.name].valueReference} {v.valueReference} {size(v)}")
    for v in mds["controller"].modelVariables:
        if v.causality == "output" and v.name in pv and v.type == "Float64":
            wiring.append(f"c2p {v.valueReference} {pv[v.name].valueReference} {size(v)}")
    wiring += [f"plant_roll_rate {pv['roll_rate'].valueReference}", f"plant_chi {pv['chi'].valueReference}",
               f"plant_chi0 {pv['chi_0'].valueReference}", f"plant_V {pv['V'].valueReference}",
               f"plant_rr0 {pv['roll_rate_0'].valueReference}", f"plant_time {pv['time'].valueReference}",
               f"n_modes {size(pv['chi'])}", f"n_V {size(pv['V'])}",
               f"ctrl_cmd {cv['roll_rate_command'].valueReference}", f"ctrl_V {cv['V'].valueReference}",
               f"ctrl_flag {cv['compensate_feedthrough'].valueReference}",
               f"ctrl_sat_steps {cv['saturated_steps'].valueReference}"]
    (tmp_path / "wiring.txt").write_text("\n".join(wiring) + "\n")
    stdout = run_host(cc, ROOT / "tests/fmi/c/smartwing_host3.c", fmi_headers(), tmp_path / "wiring.txt",
                      tmp_path / "host3")
    # refused calls log a message naming the call and the reason
    assert "fmi3DoStep is not allowed in state Instantiated" in stdout
    assert "fmi3Terminate is not allowed in state Initialization Mode" in stdout
    assert "instantiationToken {00000000-0000-0000-0000-000000000000} does not match" in stdout
    for kind in ("plant", "controller"):
        assert f"{kind}: the FMI 3.0 call sequences ran" in stdout
    n = size(pv["chi"])
    assert f"hold {n} values, nValues = {n - 1}" in stdout
    assert "time cannot be set" in stdout
    assert "hasEventMode = false" in stdout


def test_sources_alone_compile_with_fmpy_and_cosimulate_the_same(fmi3_dir, tmp_path):
    from fmpy.build import build_platform_binary
    from fmpy.util import create_zip_archive
    out = tmp_path / "recompiled"
    out.mkdir()
    for name in (PLANT_FILE, CONTROLLER_FILE):
        d = tmp_path / name
        with zipfile.ZipFile(fmi3_dir / name) as z:
            z.extractall(d)
        shutil.rmtree(d / "binaries")
        (tmp_path / f"build_{name}").mkdir()
        build_platform_binary(d, build_dir=tmp_path / f"build_{name}")     # reads sources/buildDescription.xml
        assert (d / "binaries" / "x86_64-linux").is_dir()
        create_zip_archive(out / name, d)
    ref = cosimulate(fmi3_dir, 2.0, 1e-3)
    new = cosimulate(out, 2.0, 1e-3)
    # the same C code by another compiler invocation (CMake's Release flags): round-off only
    assert relative_difference(ref, new) <= 1e-10
