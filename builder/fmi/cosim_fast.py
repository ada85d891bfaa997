"""The stepping loop of builder.fmi.cosim for an FMI 2.0 pair without an injector (cosim's
_loop, the same FMI calls in the same order, and the same results to the last bit), with
no copy, no allocation and no Python call per step besides the FMI calls: the plant's
outputs are read straight into row k of a preallocated array and the controller's inputs
set from its front, the voltages read into and set from a row of another, through
prototypes of the FMI functions that take the value buffer as a plain address."""

from __future__ import annotations

import ctypes

import numpy as np


_GET_SET2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_DO_STEP2 = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def _raw2(inst, name: str, proto):
    """An FMI 2.0 function of inst (a cosim._Instance) as proto: its value buffer a plain
    address (an int), so that a call can point it at any row of a preallocated array."""
    return proto(ctypes.cast(inst.fmu._functions[name], ctypes.c_void_p).value)


def fast_loop(steps, h, plant, ctrl, vrs, n_link, Y, V, ip, bound, itip, ordering, noise_ops=None,
              flight_ops=None, *, check, watch, tip_bound):
    """_loop for FMI 2.0 without an injector: the same calls in the same order, the plant's
    outputs read straight into row k of Y (steps + 1, len(order)) and the controller's
    inputs set from its front, the voltages read into and set from row k of V (the
    voltages held over step k; V[steps] = NaN): no copy, no allocation and no Python
    call per step besides the six FMI calls (the status checked inline).  check(status,
    inst, call), watch(y_row, ip, itip, t, h, bound) and tip_bound [m] are cosim's status
    check, divergence watch and tip-deflection bound, passed in so that this module does
    not import the one that calls it."""
    pget, pset = _raw2(plant, "fmi2GetReal", _GET_SET2), _raw2(plant, "fmi2SetReal", _GET_SET2)
    cget, cset = _raw2(ctrl, "fmi2GetReal", _GET_SET2), _raw2(ctrl, "fmi2SetReal", _GET_SET2)
    pstep, cstep = _raw2(plant, "fmi2DoStep", _DO_STEP2), _raw2(ctrl, "fmi2DoStep", _DO_STEP2)
    pc, cc = plant.fmu.component, ctrl.fmu.component
    vr_y, vr_cin, vr_cv, vr_pv = (ctypes.addressof(v) for v in vrs)
    ny, nv = Y.shape[1], V.shape[1]
    y0, v0 = Y.ctypes.data, V.ctypes.data
    yb, vb = 8 * ny, 8 * nv
    yv = memoryview(Y.reshape(-1))
    G, S, D = "fmi2GetReal", "fmi2SetReal", "fmi2DoStep"

    def record(k, t):                           # the plant's outputs at t into Y[k], watched
        st = pget(pc, vr_y, ny, y0 + k * yb)
        if st > 1:
            check(st, plant, G)
        r = k * ny
        if not -bound <= yv[r + ip] <= bound:
            watch(Y[k], ip, itip, t, h, bound)
        for i in itip:
            if not -tip_bound <= yv[r + i] <= tip_bound:
                watch(Y[k], ip, itip, t, h, bound)

    def step_plant(k, t):
        if noise_ops is not None:
            noise_ops[1][:] = noise_ops[2][k + 1]
            check(noise_ops[0](), plant, S)
        if flight_ops is not None:
            flight_ops[1][:] = flight_ops[2][k]
            check(flight_ops[0](), plant, S)
        st = pstep(pc, t, h, 1)
        if st > 1:
            check(st, plant, D)

    def exchange_v(k):                          # the controller's voltages into V[k], set on the plant
        va = v0 + k * vb
        st = cget(cc, vr_cv, nv, va)
        if st > 1:
            check(st, ctrl, G)
        st = pset(pc, vr_pv, nv, va)
        if st > 1:
            check(st, plant, S)

    def set_cin(k):
        st = cset(cc, vr_cin, n_link, y0 + k * yb)
        if st > 1:
            check(st, ctrl, S)

    def ctrl_step(t):
        st = cstep(cc, t, h, 1)
        if st > 1:
            check(st, ctrl, D)

    if ordering in ("gauss-seidel-plant-first", "omsimulator"):
        record(0, 0.0)
        exchange_v(0)
        set_cin(0)
    for k in range(steps):
        t = k * h
        plant.t = ctrl.t = t
        if ordering == "gauss-seidel":
            record(k, t)
            set_cin(k)
            ctrl_step(t)
            exchange_v(k)
            step_plant(k, t)
        elif ordering == "jacobi":
            record(k, t)
            st = cget(cc, vr_cv, nv, v0 + k * vb)
            if st > 1:
                check(st, ctrl, G)
            set_cin(k)
            st = pset(pc, vr_pv, nv, v0 + k * vb)
            if st > 1:
                check(st, plant, S)
            ctrl_step(t)
            step_plant(k, t)
        elif ordering == "gauss-seidel-plant-first":
            step_plant(k, t)
            plant.t = ctrl.t = t + h
            record(k + 1, t + h)
            set_cin(k + 1)
            ctrl_step(t)
            exchange_v(k + 1)
        else:
            ctrl_step(t)
            step_plant(k, t)
            plant.t = ctrl.t = t + h
            exchange_v(k + 1)
            record(k + 1, t + h)
            set_cin(k + 1)
    if ordering in ("gauss-seidel", "jacobi"):
        plant.t = ctrl.t = steps * h
        record(steps, steps * h)
    V[steps] = np.nan
