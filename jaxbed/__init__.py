"""jaxbed: differentiable, vectorized CFD-DEM for gas-fluidized beds of adhesive powders.

float64 is the reference precision (docs/model.md; docs/facts.md 'Precision'), so importing jaxbed
enables JAX's 64-bit mode, unless the environment sets JAXBED_PRECISION=float32 (benchmarks and
two-body studies only: bed positions need float64).
"""

import os

import jax

PRECISION = os.environ.get("JAXBED_PRECISION", "float64")
if PRECISION not in ("float64", "float32"):
    raise ValueError(f"JAXBED_PRECISION={PRECISION!r}: must be 'float64' (default) or 'float32'")
jax.config.update("jax_enable_x64", PRECISION == "float64")

from jaxbed import collision, damping, materials, timestep  # noqa: E402
from jaxbed.contact import ContactModel  # noqa: E402
from jaxbed.materials import Material  # noqa: E402

__all__ = ["ContactModel", "Material", "collision", "damping", "materials", "timestep"]
__version__ = "0.1.0"
