"""Stage 3, control: from the aeroelastic model to the controller and its checks.

Data flow: AeroelasticModel (builder.aero) -> ReducedModel (``reduction``: real
nonorthogonal modal coordinates, biorthogonal projection, static correction; Section V)
-> RSSDesign (``rss``: reciprocal state-space LQR with state-derivative feedback;
Section VI) -> SampledLoop (``sampled``: the RSS cost discretised over the hold, both
master orderings, the stability map) -> SensorModel and Estimator (``sensors``,
``estimator``: what the wing's sensors see, the Kalman filter, the truth-plant loop) ->
ControllerDesign (``design``: all of it from the case file, with the spillover check,
frequency responses and the design report).  ``robustness``: the nominal controller on a
perturbed plant; ``modes``: the retained mode shapes for ParaView.

Imports: builder.errors, builder.config, builder.fe, builder.aero and this package only.
"""
