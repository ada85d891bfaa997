"""smartwing-fmu builder: the offline pipeline from a wing case to FMUs.

Data flow (a module imports only from the steps before it)::

    config -> mesh -> materials -> element -> assembly -> structure
    (-> aero -> roll -> deformed structure -> reduction -> RSS design -> FMU export
     -> co-simulation, in later steps)
"""

__version__ = "0.1.0"
