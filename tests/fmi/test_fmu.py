"""The plant and controller FMUs in fmus/ (the default configuration), driven with fmpy.

References: the continuous-time closed loop of the same design (python-control,
builder.control.design.closed_loop_response), which the sampled co-simulation must approach at
first order in the step; and the design requirements of the paper's manoeuvre
(1.5 rad/s held, modes decaying).
"""

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from builder.fmi.cosim import CoSimulationError, cosimulate
from builder.control.design import closed_loop_response, roll_start
from builder.fmi.interface import CONTROLLER_FILE, PLANT_FILE, SSP_FILE

from committed import FMUS, FROM_GIT, SOURCE
P_D = 1.5


@pytest.fixture(scope="module")
def roll_run():
    return cosimulate(FMUS, 4.0, 1e-3)


@pytest.fixture(scope="module")
def default_design():
    from validation.common import wing_design
    return wing_design(False)


# ----------------------------------------------------------------------------------
# The manoeuvre and the modes (paper Figs 13-17)
# ----------------------------------------------------------------------------------

def test_roll_rate_reaches_and_holds_1p5(roll_run):
    P = roll_run["roll_rate"]
    late = roll_run.time >= 2.0
    assert P[0] == 0.0                                  # from rest
    assert np.max(np.abs(P[late] / P_D - 1)) < 0.01     # issue: within 1 % after the transient


def test_roll_angle_grows_linearly(roll_run):
    t, phi = roll_run.time, roll_run["roll_angle"]
    late = t >= 2.0
    slope, icpt = np.polyfit(t[late], phi[late], 1)
    assert slope == pytest.approx(P_D, rel=1e-3)
    assert np.max(np.abs(phi[late] - (slope * t[late] + icpt))) < 1e-3 * phi[-1]


def test_modes_decay_from_an_initial_disturbance():
    r = cosimulate(FMUS, 1.2, 1e-3, plant_parameters={"roll_rate_0": P_D, "chi_0[1]": 1e-5, "chi_0[2]": 1e-5})
    late = r.time >= 1.0
    for i in (1, 2):
        chi = r[f"chi[{i}]"]
        assert chi[0] == 1e-5
        assert np.max(np.abs(chi[late])) < 0.5 * 1e-5   # mode_decay's criterion (open loop grows e^(15.2 t))


def test_converges_to_the_continuous_closed_loop_at_first_order(default_design, tmp_path):
    """The paper's continuous law ([control] law = "continuous", which accepts any step up
    to its largest stable one) sampled at h: the co-simulation tends to the continuous
    closed loop at first order in h."""
    from builder import config
    from builder.control.design import design_controller
    from builder.fmi.build import build
    _, model, _ = default_design
    # the paper's state-derivative loop (its weights) on the design model: the plant of
    # closed_loop_response
    paper = {"control.law": "continuous", "control.feedback": "state", "control.voltage_weight": 0.01,
             "control.roll_rate_weight": 0.0, "control.modal_energy_weight": 0.0, "fmu.plant_modes": 10}
    des = design_controller(config.load_default(paper), model, truth=False)
    build(config.load_default(paper), tmp_path, progress=lambda *_: None)
    t = np.linspace(0.0, 4.0, 4001)
    x, _ = closed_loop_response(des, t, roll_start(des))
    P_ct = x[0] + des.reduced.roll_rate
    errs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        r = cosimulate(tmp_path, 4.0, h, record=("roll_rate",))
        errs.append(np.max(np.abs(np.interp(t, r.time, r["roll_rate"]) - P_ct)) / P_D)
    assert errs[0] < 0.01                                # issue: under 1 % at 1 ms (measured 0.13 %)
    # First order: each halving of h at least halves the error, up to 10 % for the
    # higher-order terms of the zero-order hold (measured ratios 1.98, 1.99).
    assert errs[0] / errs[1] >= 1.8 and errs[1] / errs[2] >= 1.8


