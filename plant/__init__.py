"""The physical plant: electrohydraulic actuators (Eq 1-13) and the 7-DOF full bus (Eq 22-27).

- parameters: loading and checking ``data/*.toml``.
- equilibrium: static equilibrium of the bus and of the loaded rig.
- on_road: the bus driven directly by four road profiles ("on the road" mode).
- linear: linearisation and modal analysis.
- channels: names and units of the output channels.
- road: road profiles (ISO 8608 generation, IRI, wheel inputs); profile files are in ``rpc.io``.
- units: text parsers for quantities with units ("55mph", "500m", "170in/mi", "0.5-50Hz", "2%").
The closed-loop rig (plant + inner loops) is :class:`innerloop.Rig`.
"""

from .channels import CORNERS, RIG_CHANNELS, ROAD_CHANNELS, SPINDLE_CHANNELS
from .equilibrium import EquilibriumError, bus_equilibrium, rig_equilibrium
from .parameters import (ActuatorParameters, BusParameters, ParameterError, RigSettings, default_actuator,
                         default_bus, default_rig_settings, load_actuator, load_bus, load_rig_settings)

__all__ = ["CORNERS", "RIG_CHANNELS", "ROAD_CHANNELS", "SPINDLE_CHANNELS", "EquilibriumError",
           "bus_equilibrium", "rig_equilibrium", "ActuatorParameters", "BusParameters",
           "ParameterError", "RigSettings", "default_actuator", "default_bus", "default_rig_settings",
           "load_actuator", "load_bus", "load_rig_settings"]
