"""Sources of the smartwing FMU slaves (copied into each FMU's resources by builder.export).

Not imported by the builder: the slaves run inside the importing tool's Python, with only
the standard library, numpy and pythonfmu.
"""
