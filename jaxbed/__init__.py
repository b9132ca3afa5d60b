"""jaxbed: differentiable, vectorized CFD-DEM for gas-fluidized beds of adhesive powders.

    model, state = jaxbed.build(jaxbed.load_scene("demo"))
    result = jaxbed.run(model, state, t_end=0.05)
    result.series["pressure_drop"], result.state.gas.eps

float64 is the reference precision (docs/model.md; docs/facts.md 'Precision'), so `import jaxbed`
turns on JAX's 64-bit mode, its one effect on the process; JAXBED_PRECISION=float32 in the
environment opts out (benchmarks and two-body studies only: bed positions need float64). The
public names are imported when first used, so `import jaxbed` (and the command line's checks of
its arguments) costs no JAX import.
"""

import importlib as _importlib
import os as _os
import sys as _sys

PRECISION = _os.environ.get("JAXBED_PRECISION", "float64")
if PRECISION not in ("float64", "float32"):
    raise ValueError(f"JAXBED_PRECISION={PRECISION!r}: must be 'float64' (default) or 'float32'")
if "jax" in _sys.modules:  # imported before jaxbed: set its mode directly
    _sys.modules["jax"].config.update("jax_enable_x64", PRECISION == "float64")
else:  # read by JAX when it is imported
    _os.environ["JAX_ENABLE_X64"] = "1" if PRECISION == "float64" else "0"

_PUBLIC = {  # name: the module that defines it (a module itself when the name is its own)
    "ContactModel": "jaxbed.contact", "Material": "jaxbed.materials",
    "Materials": "jaxbed.state", "State": "jaxbed.state", "Model": "jaxbed.model",
    "build": "jaxbed.model", "run": "jaxbed.driver", "SimulationError": "jaxbed.guard",
    "Scene": "jaxbed.scenes", "load_scene": "jaxbed.scenes",
    "analysis": None, "calibrate": None, "collision": None, "io": None,
}
__all__ = sorted(_PUBLIC)
__version__ = "0.1.0"


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'jaxbed' has no attribute {name!r}")
    home = _PUBLIC[name]
    value = (_importlib.import_module(f"jaxbed.{name}") if home is None
             else getattr(_importlib.import_module(home), name))
    globals()[name] = value
    return value


def __dir__():
    return sorted({*_PUBLIC, "PRECISION", "__version__"})
