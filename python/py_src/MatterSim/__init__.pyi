# The classes are defined in cosmo._native (where they live at runtime, with
# __module__ "MatterSim"); their stubs are in cosmo/_native.pyi.
from cosmo._native import SimState as SimState
from cosmo._native import Simulator as Simulator
from cosmo._native import ViewPoint as ViewPoint

__all__ = ["SimState", "Simulator", "ViewPoint"]
