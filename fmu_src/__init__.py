"""The FMUs' own runtimes: native/ (C99, compiled into each native FMU and shipped as its
sources/) and the pythonfmu slaves (copied into each FMU's resources by builder.fmi.package).

Not imported by the builder: the slaves run inside the importing tool's Python, with only
the standard library, numpy and pythonfmu.
"""
