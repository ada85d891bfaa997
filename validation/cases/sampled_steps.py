"""The sampled-data RSS-LQR holds the paper's manoeuvre at the steps and orderings importers use.

The default wing's committed pair (fmus/, built for [fmu] step_size = 1 ms); for each
communication step h (1, 5 and 10 ms; fast: 2 ms) and each host ordering of
builder.config.ORDERINGS the native pair is co-simulated by builder.fmi.cosim: the
controller designs its law for h at its first doStep and finds the timing class itself
(issue "The pair holds in every host").  Reference: the paper's requirement, the 1.5 rad/s roll held (value: the
largest |P/P_d - 1| after 2 s over every (h, ordering); tolerance 1 %, the issue's
figure), with the first two modes below 10 % of their initial amplitude after 1 s: not met
at 5 ms (Jacobi, OMSimulator: 10.1 %) and 10 ms (12.6 %, 11.8 %, 25 %) by the controller that
holds against truth plants of every mode below 5 kHz (docs/model.md, "Margins").
Details: per run the roll error, the envelopes and the peak voltages; the stability
map's largest stable step of each (law, ordering) for the default step.
"""

from __future__ import annotations

import functools

import numpy as np

from builder.config import ORDERINGS
from builder.fmi.cosim import MODE_AMPLITUDE, cosimulate

from ..common import CaseResult

NAME = "sampled_steps"
SUMMARY = "one FMU pair at 1, 5, 10 ms under four host orderings: 1.5 rad/s held, modes decay"
SOURCE = "the paper's manoeuvre requirement (Figs 13-17); issues 'Sampled-data RSS design', 'The pair holds in every host'"
TOLERANCE = 0.01


@functools.lru_cache(maxsize=2)
def runs(fast: bool) -> dict:
    import json
    from .cosim_roll import fmu_dir
    steps = (2e-3,) if fast else (1e-3, 5e-3, 1e-2)
    out = {}
    d = fmu_dir()
    s = json.loads((d / "build_summary.json").read_text())
    for h in steps:
        for master in ORDERINGS:
            r = cosimulate(d, 4.0, h, master=master, record=("roll_rate",))
            m = cosimulate(d, 1.5, h, master=master, record=("chi[1]", "chi[2]"),
                           plant_parameters={"roll_rate_0": 1.5, "chi_0[1]": MODE_AMPLITUDE,
                                             "chi_0[2]": MODE_AMPLITUDE})
            late = m.time >= 1.0
            peak = lambda res: float(np.nanmax(np.abs(res.values[:-1, [res.names.index("V[1]"),
                                                                        res.names.index("V[2]")]])))
            out[(h, master)] = {
                "roll_error_after_2s": float(np.max(np.abs(r["roll_rate"][r.time >= 2.0] / 1.5 - 1))),
                "mode_envelope_after_1s": [float(np.max(np.abs(m[f"chi[{i}]"][late])) / MODE_AMPLITUDE)
                                           for i in (1, 2)],
                "peak_voltage_roll_V": peak(r), "peak_voltage_modes_V": peak(m),
                "stability_map": {law: {mm: v["largest_stable_step_s"] for mm, v in per.items()}
                                  for law, per in s["stability_map"].items()}}
    return out


def run(fast: bool = False) -> CaseResult:
    r = runs(fast)
    worst = max(v["roll_error_after_2s"] for v in r.values())
    env = max(max(v["mode_envelope_after_1s"]) for v in r.values())
    passed = worst <= TOLERANCE and env <= 0.1
    table = [{"step_ms": h * 1e3, "master": m, **{k: v for k, v in d.items() if k != "stability_map"}}
             for (h, m), d in sorted(r.items())]
    return CaseResult(NAME, "max |P/P_d - 1| after 2 s over every step and ordering (sampled law)", worst, 0.0,
                      TOLERANCE, "-", passed,
                      {"runs": table, "largest_stable_step_s": next(iter(r.values()))["stability_map"],
                       "max_mode_envelope_after_1s": env})