def test_ssp_runs_in_fmpy_and_agrees(roll_run):
    from fmpy.ssp.simulation import simulate_ssp
    # roll_rate_command is not wired in the SSP: it keeps the controller's start value
    r = simulate_ssp(str(FMUS / SSP_FILE), stop_time=4.0, step_size=1e-3)
    P = r["plant.roll_rate"]
    late = r["time"] >= 2.0
    assert np.max(np.abs(P[late] / P_D - 1)) < 0.01
    # fmpy's runner labels each row with the step's start time but records the values at
    # its end, is a Jacobi master and starts every connector at 0: its controller's first
    # step sees only zeros (it keeps the trim voltages and waits for a sample) and the plant
    # holds 0 V over the first step.  Before the controller skipped that step and fitted its
    # first sample without the voltage's feedthrough, the estimator read the missing 47 V as
    # modal motion: a 5.8 kV kick and 1.9 rad/s in the first 0.1 s.  With the sensors'
    # low-passes the 0 V step shows in the filtered signals as motion too: the controller
    # takes the prior of a wing at rest one step before its first sample with the held 0 V
    # (the plant's sample_index is 1 there); without that, 9.4 rad/s.  Measured now: peak
    # 1.5057 rad/s (0.4 % over the command), voltages below 410 V.
    assert np.max(P) <= P_D * 1.01
    assert np.max(np.abs(r["controller.V[1]"])) < 1000.0
    t = r["time"] + 1e-3
    diff = np.abs(P - np.interp(t, roll_run.time, roll_run["roll_rate"]))
    assert np.max(diff[t >= 2.0]) < 1e-3 * P_D
    assert np.max(diff[t >= 3.0]) < 1e-4 * P_D


# ----------------------------------------------------------------------------------
# Import hygiene
# ----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", [PLANT_FILE, CONTROLLER_FILE])
def test_fmpy_validate_reports_no_problems(name):
    assert validate_fmu(str(FMUS / name)) == []


@pytest.mark.parametrize("name", [PLANT_FILE, CONTROLLER_FILE])
def test_model_description_is_complete(name):
    md = read_model_description(str(FMUS / name))
    assert md.variableNamingConvention == "structured"
    assert float(md.defaultExperiment.stepSize) == 1e-3 and float(md.defaultExperiment.stopTime) == 4.0
    for v in md.modelVariables:
        assert v.description
        if v.type == "Real":
            assert v.unit, v.name
    xml = zipfile.ZipFile(FMUS / name).read("modelDescription.xml").decode()
    assert "<UnitDefinitions>" in xml and "<InitialUnknowns>" in xml
    # start values round-trip doubles (pythonfmu alone writes too few digits)
    for v in md.modelVariables:
        if v.type == "Real" and v.start is not None:
            assert repr(float(v.start)) in xml


def test_slaves_import_only_the_standard_library_numpy_and_pythonfmu():
    import ast
    allowed = {"numpy", "pythonfmu", "importlib", "sys", "pathlib", "json", "math", "__future__"}
    for src in (Path(__file__).resolve().parents[2] / "fmu_src").glob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [(node.module or "").split(".")[0]]
            else:
                continue
            assert set(names) <= allowed, f"{src.name} imports {names}"


def test_committed_fmus_match_a_fresh_build(default_build):
    """Rebuild the default configuration: modelDescription, sources and the variable
    table identical, the shipped matrices equal to 1e-9 relative (the eigen-solves run on
    this machine's BLAS; on the machine that built fmus/ they are bit-identical), and the
    binaries equal by behaviour (a compiler version may change their bytes): the fresh
    pair's trajectories equal the committed pair's to 1e-9.

    "Committed" is HEAD's fmus/ (tests/committed.py), not the work tree's: the README's
    main job (``smartwing build``) rewrites ./fmus, and this test must not compare the
    session's build with whatever that build left there.  Both builds run with one BLAS
    thread (builder.fmi.build pins it), so a user's build and the suite's agree."""
    if not FROM_GIT:
        pytest.skip(f"no committed fmus/ to compare with: {SOURCE}")
    from builder.fmi.interface import read_model_data
    tmp_path = default_build
    assert (tmp_path / "interface.md").read_text() == (FMUS / "interface.md").read_text()
    for name in (PLANT_FILE, CONTROLLER_FILE):
        old, new = zipfile.ZipFile(FMUS / name), zipfile.ZipFile(tmp_path / name)
        assert sorted(old.namelist()) == sorted(new.namelist())
        for entry in old.namelist():
            if entry.startswith("binaries/"):
                continue
            if entry == "modelDescription.xml":
                _same_xml(old.read(entry), new.read(entry))
            elif entry == "resources/smartwing_data.bin":
                a, b = read_model_data(old.read(entry)), read_model_data(new.read(entry))
                assert a.keys() == b.keys()
                for k in a:
                    if isinstance(a[k], str):
                        assert a[k] == b[k], (name, k)
                    else:
                        scale = max(np.abs(a[k]).max(), 1e-300)
                        assert np.allclose(a[k], b[k], rtol=1e-9, atol=1e-9 * scale), (name, k)
            else:
                assert old.read(entry) == new.read(entry), entry
    ref, fresh = cosimulate(FMUS, 1.0, 1e-3), cosimulate(tmp_path, 1.0, 1e-3)
    for n in ref.names:
        scale = max(np.nanmax(np.abs(ref[n])), 1e-300)
        assert np.nanmax(np.abs(ref[n] - fresh[n])) <= 1e-9 * scale, n


