"""The plant over the flight envelope (issue "The pair across the flight envelope", item 1):
the affine model against full rebuilds, the plant FMU's inputs mach and altitude in both
runtimes, and the refusal outside the envelope."""

from __future__ import annotations

import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from builder import config
from builder.config.atmosphere import standard_atmosphere
from builder.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------------------
# the model
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def reference():
    """The default wing at its reference point and a 30-mode reduction (the plant FMU's size)."""
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.control.parametric import parametric_model
    from builder.control.reduction import modal_reduction
    from builder.fe.structure import build_structure
    cfg = config.load_default()
    s0 = build_structure(cfg)
    model = build_aeroelastic(cfg, structure=s0)
    red = modal_reduction(model, 30)
    return cfg, s0, model, red, parametric_model(model, red)


def test_the_runtime_atmosphere_is_the_builders():
    sys.path.insert(0, str(ROOT / "fmu_src"))
    try:
        import smartwing_fmu_common as common
    finally:
        sys.path.pop(0)
    for z in np.linspace(0.0, 86000.0, 173):
        air = standard_atmosphere(float(z))
        rho, a = common.atmosphere(float(z))
        assert rho == pytest.approx(air.density, rel=1e-13) and a == pytest.approx(air.speed_of_sound, rel=1e-13)


def test_the_atmosphere_matches_the_1976_standard_tables():
    # U.S. Standard Atmosphere 1976, Table I (geometric altitude): density and speed of sound
    # at 30 km and 40 km, to the tables' 5 digits
    for z, rho, a in ((30000.0, 1.8410e-2, 301.71), (40000.0, 3.9957e-3, 317.19)):
        air = standard_atmosphere(z)
        assert air.density == pytest.approx(rho, rel=2e-4) and air.speed_of_sound == pytest.approx(a, rel=1e-4)


def _projection_rounding(A, T, L) -> np.ndarray:
    """(n, n) the standard deviation bound, in units of u, of the rounding error of the
    projection L^T (A T) of a sparse matrix A computed in floating point (see below)."""
    import scipy.sparse as sp
    A = abs(sp.csr_matrix(A))
    n_r = int(np.diff(A.indptr).max())            # the most terms in one sum of A T
    S = np.sqrt((L ** 2).T @ (A @ np.abs(T)) ** 2)
    return np.sqrt(2 * (n_r + 1) / 3) * S


