"""Physical sensor ports, the estimator and the truth plant (issue "Physical sensor ports").

References: bilinear interpolation's closed form; kinematics (a sensor's acceleration
is the second time derivative of the displacement of its point, taken numerically from
the plant FMU's own modal outputs); the paper's state-derivative controller (the
identity estimator must reproduce it to round-off); the closed loop's covariance
(discrete Lyapunov) against the seeded-noise co-simulation; the PBH observability test
(a gyro cannot see a structural mode); linear algebra (an invertible spatial filter is
the same filter as the Kalman filter of the design modes).  The 1 ms and 10 ms runs of
the default pair (sensors, truth plant) in both orderings, in our master and in
libcosim, are tests/control/test_sampled.py's.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from builder import config
from builder.fmi.cosim import cosimulate
from builder.errors import ConfigError
from builder.fmi.build import DesignCheckError, build
from builder.fmi.interface import CONTROLLER_FILE, PLANT_FILE

from committed import FMUS
P_D = 1.5


@pytest.fixture(scope="module")
def default_design():
    from validation.common import wing_design
    return wing_design(False)


@pytest.fixture(scope="module")
def paper_mesh():
    from validation.common import wing_model
    return wing_model(True)


# ----------------------------------------------------------------------------------
# The case file
# ----------------------------------------------------------------------------------

def test_default_layout_is_a_gyro_and_ten_accelerometers_mirrored_about_the_root():
    cfg = config.load_default()
    acc = [s for s in cfg.sensors if s.kind == "accelerometer"]
    assert [s.kind for s in cfg.sensors].count("gyro") == 1 and len(acc) == 10
    right = sorted((s.x, s.y) for s in acc if s.y > 0)
    left = sorted((s.x, -s.y) for s in acc if s.y < 0)
    assert right == left and len(right) == 5
    assert all(0 <= s.x <= cfg.geometry.chord for s in acc)
    assert len({s.name for s in cfg.sensors}) == len(cfg.sensors)


@pytest.mark.parametrize("entry,words", [
    ({"name": "a", "kind": "strain_gauge"}, ["sensors[1].kind", "accelerometer", "gyro"]),
    ({"name": "a", "kind": "accelerometer", "y": 0.1}, ["sensors[1].x", "required"]),
    ({"name": "a", "kind": "accelerometer", "x": 0.2, "y": 0.1}, ["sensors[1].x", "0.2", "m (from the leading edge)"]),
    ({"name": "a", "kind": "accelerometer", "x": 0.05, "y": 0.5}, ["sensors[1].y", "0.5"]),
    ({"name": "a", "kind": "accelerometer", "x": 0.05, "y": 0.1, "noise_density": -1.0},
     ["sensors[1].noise_density", "m/s2/sqrt(Hz)"]),
    ({"name": "g", "kind": "gyro"}, ["sensors[1].name", "is used by another sensor"]),
    ({"name": "a", "kind": "gyro", "x": 0.01}, ["sensors[1].x", "has no position"]),
    ({"name": "1a", "kind": "gyro"}, ["sensors[1].name", "letters, digits"]),
    ({"name": "a", "kind": "accelerometer", "x": 0.05, "y": 0.1, "z": 0.0}, ["sensors[1].z", "unknown key"]),
])
def test_bad_sensor_entries_name_the_field_and_the_allowed_range(default_dict, entry, words):
    default_dict["sensors"] = [{"name": "g", "kind": "gyro"}, entry]
    with pytest.raises(ConfigError) as exc:
        config.from_dict(default_dict)
    for w in words:
        assert w in str(exc.value)


def test_a_sensor_layout_without_a_gyro_is_refused(default_dict):
    default_dict["sensors"] = [{"name": "a", "kind": "accelerometer", "x": 0.05, "y": 0.3}]
    with pytest.raises(ConfigError, match="no gyro: the roll rate P is not observable"):
        config.from_dict(default_dict)


@pytest.mark.parametrize("table,key,value,words", [
    ("control", "feedback", "strain", ["control.feedback", "sensors", "state"]),
    ("control", "estimator", "luenberger", ["control.estimator", "kalman", "modal", "identity"]),
    ("control", "process_noise", 0.0, ["control.process_noise", "(kg^0.5 m/s^2)^2/Hz"]),
    ("fmu", "plant_modes", 2, ["fmu.plant_modes", "at least reduction.n_modes = 4"]),
    ("fmu", "plant_modes", -1, ["fmu.plant_modes", "[0, 400]"]),
])
def test_bad_estimator_and_plant_settings_are_refused(default_dict, table, key, value, words):
    default_dict.setdefault(table, {})[key] = value
    with pytest.raises(ConfigError) as exc:
        config.from_dict(default_dict)
    for w in words:
        assert w in str(exc.value)


# ----------------------------------------------------------------------------------
# What a sensor reads
# ----------------------------------------------------------------------------------

def test_surface_interpolation_is_exact_at_nodes_and_bilinear_between(paper_mesh):
    from builder.control.sensors import surface_row
    cfg, model = paper_mesh
    st = model.structure_undeformed
    nodes = st.mesh.nodes
    top = st.mesh.node_sets["upper_surface"]
    free = [n for n in top if st.dof_index[n, 2] >= 0 and nodes[n, 1] > 0]
    n0 = free[len(free) // 2]
    row = surface_row(model, *nodes[n0, :2])
    assert row[st.dof_index[n0, 2]] == pytest.approx(1.0) and np.count_nonzero(np.abs(row) > 1e-12) == 1
    # the centre of a face: a quarter of each of its four corners (all free)
    X, Y = np.unique(nodes[top, 0]), np.unique(nodes[top, 1])
    j = int(np.searchsorted(Y, 0.5 * cfg.geometry.semi_span))
    xc, yc = 0.5 * (X[0] + X[1]), 0.5 * (Y[j] + Y[j + 1])
    row = surface_row(model, xc, yc)
    corners = [n for n in top if np.isclose(nodes[n, 0], X[:2]).any() and np.isclose(nodes[n, 1], Y[j:j + 2]).any()]
    assert len(corners) == 4
    np.testing.assert_allclose(row[[st.dof_index[n, 2] for n in corners]], 0.25, rtol=1e-12)
    assert row.sum() == pytest.approx(1.0)


def test_an_accelerometer_reads_the_second_derivative_of_its_points_displacement(default_design):
    """Kinematics, independent of the acceleration rows' algebra and of our low-pass: the
    plant FMU run alone at a constant voltage (1 V above the trim on the right electrode)
    for 40 ms at h = 1e-5 s; the displacement of a sensor's point from the FMU's own modal
    outputs, w_s(t) = s^T T chi(t), differenced twice, plus y_s dP/dt, is the raw
    acceleration; through scipy's own Butterworth (signal.butter, lsim from rest: the wing
    starts at the trim with its modes at rest, so every low-pass starts at zero) it must be
    the sensor's output.  The central difference errs by h^2 w^(4) / 12 (~4e-6 of w'' at the
    176.8 Hz top mode); lsim's linear interpolation between samples smears the first step's
    jump (the voltage's direct effect on the acceleration) over 1e-5 s: bound 1e-4 of the
    largest reading."""
    import scipy.signal as sg
    from fmpy import simulate_fmu
    from builder.control.sensors import measurement
    cfg, model, des = default_design
    plant = des.truth_plant
    names = [s.name for s in des.sensors.specs]
    k = names.index("acc_te_tip_r")
    sp = des.sensors.specs[k]
    n = plant.n_modes
    V_trim = plant.trim_voltage * plant.roll_pattern
    h = 1e-5
    res = simulate_fmu(str(FMUS / PLANT_FILE), stop_time=0.04, step_size=h, output_interval=h,
                       start_values={"V[1]": V_trim[0] + 1.0, "V[2]": V_trim[1], "roll_rate_0": P_D},
                       output=[f"chi[{i + 1}]" for i in range(n)] + ["roll_acceleration", f"sensor_{sp.name}"])
    chi = np.column_stack([res[f"chi[{i + 1}]"] for i in range(n)])
    w = chi @ (des.sensors.surface_rows[k] @ plant.right)          # the static residual is constant
    a_raw = np.empty(len(w))
    a_raw[1:-1] = (w[2:] - 2 * w[1:-1] + w[:-2]) / h ** 2 + sp.y * res["roll_acceleration"][1:-1]
    _, D, _ = measurement(plant, des.sensors)
    a_raw[0] = D[k] @ np.array([1.0, 0.0])                          # t = 0+: the voltage's direct effect
    a_raw[-1] = a_raw[-2]
    t = res["time"]
    filt = sg.lti(*sg.butter(sp.filter_order, 2 * np.pi * sp.cutoff_hz, analog=True))
    _, a_ref, _ = sg.lsim(filt, a_raw, t)
    a_fmu = res[f"sensor_{sp.name}"]
    assert np.max(np.abs(a_ref[1:-1] - a_fmu[1:-1])) < 1e-4 * np.max(np.abs(a_fmu))


def test_sensor_outputs_declare_their_dependence_on_voltages_and_noise():
    """Latched outputs: no dependence while stepping.  In Initialization Mode a sensor
    behind its low-pass reads the low-pass's state, which starts at the steady state of its
    signal from the start parameters: an accelerometer depends on the modal start values
    and roll_rate_0, the gyro on roll_rate_0, neither on a voltage or a noise input (no
    feedthrough through a low-pass)."""
    md = read_model_description(str(FMUS / PLANT_FILE))
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert deps["sensor_acc_le_tip_r"] == set() and deps["sensor_roll_rate"] == set()
    init = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert {"roll_rate_0", "chi_0[1]", "chi_dot_0[30]"} <= init["sensor_acc_le_tip_r"]
    assert not any(n.startswith(("noise_", "V[")) for n in init["sensor_acc_le_tip_r"])
    assert init["sensor_roll_rate"] == {"roll_rate_0"}


# ----------------------------------------------------------------------------------
# The estimator and the truth plant
# ----------------------------------------------------------------------------------

def test_a_gyro_alone_cannot_see_the_structure_and_the_build_names_the_modes(default_dict):
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.sensors import UnobservableError
    default_dict["sensors"] = [{"name": "g", "kind": "gyro"}]
    cfg = config.from_dict(default_dict)
    with pytest.raises(UnobservableError) as exc:
        design_controller(cfg, build_aeroelastic(cfg))
    assert "cannot see chi[1" in str(exc.value) and "Hz)" in str(exc.value) and "['g']" in str(exc.value)


def test_accelerometers_on_the_clamped_root_see_nothing(default_dict):
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.design import design_controller
    from builder.control.sensors import UnobservableError
    default_dict["sensors"] = [{"name": "g", "kind": "gyro"}] + [
        {"name": f"a{i}", "kind": "accelerometer", "x": x, "y": 0.0} for i, x in enumerate((0.0, 0.05, 0.1))]
    cfg = config.from_dict(default_dict)
    with pytest.raises(UnobservableError, match="cannot see chi"):
        design_controller(cfg, build_aeroelastic(cfg))


def test_the_truth_plant_is_the_design_models_own_loop_when_it_has_its_modes(default_design):
    from builder.control.estimator import truth_stability
    _, _, des = default_design
    r = truth_stability(des.reduced, None, None, des.loop, des.reduced)
    assert r["spectral_radius"] == pytest.approx(des.loop.spectral_radius, rel=1e-9)


def test_an_invertible_modal_filter_is_the_kalman_filter_of_the_design_modes(default_design):
    """Ten accelerometers and ten design modes: the spatial filter E is square and
    invertible, so z = M y is an invertible map of the measurements and the two filters
    are the same (a check of the modal filter's algebra)."""
    from builder.control.estimator import kalman_filter, modal_filter
    _, _, des = default_design
    h, q = des.loop.h, des.estimator.process_noise
    a = modal_filter(des.reduced, des.sensors, h, q)
    b = kalman_filter(des.reduced, des.sensors, h, q)
    np.testing.assert_allclose(a.L, b.L, rtol=1e-6, atol=1e-8 * np.abs(b.L).max())
    comp = json.loads((FMUS / "design_report.json").read_text())["sensors"]["comparison"]
    assert comp["modal"]["spectral_radius"] == pytest.approx(comp["kalman_design_modes_only"]["spectral_radius"],
                                                             rel=1e-6)


def test_the_modal_filter_needs_as_many_accelerometers_as_modes(default_design):
    from builder.errors import ModelError
    from builder.control.estimator import modal_filter
    from builder.control.sensors import SensorModel
    _, _, des = default_design
    few = SensorModel(des.sensors.specs[:6], des.sensors.surface_rows[:6])
    with pytest.raises(ModelError, match="at least as many accelerometers as design modes"):
        modal_filter(des.reduced, few, des.loop.h, 1e-4)


def test_the_committed_pair_reports_the_truth_plant_and_the_estimators(default_design):
    rep = json.loads((FMUS / "design_report.json").read_text())
    s = rep["sensors"]
    assert rep["checks"]["truth_plant_stable"] and s["truth_plant"]["modes"] >= 3 * rep["model"]["retained_modes"]
    assert s["truth_plant"]["highest_frequency_Hz"] < config.PLANT_MODES_BELOW_HZ
    # a Kalman filter of the design modes alone holds the truth plant less well than the filter
    # on the truth plant's modes (measured: 0.99822 against 0.99734 with the synthesised design;
    # retune_a lost the 69.3 Hz pair with it, 1.00082).  The paper's state feedback holds
    # the truth plant with the design of 40.2 km (it lost the 72.3 Hz pair with the 30 km one:
    # test_the_build_refuses_a_design_the_truth_plant_makes_unstable_naming_the_modes)
    assert s["comparison"]["kalman"]["stable"]
    assert s["comparison"]["state"]["stable"]
    assert s["comparison"]["kalman"]["spectral_radius"] < s["comparison"]["kalman_design_modes_only"]["spectral_radius"]
    assert s["comparison"]["kalman_design_modes_only"]["stable"] == (not s["comparison"]["kalman_design_modes_only"]["unstable_modes"])


def test_the_build_refuses_a_design_the_truth_plant_makes_unstable_naming_the_modes(tmp_path):
    """The paper's state-derivative feedback on the 30-mode truth plant at 1 ms, with the
    30 km point and its design (wing_30km.toml's weights): the design's gain destabilises
    the 72.3 Hz pair it left out (spectral radius 1.0133; with the paper's weights, R = 0.01,
    it was the 111.5 Hz pair, 1.0026).  At 40.2 km with its design the same loop holds."""
    cfg = config.load_default({"control.feedback": "state", "flight.altitude": 30000.0, "control.voltage_weight": 1e-3,
                               "control.roll_rate_weight": 1e4, "control.modal_energy_weight": 3e5,
                               "control.modal_energy_scale": [1.0] * 10,         # the 30 km design: no
                               "control.process_noise_scale": [1.0] * 11})       # cluster factors
    with pytest.raises(DesignCheckError) as exc:
        build(cfg, tmp_path / "out", progress=lambda *_: None)
    msg = str(exc.value)
    assert "truth plant (30 modes" in msg and "72.34" in msg and "chi[13]" in msg and "No FMU written" in msg
    assert not (tmp_path / "out" / PLANT_FILE).exists()


# ----------------------------------------------------------------------------------
# Co-simulation: ideal sensors, noise, the estimator's state
# ----------------------------------------------------------------------------------

def test_ideal_sensors_reproduce_the_state_feedback_trajectories(tmp_path):
    """The identity estimator (the plant's P, chi, chi' as ideal sensors) with the
    sensor-feedback law V = T P_cmd + v0 - K x^ + K3 V_prev, against the paper's
    state-derivative law V = T P_cmd - K1 x' + K2 V_held + K3 V_prev on the same plant:
    the same sampled law at the instants, so equal to round-off (measured 6e-15)."""
    over = {"fmu.plant_modes": 10}
    build(config.load_default({**over, "control.estimator": "identity", "control.input_noise": 0.0}), tmp_path / "ideal",
          progress=lambda *_: None)
    build(config.load_default({**over, "control.feedback": "state"}), tmp_path / "state", progress=lambda *_: None)
    rec = ("roll_rate", "chi[1]", "chi[5]", "chi_dot[9]", "tip_w_le")
    for kw in ({"stop_time": 4.0}, {"stop_time": 1.5, "plant_parameters": {"roll_rate_0": P_D, "chi_0[1]": 1e-5,
                                                                            "chi_0[2]": 1e-5}}):
        a = cosimulate(tmp_path / "ideal", step_size=1e-3, record=rec, **kw)
        b = cosimulate(tmp_path / "state", step_size=1e-3, record=rec, **kw)
        for name in a.names:
            x, y = a[name][:-1], b[name][:-1]
            assert np.max(np.abs(x - y)) <= 1e-10 * np.max(np.abs(y)), name


def test_seeded_noise_is_reproducible_and_matches_the_covariance_analysis(default_design):
    """20 s of the committed pair with the configured sensor noise against the truth
    loop's steady covariance (builder.control.estimator.noise_response, discrete Lyapunov).  The
    roll-rate error decorrelates in about 0.25 s (the loop's slow poles, ~4 1/s), so 18 s
    after the 2 s settling hold ~70 independent samples: the sample standard deviation
    errs by about 1/sqrt(2 x 70) = 8.5 %; the bound, 25 %, is three of those (the validation
    case sensor_noise holds the voltages to 5 %: measured 0.0989 against 0.0987 rad/s
    predicted, 36.2 V against 35.7 V, seed 2026)."""
    _, _, des = default_design
    from builder.control.estimator import noise_response
    pred = noise_response(des.truth_plant, des.sensors, des.estimator, des.loop, des.reduced)
    a = cosimulate(FMUS, 20.0, 1e-3, record=("roll_rate",), noise_seed=7)
    b = cosimulate(FMUS, 20.0, 1e-3, record=("roll_rate",), noise_seed=7)
    c = cosimulate(FMUS, 20.0, 1e-3, record=("roll_rate",), noise_seed=8)
    assert np.array_equal(a.values, b.values, equal_nan=True) and not np.allclose(a["roll_rate"], c["roll_rate"])
    late = a.time >= 2.0
    std = float(np.std(a["roll_rate"][late] - P_D))
    assert std == pytest.approx(pred["roll_rate_std_rad_per_s"], rel=0.25)
    volts = a.values[late[:-1].nonzero()[0], a.names.index("V[1]")]
    assert float(np.std(volts)) == pytest.approx(pred["voltage_std_V"][0], rel=0.25)


def test_the_controller_saves_and_restores_its_estimate():
    md = read_model_description(str(FMUS / CONTROLLER_FILE))
    unzip = extract(str(FMUS / CONTROLLER_FILE))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="c")
    f.instantiate()
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        sensors = [v.name for v in md.modelVariables if v.name.startswith("sensor_")]
        rng = np.random.default_rng(0)
        for k in range(5):
            f.setReal([vr[s] for s in sensors], list(rng.normal(size=len(sensors))))
            f.doStep(k * 1e-3, 1e-3)
        blob = f.serializeFMUstate(f.getFMUstate())
        inputs = [list(rng.normal(size=len(sensors))) for _ in range(5)]

        def run():
            out = []
            for k, y in enumerate(inputs):
                f.setReal([vr[s] for s in sensors], y)
                f.doStep((5 + k) * 1e-3, 1e-3)
                out.append(f.getReal([vr["V[1]"], vr["V[2]"], vr["roll_rate_estimate"]]))
            return out
        ref = run()
        f.setFMUstate(f.deSerializeFMUstate(blob))
        assert run() == ref
    finally:
        f.terminate()
        f.freeInstance()


def test_cli_cosim_runs_with_seeded_sensor_noise(tmp_path, capsys):
    from builder.cli import main
    assert main(["cosim", str(FMUS), "--noise-seed", "3", "--stop-time", "2.5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "sensor noise seed 3" in out and "RMS error" in out
    assert main(["cosim", str(FMUS), "--stop-time", "2.5", "--out", str(tmp_path)]) == 0
    assert "ideal sensors" in capsys.readouterr().out


def test_a_sensor_signal_that_overflows_the_law_is_refused_and_changes_nothing(capfd):
    """Hostile input on the new path: a finite but huge sensor signal (1e308) gives an
    estimate far outside the physical range (docs/model.md, "Health"); fmi2DoStep returns
    fmi2Error naming it, and a retry with sane signals gives exactly the voltages of an
    instance that never saw the bad one: the estimate and the run's state were not
    committed."""
    from fmpy.fmi1 import FMICallException
    md = read_model_description(str(FMUS / CONTROLLER_FILE))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    sensors = [v.name for v in md.modelVariables if v.name.startswith("sensor_")]

    def instance(name):
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(FMUS / CONTROLLER_FILE)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        f.instantiate(loggingOn=True)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        return f
    a, b = instance("a"), instance("b")
    try:
        a.setReal([vr[sensors[1]]], [1e308])
        with pytest.raises(FMICallException):
            a.doStep(0.0, 1e-3)
        out = capfd.readouterr().out
        assert "the estimate has left the physical range" in out and "the state is unchanged" in out
        sane = [vr[s] for s in sensors], [0.0 if s != "sensor_roll_rate" else P_D for s in sensors]
        for f in (a, b):
            f.setReal(*sane)
            f.doStep(0.0, 1e-3)
        out = [f.getReal([vr["V[1]"], vr["V[2]"], vr["roll_rate_estimate"]]) for f in (a, b)]
        assert out[0] == out[1] and all(np.isfinite(out[0]))
    finally:
        for f in (a, b):
            f.terminate()
            f.freeInstance()
