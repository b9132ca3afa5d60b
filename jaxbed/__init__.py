"""jaxbed: differentiable, vectorized CFD-DEM for gas-fluidized beds of adhesive powders.

    model, state = jaxbed.build(jaxbed.load_scene("demo"))
    result = jaxbed.run(model, state, t_end=0.05)
    result.series["pressure_drop"], result.state.gas.eps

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

from jaxbed import analysis, calibrate, collision, io  # noqa: E402
from jaxbed.contact import ContactModel  # noqa: E402
from jaxbed.driver import run  # noqa: E402
from jaxbed.engine import Materials, State  # noqa: E402
from jaxbed.guard import SimulationError  # noqa: E402
from jaxbed.materials import Material  # noqa: E402
from jaxbed.model import Model, build  # noqa: E402
from jaxbed.scenes import Scene, load_scene  # noqa: E402

__all__ = ["ContactModel", "Material", "Materials", "Model", "Scene", "SimulationError", "State",
           "analysis", "build", "calibrate", "collision", "io", "load_scene", "run"]
__version__ = "0.1.0"
