"""Configuration: every bad input gets a named, ranged error; all problems at once."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from builder import config
from builder.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def problems_of(d):
    with pytest.raises(ConfigError) as exc:
        config.from_dict(d, "test.toml")
    assert isinstance(exc.value, ValueError)   # subclasses the built-in
    return exc.value.problems


def only_field(problems, field):
    return [p for p in problems if p.field == field]


def test_default_case_is_the_papers_wing():
    for cfg, mesh in ((config.load_paper_mesh(), (1, 4)), (config.load_default(), (16, 48))):
        assert cfg.geometry.model == "whole"
        assert (cfg.mesh.chordwise, cfg.mesh.spanwise, len(cfg.layers)) == (*mesh, 2)
        assert [l.skew_deg for l in cfg.layers] == [-45.0, 45.0]
        assert {l.material for l in cfg.layers} == {"pvdf_drawn"}
        assert cfg.flight.mach == 2.0 and cfg.roll.rate == 1.5


@pytest.mark.parametrize("value", [0.0, -1e-3])
def test_non_positive_thickness(default_dict, value):
    default_dict["layers"][1]["thickness"] = value
    (p,) = only_field(problems_of(default_dict), "layers[1].thickness")
    assert p.value == value and "> 0" in p.allowed and "m" in p.allowed


@pytest.mark.parametrize("field,where", [("chordwise", "mesh"), ("spanwise", "mesh")])
def test_zero_mesh_divisions(default_dict, field, where):
    default_dict[where][field] = 0
    (p,) = only_field(problems_of(default_dict), f"{where}.{field}")
    assert "[1," in p.allowed


def test_zero_layer_divisions(default_dict):
    default_dict["layers"][0]["divisions"] = 0
    assert only_field(problems_of(default_dict), "layers[0].divisions")


def test_unknown_material(default_dict):
    default_dict["layers"][0]["material"] = "unobtainium"
    (p,) = only_field(problems_of(default_dict), "layers[0].material")
    assert "pvdf_drawn" in p.allowed


def test_non_positive_definite_stiffness(default_dict):
    default_dict["materials"] = {"weird": {"form": "full", "rho": 1000.0,
                                           "c": [[1e9 if i == j else 0.0 for j in range(6)] for i in range(6)],
                                           "e": [[0.0] * 6] * 3,
                                           "eps_S": [[1e-11, 0, 0], [0, 1e-11, 0], [0, 0, 1e-11]]}}
    default_dict["materials"]["weird"]["c"][2][2] = -1e9
    default_dict["layers"][0]["material"] = "weird"
    (p,) = only_field(problems_of(default_dict), "materials.weird.c")
    assert "positive definite" in p.allowed


def test_coupling_too_strong_for_permittivity(default_dict):
    lib = {"form": "engineering", "E": 2e9, "nu": 0.29, "rho": 1780.0, "d31": 1e-6, "d32": 0.0,
           "d33": 0.0, "d15": 0.0, "d24": 0.0, "eps11_T_rel": 12.0, "eps22_T_rel": 12.0, "eps33_T_rel": 12.0}
    default_dict["materials"] = {"hot": lib}
    default_dict["layers"][0]["material"] = "hot"
    assert only_field(problems_of(default_dict), "materials.hot.eps_S")


@pytest.mark.parametrize("value", [90.5, -120.0])
def test_skew_out_of_range(default_dict, value):
    default_dict["layers"][0]["skew_deg"] = value
    (p,) = only_field(problems_of(default_dict), "layers[0].skew_deg")
    assert "[-90, 90]" in p.allowed and "deg" in p.allowed


def test_electrode_selecting_no_nodes(default_dict):
    default_dict["electrodes"][2]["span"] = [0.3, 0.4]     # node rows at |y|/l = 0, 0.25, 0.5, ...
    (p,) = only_field(problems_of(default_dict), "electrodes[2]")
    assert "selects no nodes" in p.allowed


def test_overlapping_electrodes(default_dict):
    default_dict["electrodes"][3]["side"] = "both"          # twist_left now also covers the right half
    (p,) = only_field(problems_of(default_dict), "electrodes[3]")
    assert "shares nodes" in p.allowed


def test_left_side_on_half_model(default_dict):
    default_dict["geometry"]["model"] = "half"
    assert only_field(problems_of(default_dict), "electrodes[3].side")


@pytest.mark.parametrize("clamp", [[0.1], []])
def test_mesh_with_no_clamped_node(default_dict, clamp):
    default_dict["boundary"]["clamp_y"] = clamp
    (p,) = only_field(problems_of(default_dict), "boundary.clamp_y")
    assert "clamp" in p.allowed


def test_bad_interface_name(default_dict):
    default_dict["electrodes"][2]["surface"] = "interface:2"
    assert only_field(problems_of(default_dict), "electrodes[2].surface")


def test_unknown_top_level_table(default_dict):
    default_dict["geometri"] = {}
    assert only_field(problems_of(default_dict), "geometri")


def test_all_problems_at_once(default_dict):
    default_dict["geometry"]["chord"] = -1.0
    default_dict["mesh"]["chordwise"] = 0
    default_dict["layers"][0]["thickness"] = 0.0
    default_dict["layers"][1]["skew_deg"] = 100.0
    default_dict["layers"][1]["material"] = "nope"
    default_dict["boundary"]["clamp_y"] = [0.01]
    fields = {p.field for p in problems_of(default_dict)}
    assert {"geometry.chord", "mesh.chordwise", "layers[0].thickness", "layers[1].skew_deg",
            "layers[1].material", "boundary.clamp_y"} <= fields


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        config.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry\nchord = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        config.load(bad)


def test_cli_reports_problems_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    text = config.shipped_case("paper_wing_16").read_text().replace("thickness = 0.5e-3", "thickness = -0.5e-3", 1)
    bad.write_text(text)
    run = subprocess.run([sys.executable, "-m", "builder.cli", "info", str(bad)], capture_output=True, text=True)
    assert run.returncode == 2
    assert "layers[0].thickness = -0.0005" in run.stderr
    assert "Traceback" not in run.stderr


def test_reduction_control_and_damping_defaults():
    cfg = config.load_default()
    assert cfg.reduction.n_modes == 10 and cfg.reduction.static_correction is True
    c = cfg.control
    assert (c.feedback, c.estimator, cfg.fmu.plant_modes) == ("sensors", "kalman", 0)
    assert [s.kind for s in cfg.sensors].count("accelerometer") == 10 and cfg.sensors[0].kind == "gyro"
    assert (c.roll_weight, c.modal_velocity_weight, c.modal_acceleration_weight, c.voltage_weight) == (1, 1, 1, 0.4434)
    assert (c.roll_rate_weight, c.modal_energy_weight, c.process_noise, c.input_noise) == (8263, 6.837e7, 6.775e-9,
                                                                                          0.02532)
    # the multi-model synthesis's cluster factors (validation/report/multimodel_synthesis.json), equal per cluster
    assert c.modal_energy_scale == (0.3286,) * 4 + (0.7566,) * 2 + (3.012,) * 2 + (4.064,) * 2
    assert c.process_noise_scale == (875.9,) + (20.42,) * 4 + (0.2698,) * 2 + (1.732,) * 2 + (0.2664,) * 2
    assert config.load(config.shipped_case("wing_8x24")).control == c          # the same design on the coarse mesh
    record = json.loads((ROOT / "validation" / "report" / "multimodel_synthesis.json").read_text())
    shipped = {k: json.loads(v) for k, v in (line.split(" = ") for line in record["control"].splitlines())}
    assert {k: (tuple(v) if isinstance(v, list) else v) for k, v in shipped.items()} == \
        {k: getattr(c, k) for k in shipped}, "the case file's [control] is not the synthesis record's design"
    assert (cfg.flight.mach, cfg.flight.altitude) == (2.0, 40200.0)          # 1.2 q_F (docs/model.md)
    old = config.load(config.shipped_case("wing_30km")).control              # the stressed case keeps the old design
    assert (old.voltage_weight, old.process_noise, old.input_noise) == (1e-3, 1e-10, 0.0)
    assert config.ControlSpec().input_noise == 0.0
    assert (c.gain_margin_floor_db, c.phase_margin_floor_deg) == (3.0, 20.0)        # the case file's, below the targets
    assert (config.ControlSpec().gain_margin_floor_db, config.ControlSpec().phase_margin_floor_deg) == (6.0, 45.0)
    assert [(s.filter, s.filter_order, s.cutoff_hz) for s in cfg.sensors[:2]] == [("butterworth", 2, 30.0),
                                                                                  ("butterworth", 4, 30.0)]
    # 30 V/um x the 0.5 mm layers
    assert cfg.voltage_limit == pytest.approx(15e3)
    # beta = ratio / (pi f): the damping ratio at f is beta omega / 2 = ratio
    assert cfg.damping.beta * (2 * 3.141592653589793 * 13.5) / 2 == pytest.approx(0.001)
    assert config.load_paper_mesh().damping.beta == 0.0 and config.load_paper_mesh().reduction.n_modes == 4


@pytest.mark.parametrize("table,key,value,words", [
    ("reduction", "n_modes", 0, "[1, 200]"),
    ("reduction", "n_modes", 2.5, "integer"),
    ("reduction", "static_correction", "yes", "true or false"),
    ("reduction", "modes", 8, "unknown key"),
    ("control", "voltage_weight", 0.0, "(0,"),
    ("control", "roll_weight", -1.0, "[0,"),
    ("control", "field_limit", float("nan"), "finite"),
    ("control", "q", 1.0, "unknown key"),
    ("damping", "ratio", 0.5, "[0, 0.2]"),
    ("damping", "frequency", -1.0, "(0,"),
    ("fmu", "fmi_version", 4, "[2, 3]"),
    ("fmu", "fmi_version", "3.0", "[2, 3]"),
    ("fmu", "fmi_version", True, "[2, 3]"),
    ("fmu", "step_range", [2e-2, 5e-4], "h_min < h_max"),
    ("fmu", "step_range", [5e-4], "two steps"),
    ("fmu", "step_range", [1e-6, 1e-2], "1e-05 <= h_min"),
    ("fmu", "step_range", [5e-4, 0.5], "h_max <= 0.1"),
    ("fmu", "step_range", [5e-4, float("nan")], "two steps"),
    ("control", "roll_rate_weight", -1.0, "[0,"),
    ("control", "modal_energy_weight", float("inf"), "finite"),
    ("control", "gain_margin_floor_db", 25.0, "20"),
    ("control", "phase_margin_floor_deg", 95.0, "89"),
    ("control", "input_noise", -0.1, "[0,"),
    ("control", "input_noise", float("nan"), "finite"),
    ("control", "modal_energy_scale", [1.0] * 9, "9 values given"),
    ("control", "modal_energy_scale", [0.0], "(0, 1e6]"),
    ("control", "modal_energy_scale", 2.0, "a list of"),
    ("control", "process_noise_scale", [1.0] * 10, "10 values given"),
    ("control", "process_noise_scale", [float("inf")], "(0, 1e6]"),
    ("control", "process_noise_scale", [True] * 5, "a list of"),
])
def test_bad_reduction_control_damping(default_dict, table, key, value, words):
    default_dict.setdefault(table, {})[key] = value
    if table == "damping" and key == "frequency":
        default_dict["damping"]["ratio"] = 0.01
    (p,) = only_field(problems_of(default_dict), f"{table}.{key}")
    assert words in p.allowed


def test_input_noise_needs_the_kalman_filter(default_dict):
    default_dict.setdefault("control", {}).update({"estimator": "modal", "input_noise": 0.1})
    (p,) = only_field(problems_of(default_dict), "control.input_noise")
    assert "estimator = 'kalman'" in p.allowed


def test_step_size_must_lie_in_the_served_steps(default_dict):
    default_dict.setdefault("fmu", {}).update({"step_size": 1e-3, "step_range": [2e-3, 1e-2]})
    (p,) = only_field(problems_of(default_dict), "fmu.step_size")
    assert "fmu.step_range = [0.002, 0.01] s" in p.allowed


def test_damping_ratio_needs_a_frequency(default_dict):
    default_dict["damping"] = {"ratio": 0.01}
    (p,) = only_field(problems_of(default_dict), "damping.frequency")
    assert "Hz" in p.allowed


def test_all_state_weights_zero_is_refused(default_dict):
    default_dict["control"] = {"roll_weight": 0.0, "modal_velocity_weight": 0.0, "modal_acceleration_weight": 0.0}
    (p,) = only_field(problems_of(default_dict), "control")
    assert "at least one" in p.allowed


@pytest.mark.parametrize("key,value,words", [
    ("filter_order", 0, "[1, 8]"),
    ("filter_order", 9, "[1, 8]"),
    ("filter_order", 2.5, "integer"),
    ("cutoff_hz", 0.0, "(0,"),
    ("cutoff_hz", 2e4, "10000"),
    ("filter", "bessel", "butterworth"),
])
def test_bad_sensor_filter(default_dict, key, value, words):
    default_dict["sensors"] = [{"name": "g", "kind": "gyro", key: value}]
    (p,) = only_field(problems_of(default_dict), f"sensors[0].{key}")
    assert words in p.allowed


def test_unfiltered_sensor_takes_no_order(default_dict):
    default_dict["sensors"] = [{"name": "g", "kind": "gyro", "filter": "none", "filter_order": 2}]
    (p,) = only_field(problems_of(default_dict), "sensors[0].filter_order")
    assert "remove it" in p.allowed


def test_sensor_filter_defaults_per_kind(default_dict):
    default_dict["sensors"] = [{"name": "g", "kind": "gyro"},
                               {"name": "a", "kind": "accelerometer", "x": 0.05, "y": 0.3, "cutoff_hz": 50.0},
                               {"name": "b", "kind": "accelerometer", "x": 0.05, "y": -0.3, "filter": "none"}]
    cfg = config.from_dict(default_dict, "test.toml")
    assert [(s.filter_order, s.cutoff_hz, s.filtered) for s in cfg.sensors] == [(2, 30.0, True), (4, 50.0, True),
                                                                               (0, 30.0, False)]
