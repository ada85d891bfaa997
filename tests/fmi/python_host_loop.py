"""The Python-host path, looped: run as a script by tests/fmi/test_memory.py in a subprocess
with libasan and tests/fmi/c/dlclose_guard.c preloaded, on FMUs whose binaries are built
from their sources/ under AddressSanitizer and UBSan.

usage: python_host_loop.py FMU_DIR LOOPS COSIMS

fmpy (FMU2Slave or FMU3Slave, from the modelDescription) instantiates, runs, resets and
frees each FMU of FMU_DIR LOOPS times, cycling through the call sequences the FMI standard
allows (below), then builder.fmi.cosim.cosimulate co-simulates the pair COSIMS times (the
project's own host, which unloaded each library twice before).  Any FMI call that fails
raises; the script prints one line per FMU and one for the co-simulations, then "done".
"""

import shutil
import sys
from ctypes import byref
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

H = 1e-3


class Host:
    """One fmpy instance with the FMI 2.0 / 3.0 differences in one place."""

    def __init__(self, md, unzip, name):
        self.fmi3 = md.fmiVersion.startswith("3")
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.f = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                     instanceName=name)
        self.outs = [v.valueReference for v in md.modelVariables if v.causality == "output"
                     and v.type in ("Real", "Float64") and not getattr(v, "dimensions", None)]
        self.t = 0.0

    def instantiate(self, logging=False):
        if self.fmi3:
            self.f.instantiate(loggingOn=logging, logMessage=lambda env, status, category, message: None)
        else:
            self.f.instantiate(loggingOn=logging)

    def enter_init(self):
        if self.fmi3:
            self.f.enterInitializationMode(startTime=0.0)
        else:
            self.f.setupExperiment(startTime=0.0)
            self.f.enterInitializationMode()
        self.t = 0.0

    def init(self):
        self.enter_init()
        self.f.exitInitializationMode()

    def steps(self, n):
        for _ in range(n):
            self.f.doStep(self.t, H)
            self.t += H
        return (self.f.getFloat64 if self.fmi3 else self.f.getReal)(self.outs)

    def state_round_trip(self):
        """getFMUstate (also into the state it returned), setFMUstate, serialise and
        deserialise, freeFMUstate (also of a state already freed: *state is NULL)."""
        f, t0 = self.f, self.t
        get_into = f.fmi3GetFMUState if self.fmi3 else f.fmi2GetFMUstate
        deserialize = f.deserializeFMUState if self.fmi3 else f.deSerializeFMUstate
        s = f.getFMUState()
        blob = f.serializeFMUState(s)
        get_into(f.component, byref(s))                   # overwrites the state block in place
        first = self.steps(3)
        f.setFMUState(s)
        self.t = t0
        assert self.steps(3) == first, "setFMUstate did not restore the state"
        s2 = deserialize(blob)
        f.setFMUState(s2)
        self.t = t0
        assert self.steps(3) == first, "the deserialized state differs"
        f.freeFMUState(s2)
        f.freeFMUState(s)
        f.freeFMUState(s)                                 # a NULL state: allowed, nothing to free

    def free(self):
        self.f.freeInstance()                             # fmpy: fmiXFreeInstance, then dlclose


def sequence(k, md, unzip, i):
    """Call sequence k of the cycle (each ends with the instance freed)."""
    a = Host(md, unzip, f"i{i}")
    if k == 0:      # the plain run, a second instance of the same library alive meanwhile
        b = Host(md, unzip, f"j{i}")
        a.instantiate()
        b.instantiate()
        a.init()
        b.init()
        assert a.steps(5) == b.steps(5), "two instances differ"
        a.f.terminate()
        a.free()                                          # b's library handle stays loaded
        b.steps(2)
        b.f.terminate()
        b.free()
    elif k == 1:    # free without terminate, in Step Mode
        a.instantiate()
        a.init()
        a.steps(4)
        a.free()
    elif k == 2:    # free right after instantiate; then free in Initialization Mode
        a.instantiate()
        a.free()
        a = Host(md, unzip, f"k{i}")
        a.instantiate()
        a.enter_init()
        a.free()
    elif k == 3:    # FMU state round trips, then reset, re-initialise, terminate, reset, free
        a.instantiate()
        a.init()
        a.steps(5)
        a.state_round_trip()
        a.f.reset()
        a.init()
        a.steps(2)
        a.f.terminate()
        a.f.reset()
        a.free()
    elif k == 4:    # debug logging switched on and off; reset from Step Mode (twice) and from
        a.instantiate(logging=True)                       # Initialization Mode; re-initialise
        a.f.setDebugLogging(True, ["logAll"])
        a.init()
        a.steps(3)
        a.f.setDebugLogging(False, [])
        a.f.reset()
        a.f.reset()
        a.enter_init()
        a.f.reset()
        a.init()
        first = a.steps(3)
        a.f.reset()
        a.init()
        assert a.steps(3) == first, "reset did not restore the start"
        if not a.fmi3:                                    # FMI 2.0: Terminate in Initialization Mode
            a.f.reset()
            a.enter_init()
        a.f.terminate()
        a.free()
    else:           # refused calls (logged, no state change), then a normal run
        a.instantiate(logging=True)
        for call in (lambda: a.f.doStep(0.0, H), a.f.exitInitializationMode, a.f.terminate):
            try:
                call()
            except Exception:
                pass
            else:
                raise AssertionError("a call in the wrong state was accepted")
        a.init()
        a.steps(2)
        a.f.terminate()
        a.free()


def main():
    fmu_dir, loops, cosims = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    for name in ("smartwing_plant.fmu", "smartwing_controller.fmu"):
        md = read_model_description(str(fmu_dir / name))
        unzip = extract(str(fmu_dir / name))
        try:
            for i in range(loops):
                sequence(i % 6, md, unzip, i)
        finally:
            shutil.rmtree(unzip, ignore_errors=True)
        print(f"{name}: FMI {md.fmiVersion}, {loops} loops")
    from builder.fmi.cosim import cosimulate
    for i in range(cosims):
        r = cosimulate(fmu_dir, 0.05, H, master="jacobi" if i % 2 else "gauss-seidel")
        assert r.steps == 50
    print(f"cosimulate: {cosims} runs")
    print("done")


if __name__ == "__main__":
    main()