def _npz(raw):
    import io
    with np.load(io.BytesIO(raw)) as f:
        return {k: f[k] for k in f.files}


def _same_xml(a: bytes, b: bytes):
    """Identical but for start values, which must agree to 1e-9 relative (see above)."""
    import re
    num = re.compile(r'start="([-0-9.eE+]+)"')
    assert num.sub('start=""', a.decode()) == num.sub('start=""', b.decode())
    for x, y in zip(num.findall(a.decode()), num.findall(b.decode())):
        assert float(x) == pytest.approx(float(y), rel=1e-9)


def test_guid_follows_the_configuration():
    from builder import config
    from builder.fmi.content import content_guid
    cfg = config.load_default()
    assert content_guid(cfg, "plant") == content_guid(config.load_default(), "plant")
    assert content_guid(cfg, "plant") != content_guid(cfg, "controller")
    d = config.load_default()
    other = config.from_dict({**_raw_default(), "roll": {"rate": 1.0}})
    assert content_guid(other, "plant") != content_guid(d, "plant")
    # a sensor layout is part of both FMUs (the plant's outputs, the controller's filter)
    fewer = config.from_dict({**_raw_default(), "sensors": [{"name": "g", "kind": "gyro"}]})
    assert content_guid(fewer, "plant") != content_guid(d, "plant")
    assert read_model_description(str(FMUS / PLANT_FILE)).guid == content_guid(cfg, "plant")


def _raw_default():
    import tomllib
    return tomllib.loads(config_path().read_text())


def config_path():
    from builder import config
    return config.default_path()


# ----------------------------------------------------------------------------------
# Misuse and the FMI state machine, on the plant (the controller shares the runtime)
# ----------------------------------------------------------------------------------