def test_at_the_reference_the_affine_model_is_the_reduction(reference):
    """At the reference point the affine operators are the reduction's: K_s + theta_K K_1
    against Lambda = L^T ((K_d + K_Ad) T), C_s + theta_C C_1 against L^T (C T); the same
    projections of the same sparse matrices, taken in another order (two projections summed
    against one projection of the sum), so they agree to the rounding of the projection,
    elementwise, and that rounding is the tolerance.

    Its derivation.  An entry of A T is a sum of at most n_r products (n_r: the most
    nonzeros in a row of A, 333 on the default wing); for a low mode the sum cancels
    (K T = M T Lambda), so its rounding is not relative to the result but to
    sum |A_im| |T_mk| = (|A| |T|)_ik: each of the n_r multiplications and n_r additions
    errs by at most u times that (u = 2^-53), and independent rounding errors add as a
    random walk (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., Sec. 2.8):
    a standard deviation of at most sqrt(2 n_r / 3) u (|A| |T|)_ik (u / sqrt(3) for an error
    uniform in [-u, u]); the sum of A's two parts adds one rounding per term (n_r + 1).
    Projected, sum_i L_ij e_ik has the standard deviation
    sigma_jk = sqrt(2 (n_r + 1) / 3) u sqrt(sum_i L_ij^2 (|A| |T|)_ik^2)
    (_projection_rounding).  The difference of two such computations: sqrt(2) sigma; the
    tolerance is 6 of these (a sum of thousands of small independent errors is nearly
    Gaussian: 2e-9 per entry to exceed it), plus the reduction's zeroing of entries below
    1e-12 max |Lambda| (builder.control.reduction).  On the default wing
    |L|^T |K| |T| is 1e9 max |Lambda|, sigma reaches 6e-8 max |Lambda| and the tolerance
    5.3e-7 max |Lambda| (for C_chi 4.8e-8 max |C_chi|): the rounding the former fixed
    1e-9 relative ignored.  Measured differences 9.7e-10 to 1.6e-9 max |Lambda| (1.2 % of
    the tolerance), from run to run of one machine and one BLAS thread: the rounding moves
    with the arrays' alignment in memory, i.e. with what ran before in the same process,
    which is why the fixed 1e-9 failed in some runs of the suite and passed alone.

    What it still catches: a wrong affine term.  The aerodynamic part of Lambda is 11 times
    max |Lambda| on the default wing, so theta_K wrong by 3e-8 relative or more (measured:
    2e-8 gives 0.79 of the tolerance), or any wrong face count, projection or sign, fails."""
    cfg, _, model, red, par = reference
    at = par.at(model.flight)
    u = np.finfo(float).eps / 2
    T, L = red.right, red.left
    scale = np.abs(red.stiffness).max()
    tol = 6 * np.sqrt(2) * u * _projection_rounding(abs(model.stiffness) + abs(model.stiffness_aero), T, L)
    assert np.all(np.abs(at.stiffness - red.stiffness) <= tol + 1e-12 * scale)
    tol = 6 * np.sqrt(2) * u * _projection_rounding(abs(model.damping_aero) + abs(model.damping_structural), T, L)
    assert np.all(np.abs(at.damping - red.damping) <= tol)
    assert at.roll_a == pytest.approx(red.roll_a, rel=1e-12)
    assert np.allclose(at.roll_input, red.roll_input, rtol=1e-12)
    assert at.trim_voltage == pytest.approx(red.trim_voltage, rel=1e-12)


@pytest.mark.parametrize("mach, altitude", [(1.6, 46000.0), (2.0, 30000.0 + 8000.0)])
def test_the_affine_plant_agrees_with_a_full_rebuild(reference, mach, altitude):
    """Against the wing rebuilt at the condition (its own trim, deformed structure, piston
    matrices and flutter sweep): flutter q and frequency within 1 %, the lowest aeroelastic
    eigenvalues within 1 % (of |s|), the trim voltage within 2 % (the issue's tolerances;
    the model keeps the reference's deformed geometry, which moves the numbers by ~1e-3)."""
    from builder.aero.aeroelastic import build_aeroelastic
    from builder.aero.flutter import flutter_analysis, pencil_eigenvalues
    from builder.control.parametric import flight_condition, flutter_boundary
    from builder.control.reduction import modal_reduction
    cfg, s0, _, _, par = reference
    fl = flight_condition(mach, altitude)
    full = build_aeroelastic(replace(cfg, flight=fl), structure=s0)
    fa = flutter_analysis(full, verify=False)
    q_f, f_f = flutter_boundary(par, fl)
    assert q_f == pytest.approx(fa.flutter_q, rel=1e-2)
    assert f_f == pytest.approx(fa.flutter_frequency, rel=1e-2)
    s_full = pencil_eigenvalues(full.mass, full.stiffness, full.aero.stiffness_unit, full.aero.damping_unit,
                                full.lam, full.g, n_modes=6, C0=full.damping_structural)
    s_par = par.eigenvalues(fl)
    for s in s_full[:6]:
        assert np.min(np.abs(s_par - s)) <= 1e-2 * abs(s), s
    assert par.at(fl).trim_voltage == pytest.approx(modal_reduction(full, 10).trim_voltage, rel=2e-2)


