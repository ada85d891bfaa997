"""smartwing-fmu builder: the offline pipeline from a wing case to FMUs.

Data flow (a module imports only from the steps before it)::

    config -> mesh -> materials -> element -> assembly -> structure -> aero -> roll
    -> deformed -> aeroelastic (-> flutter) -> reduction -> rss -> design
    -> fmu_interface -> export -> cosim (-> modes)
"""

__version__ = "0.1.0"
