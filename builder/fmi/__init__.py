"""Stage 4, FMI: the two FMUs of a design, and the master that co-simulates them.

Data flow: ControllerDesign (builder.control) -> FmuData (``content``: the plant's and
the controller's arrays, the real dependencies, the GUIDs) through the one variable table
(``interface``: drives the native data file, the pythonfmu slaves, the XML, the SSP and
the docs) -> binaries (``toolchain``: the C99 runtime of fmu_src/native compiled, cached)
-> FMU zips and the SSP (``package``; ``fmi3`` for FMI 3.0) -> ``build`` (the whole
chain of one case) -> ``publish`` (the atomic move into the output folder).  ``cosim``:
the FMI-conformant co-simulation master on fmpy (``cosim_fast``: its loop for an FMI 2.0
pair), and the same pair in libcosim.

Imports: builder.errors, builder.config, builder.fe, builder.aero, builder.control and
this package only.
"""