class Opened:
    def __init__(self, name=PLANT_FILE, instance="t"):
        self.path = str(FMUS / name)
        self.md = read_model_description(self.path)
        self.dir = extract(self.path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(loggingOn=True)

    def init(self):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def plant():
    p = Opened()
    yield p
    p.close()


def _refused(call):
    with pytest.raises(FMICallException) as exc:
        call()
    assert exc.value.status == 3             # fmi2Error from the call itself, never fmi2Fatal


def test_do_step_before_initialisation_is_refused(plant, capfd):
    _refused(lambda: plant.fmu.doStep(0.0, 1e-3))
    assert "fmi2DoStep is not allowed in state Instantiated" in capfd.readouterr().out


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_step_sizes_are_refused_and_leave_the_state(plant, h, capfd):
    plant.init()
    plant.fmu.doStep(0.0, 1e-3)
    before = plant.get("roll_rate", "chi[1]")
    _refused(lambda: plant.fmu.doStep(1e-3, h))
    assert "communicationStepSize" in capfd.readouterr().out
    assert plant.get("roll_rate", "chi[1]") == before
    plant.fmu.doStep(1e-3, 1e-3)                   # and it carries on


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_inputs_are_rejected_without_corrupting_the_state(plant, bad, capfd):
    plant.init()
    plant.fmu.doStep(0.0, 1e-3)
    state = plant.get("roll_angle", "roll_rate", "chi[1]", "V_held[1]")
    # one bad value: the call returns fmi2Error and nothing is set
    _refused(lambda: plant.fmu.setReal([plant.vr["V[1]"], plant.vr["V[2]"]], [10.0, bad]))
    assert "non-finite" in capfd.readouterr().out
    assert plant.get("roll_angle", "roll_rate", "chi[1]", "V_held[1]") == state
    plant.fmu.doStep(1e-3, 1e-3)                   # the state was not touched: valid work carries on


def test_zero_length_get_and_set(plant):
    plant.init()
    assert plant.fmu.getReal([]) == []
    plant.fmu.setReal([], [])
    plant.fmu.doStep(0.0, 1e-3)


def test_outputs_are_not_settable(plant, capfd):
    plant.init()
    _refused(lambda: plant.fmu.setReal([plant.vr["roll_rate"]], [3.0]))
    assert "cannot be set" in capfd.readouterr().out
    assert plant.get("roll_rate") == [0.0]


def test_two_instances_are_independent():
    a, b = Opened(instance="a").init(), Opened(instance="b").init()
    try:
        a.fmu.setReal([a.vr["V[1]"]], [500.0])
        for k in range(10):
            a.fmu.doStep(k * 1e-3, 1e-3)
            b.fmu.doStep(k * 1e-3, 1e-3)
        assert a.get("chi[1]") != b.get("chi[1]")
        c = Opened(instance="c").init()
        for k in range(10):
            c.fmu.doStep(k * 1e-3, 1e-3)
        assert c.get("roll_rate", "chi[1]") == b.get("roll_rate", "chi[1]")
        c.close()
    finally:
        a.close(), b.close()


def test_reset_restores_the_initial_state(plant):
    plant.init()
    first = plant.get("roll_rate", "chi[1]", "tip_w_le")
    for k in range(20):
        plant.fmu.doStep(k * 1e-3, 1e-3)
    plant.fmu.reset()
    plant.init()
    assert plant.get("roll_rate", "chi[1]", "tip_w_le") == first


def test_fmu_state_round_trips_the_hidden_state(plant):
    plant.init()
    plant.fmu.setReal([plant.vr["V[1]"]], [300.0])
    for k in range(5):
        plant.fmu.doStep(k * 1e-3, 1e-3)
    saved = plant.fmu.getFMUstate()
    blob = plant.fmu.serializeFMUstate(saved)
    ref = []
    for k in range(5, 10):
        plant.fmu.doStep(k * 1e-3, 1e-3)
    ref = plant.get("roll_angle", "roll_rate", "chi[1]", "chi_dot[2]")
    plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(blob))
    for k in range(5, 10):
        plant.fmu.doStep(k * 1e-3, 1e-3)
    assert plant.get("roll_angle", "roll_rate", "chi[1]", "chi_dot[2]") == ref
    plant.fmu.freeFMUstate(saved)


# ----------------------------------------------------------------------------------
# The master's error path
# ----------------------------------------------------------------------------------

def test_master_names_a_missing_fmu(tmp_path):
    with pytest.raises(CoSimulationError, match="plant FMU not found"):
        cosimulate(tmp_path, 0.01, 1e-3)


def test_master_names_fmu_call_and_time_on_failure():
    with pytest.raises(CoSimulationError, match=r"plant FMU .*setReal failed at t = 0 s"):
        cosimulate(FMUS, 0.01, 1e-3, plant_parameters={"chi_0[1]": float("nan")})


@pytest.mark.parametrize("kw,field", [({"step_size": 0.0}, "step_size"), ({"stop_time": 1e-4}, "stop_time")])
def test_master_checks_its_arguments(kw, field):
    args = {"stop_time": 0.01, "step_size": 1e-3, **kw}
    with pytest.raises(ValueError, match=field):
        cosimulate(FMUS, **args)


def test_build_summary_states_the_loop_condition():
    s = json.loads((FMUS / "build_summary.json").read_text())
    lp = s["acceleration_loop"]
    assert lp["compensated_stable"] and lp["compensated_spectral_radius"] < 1
    assert {"rho_KB", "naive_spectral_radius", "jacobi_spectral_radius"} <= set(lp)
