"""A rendering-free drop-in for the Matterport3D Simulator's ``MatterSim``.

The same names, call shapes (batched v0.2+ and scalar v0.1), defaults,
geometry (bit for bit) and errors as the C++ simulator, on its navigation
graphs; ``rgb`` and ``depth`` are zero images, and rendering is refused.
Part of the ``cosmo-vln`` distribution; see ``cosmo``'s README.
"""

from cosmo._native import SimState, Simulator, ViewPoint

__all__ = ["SimState", "Simulator", "ViewPoint"]
