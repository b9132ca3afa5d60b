"""jaxbed: differentiable, vectorized CFD-DEM for gas-fluidized beds of adhesive powders.

float64 is the reference precision (PHYSICS.md; NOTES.md 'Precision'), so importing jaxbed
enables JAX's 64-bit mode.
"""

import jax

jax.config.update("jax_enable_x64", True)

from jaxbed import collision, damping, materials, timestep  # noqa: E402
from jaxbed.contact import ContactModel  # noqa: E402
from jaxbed.materials import Material  # noqa: E402

__all__ = ["ContactModel", "Material", "collision", "damping", "materials", "timestep"]
__version__ = "0.1.0"