def test_the_design_reduced_at_a_condition_is_block_diagonal(reference):
    from builder.control.parametric import flight_condition
    _, _, _, _, par = reference
    fl = flight_condition(1.8, 36000.0)
    red = par.reduced_at(fl)
    Lam = red.stiffness
    off = Lam.copy()
    i = 0
    while i < red.n_modes:                     # blank the 1 x 1 and 2 x 2 diagonal blocks
        k = 2 if i + 1 < red.n_modes and red.eigenvalues[i].imag > 0 else 1
        off[i:i + k, i:i + k] = 0.0
        i += k
    assert np.abs(off).max() <= 1e-8 * np.abs(Lam).max()
    # the same eigenvalues as the projected operator it diagonalises
    assert np.allclose(np.sort_complex(np.linalg.eigvals(Lam)), np.sort_complex(np.linalg.eigvals(
        par.at(fl).stiffness)), rtol=1e-8)


def test_the_aeroelastic_twist_is_refused_by_the_model(reference):
    from builder.control.parametric import EnvelopeError, parametric_model
    _, _, model, red, _ = reference
    roll = replace(model.roll, twist_stiffness="aeroelastic")
    with pytest.raises(EnvelopeError, match="twist_stiffness"):
        parametric_model(replace(model, roll=roll), red)


# ------------------------------------------------------------------------------------
# the case file
# ------------------------------------------------------------------------------------

def _with(envelope: dict, **extra):
    import tomllib
    data = tomllib.loads(config.default_path().read_text())
    data["envelope"] = envelope
    for k, v in extra.items():
        data[k] = {**data.get(k, {}), **v}
    return config.from_dict(data, "case.toml")


@pytest.mark.parametrize("envelope, field", [
    ({"mach": [1.2, 2.0]}, "envelope.mach"),
    ({"mach": [2.0, 1.8]}, "envelope.mach"),
    ({"altitude": [30000.0, 90000.0]}, "envelope.altitude"),
    ({"altitude": "high"}, "envelope.altitude"),
    ({"grid": [1, 5]}, "envelope.grid"),
    ({"map_margin": -1.0}, "envelope.map_margin"),
    ({"mach": [1.6, 1.9]}, "flight.mach"),
    ({"altitude": [31000.0, 40000.0]}, "flight.altitude"),
    ({"speed": 3}, "envelope.speed"),
])
def test_a_bad_envelope_is_named(envelope, field):
    with pytest.raises(ConfigError) as exc:
        _with(envelope)
    assert field in {p.field for p in exc.value.problems}, str(exc.value)


def test_the_envelope_refuses_the_aeroelastic_twist_and_explicit_air():
    with pytest.raises(ConfigError, match="roll.twist_stiffness"):
        _with({}, roll={"twist_stiffness": "aeroelastic"})
    import tomllib
    data = tomllib.loads(config.default_path().read_text())
    data["flight"] = {"mach": 2.0, "density": 0.0184, "speed_of_sound": 301.7}
    with pytest.raises(ConfigError, match="given by altitude"):
        config.from_dict(data, "case.toml")


def test_the_default_case_has_the_stated_envelope():
    env = config.load_default().envelope
    assert env.enabled and env.mach == (1.6, 2.0) and env.altitude == (30000.0, 46000.0)


# ------------------------------------------------------------------------------------
# the plant FMU
# ------------------------------------------------------------------------------------

def _plant_terms(build_dir):
    """The plant FMU's shipped terms (smartwing_data.bin of the native build)."""
    import zipfile
    from builder.fmi.interface import read_model_data
    with zipfile.ZipFile(Path(build_dir) / "smartwing_plant.fmu") as z:
        return read_model_data(z.read("resources/smartwing_data.bin"))


