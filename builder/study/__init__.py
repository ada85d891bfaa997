"""Parameter studies and robustness of the smart wing on Dask: ``smartwing study FILE``.

A study file (TOML) names a base case, the fields it varies (any case-file field by its
dotted name) and a design:

    [study]
    name = "mach_altitude"
    base = "default"              # "default", a shipped case ("paper_wing_16") or a path
    mode = "cases"                # "cases": every case its own design | "robustness"
    design = "grid"               # "grid" | "latin_hypercube" | "monte_carlo"
    samples = 20                  # latin_hypercube, monte_carlo
    seed = 1                      # latin_hypercube, monte_carlo
    flutter_points = 30           # points of each case's flutter sweep
    cosimulate = false            # robustness: also co-simulate the FMUs (below)

    [base]                        # fixed changes to the base case, by dotted name
    "mesh.chordwise" = 4

    [[vary]]
    field = "flight.mach"         # dotted name; list entries by index from 0:
    values = [1.5, 2.0, 2.5]      #   "layers.1.skew_deg" (or "layers[1].skew_deg")
    [[vary]]
    field = "flight.altitude"
    range = [8000.0, 14000.0]     # grid: with points = N (linspace); latin_hypercube: uniform
    points = 4
    # monte_carlo: distribution = "normal" with mean, std; or "uniform" with range

Every case's configuration is validated before any work starts: an unknown field, a
list index beyond the base case's entries, or a value outside the field's valid range is
refused with the configuration's own field message (ConfigError / StudyError).

Outputs per case (mode "cases"): the flutter dynamic pressure and frequency, the
divergence dynamic pressure, the margin q_F / q - 1 at the flight point, the flutter
altitude at the case's Mach number, the trim voltage and tip twist, the case's own
RSS-LQR design (closed-loop max Re of the continuous law, spectral radius of the
sampled loop that the FMUs run, peak voltage of the design report's runs, its failed
checks), the wall time; a failed case records its error and the study goes on.

Robustness (mode "robustness"): the nominal controller (the base case's design, built
once) against perturbed plants (the varied fields may change the plant only: flight,
materials, layer thickness and angles, damping, aero, roll).  The controller measures
the plant's motion through its modal filter chi_nom = L_nom^T M_nom q, so a perturbed
plant q = T_p chi_p is seen as chi_nom = W chi_p, W = L_nom^T M_nom T_p (W = I for the
nominal plant).  With the measured derivative m = C_W x_p', C_W = diag(1, W, W), the
continuous law u = -K m closes to

    x_p' = (A_p - B_p (I + K C_W B_p)^-1 K C_W A_p) x_p,

and the sampled law of builder.control.sampled (u_k = -K_x x^_k - K_u u_k-1 with the controller's
reconstruction x^_k = G (m_k - B u_held)) closes on the exact ZOH (Phi_p, Gamma_p) of
the plant (closed_loop_sampled).  Both on the perturbed plant reduced to the nominal
number of modes and on a higher-order one (3 x the modes).  With cosimulate = true the
plant FMU is rebuilt per case (outputs in the nominal modal coordinates, W) and
co-simulated with the nominal controller FMU: the roll-rate error after 2 s.

Execution: a dask.distributed LocalCluster of N single-threaded worker processes, or
the cluster at a scheduler address (the same code path: a Client).  Rows are appended to
DIR/rows.jsonl as they finish (a killed study restarts and computes only the missing
rows, matched by the hash of each case's full configuration); at the end DIR/results.parquet
and DIR/results.csv hold one row per case in case order, and the plots are written.
The undeformed finite-element model (geometry, mesh, layers, electrodes, boundary and
materials) is built once per worker and reused by the cases that share it.

Data flow: on top of the pipeline (config -> fe -> aero -> control -> fmi); it may
import every stage, and none imports it but the command line.  ``spec`` (study files), ``cases`` (one case on a
worker), ``cluster`` (the Dask runner and the results table), ``plots``.
"""

from .cases import (STRUCTURE_CACHE, cached_aeroelastic, case_hash, check_worker_memory, nominal_fmus, run_case,
                    state_feedback, structure_key)
from .cluster import (CSV_FILE, PARQUET_FILE, ROWS_FILE, SCHEDULER_TIMEOUT_S, columns, progress_bar, read_rows,
                      read_table, run_study, write_table)
from .plots import FIELD_UNITS, field_label, plot_study
from .spec import (DESIGNS, DISTRIBUTIONS, HIGHER_ORDER_FACTOR, MAX_CASES, MODES, PLANT_ONLY, STUDY_KEYS, Study,
                   StudyError, Variation, load_study, set_field)
from ..control.robustness import closed_loop_continuous, closed_loop_sampled, measurement_map, nominal_controller