def _arrays_at(d, mach, altitude, keys=("A", "B", "c", "V_trim", "C_out", "D_out", "y0")):
    """The plant arrays at (mach, altitude) from the terms and the builder's flight basis
    (independent of the runtimes' atmosphere and assembly)."""
    from builder.control.parametric import flight_condition, flight_parameters
    P = int(d["n_terms"][0, 0])
    ref = d["flight_reference"].ravel()
    fl = flight_condition(mach, altitude)
    phi = np.concatenate([[1.0], flight_parameters(fl) / ref[:3] - 1.0, [ref[3] / fl.velocity - 1.0]])
    out = {}
    for k in keys:
        X = d[k]
        X = X.reshape(P, X.shape[0] // P, X.shape[1])
        out[k] = np.tensordot(phi, X, axes=1)
    return out


def _run_plant(path, schedule, h, n, V, names=None):
    """Step the plant FMU (FMI 2.0 or 3.0) alone with held voltages V and the flight
    condition of schedule(k) = (mach, altitude) over step k; returns the outputs `names`
    (default: every FMI 2.0 scalar output but sample_index) per step (n, ny) and names."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(path))
    fmi3 = md.fmiVersion.startswith("3")
    unzip = extract(str(path))
    f = (FMU3Slave if fmi3 else FMU2Slave)(guid=md.guid, unzipDirectory=unzip,
                                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = names or [v.name for v in md.modelVariables if v.causality == "output" and v.name != "sample_index"]
    volts = [vr["V"]] if fmi3 else [vr["V[1]"], vr["V[2]"]]
    try:
        f.instantiate()
        if fmi3:
            f.enterInitializationMode(startTime=0.0)
        else:
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
        put, get = (f.setFloat64, f.getFloat64) if fmi3 else (f.setReal, f.getReal)
        put([vr["mach"], vr["altitude"]], list(schedule(0)))
        f.exitInitializationMode()
        rows = []
        for k in range(n):
            put(volts, list(V))
            put([vr["mach"], vr["altitude"]], list(schedule(k)))
            f.doStep(k * h, h)
            rows.append(get([vr[o] for o in outs]))
        f.terminate()
    finally:
        f.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return np.array(rows), outs


@pytest.mark.parametrize("backend", ["native", "python"])
def test_the_plant_fmu_steps_the_wing_at_the_condition_it_is_given(request, backend):
    """A climb through three conditions (one change per 40 steps) against the exact ZOH of
    the terms at each condition: the runtime's atmosphere, assembly and discretisation
    reproduce it to round-off (1e-9 of each output's peak)."""
    import scipy.linalg as la
    build = request.getfixturevalue("default_build" if backend == "native" else "python_build")
    d = _plant_terms(request.getfixturevalue("default_build"))
    h, n = 1e-3, 120
    points = [(2.0, 30000.0), (1.7, 38000.0), (1.95, 45000.0)]
    schedule = lambda k: points[min(k // 40, 2)]
    V = (60.0, 58.0)
    got, outs = _run_plant(Path(build) / "smartwing_plant.fmu", schedule, h, n, V)
    N = d["A"].shape[1]
    # the start parameters are all 0 (from rest): x0 = x0_offset at the start condition
    x = _arrays_at(d, *schedule(0), keys=("x0_offset",))["x0_offset"][:, 0]
    want = []
    for k in range(n):
        a = _arrays_at(d, *schedule(k))
        ne = 2
        u = np.zeros(a["B"].shape[1])
        u[:ne] = np.asarray(V) - a["V_trim"][:ne, 0]
        Z = np.zeros((N + u.size + 1,) * 2)
        Z[:N, :N], Z[:N, N:N + u.size], Z[:N, -1] = a["A"] * h, a["B"] * h, a["c"][:, 0] * h
        E = la.expm(Z)
        x = E[:N, :N] @ x + E[:N, N:N + u.size] @ u + E[:N, -1]
        want.append(a["C_out"] @ x + a["D_out"] @ u + a["y0"][:, 0])
    want = np.array(want)
    peak = np.maximum(np.abs(want).max(axis=0), 1e-12)
    err = (np.abs(got - want) / peak).max(axis=0)
    worst = int(np.argmax(err))
    assert err.max() <= 1e-9, (outs[worst], err.max())
    # the condition matters: the roll acceleration differs between the first and last leg
    j = outs.index("roll_rate")
    assert abs(want[-1, j] - want[39, j]) > 1e-3


@pytest.mark.parametrize("backend", ["native", "python"])
@pytest.mark.parametrize("name, value", [("mach", 1.55), ("mach", 2.4), ("altitude", 29000.0),
                                         ("altitude", 50000.0)])
def test_the_plant_fmu_refuses_a_condition_outside_the_envelope(request, backend, name, value):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
        fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free
    build = request.getfixturevalue("default_build" if backend == "native" else "python_build")
    path = Path(build) / "smartwing_plant.fmu"
    md = read_model_description(str(path))
    unzip = extract(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda c, n, status, cat, msg: log.append(msg.decode()))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="p")
    try:
        f.instantiate(callbacks=cb, loggingOn=True)       # pythonfmu passes its messages only with logging on
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(0.0, 1e-3)                     # inside: fine
        before = f.getReal([vr["roll_angle"]])
        f.setReal([vr[name]], [value])
        with pytest.raises(Exception):
            f.doStep(1e-3, 1e-3)
        assert any(name in m and "envelope" in m for m in log), log
        assert f.getReal([vr["roll_angle"]]) == before          # the state is unchanged
    finally:
        try:
            f.terminate()
            f.freeInstance()
        except Exception:
            pass
        shutil.rmtree(unzip, ignore_errors=True)


def test_the_plant_declares_its_flight_inputs_and_their_dependencies(default_build):
    from fmpy import read_model_description
    md = read_model_description(str(Path(default_build) / "smartwing_plant.fmu"))
    v = {x.name: x for x in md.modelVariables}
    assert v["mach"].causality == "input" and v["altitude"].causality == "input"
    assert float(v["mach"].start) == 2.0 and float(v["altitude"].start) == 40200.0
    assert v["altitude"].unit == "m"
    init = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.initialUnknowns}
    # the roll acceleration -a dP + b dV changes with the condition, the roll angle (a state
    # starting at its parameter) does not
    assert {"mach", "altitude"} <= init["roll_acceleration"]
    assert not {"mach", "altitude"} & init["roll_angle"]
    outs = {u.variable.name: u.dependencies for u in md.outputs}
    assert all(not deps for deps in outs.values())              # latched: nothing while stepping


def test_the_fmi3_plant_steps_the_wing_at_the_condition_it_is_given(default_build, fmi3_build):
    """The FMI 3.0 plant along the three-condition climb gives the FMI 2.0 plant's numbers
    (which the test above checks against the exact ZOH of the terms): the same runtime and
    data behind another API, so to round-off (1e-12 of each output's peak)."""
    points = [(2.0, 30000.0), (1.7, 38000.0), (1.95, 45000.0)]
    schedule = lambda k: points[min(k // 40, 2)]
    names = ["roll_rate", "roll_angle", "tip_w_le", "tip_w_te"]
    got, _ = _run_plant(Path(fmi3_build) / "smartwing_plant.fmu", schedule, 1e-3, 120, (60.0, 58.0), names)
    want, outs = _run_plant(Path(default_build) / "smartwing_plant.fmu", schedule, 1e-3, 120, (60.0, 58.0))
    want = want[:, [outs.index(o) for o in names]]
    peak = np.abs(want).max(axis=0)
    assert (np.abs(got - want) / peak).max() <= 1e-12


def test_the_fmi3_plant_refuses_a_condition_outside_the_envelope(fmi3_build):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    path = Path(fmi3_build) / "smartwing_plant.fmu"
    md = read_model_description(str(path))
    unzip = extract(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = []
    f = FMU3Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="p3")
    try:
        f.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: log.append(msg.decode()))
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        f.doStep(0.0, 1e-3)
        f.setFloat64([vr["altitude"]], [50000.0])
        with pytest.raises(Exception):
            f.doStep(1e-3, 1e-3)
        assert any("altitude" in m and "envelope" in m for m in log), log
    finally:
        try:
            f.freeInstance()
        except Exception:
            pass
        shutil.rmtree(unzip, ignore_errors=True)
