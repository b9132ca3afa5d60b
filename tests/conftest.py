"""Shared test setup: XLA:CPU's backend without LLVM optimisation; import jaxbed first, so
float64 is on before any test builds an array; the longest files first, each notebook on its
own, so that the workers finish together; one compilation cache for the session's processes."""

import contextlib
import os
import shutil
import tempfile

import pytest

# The tests compile far more than they run: XLA:CPU's LLVM backend at optimisation level 0
# instead of its default 2 compiles faster (the suite 997 -> 817 s, 1877 -> 1489 core-s here,
# docs/facts.md 'Kernel speed on XLA:CPU'). The code it makes runs slower,
# so the notebook that runs more than it compiles gets level 1 (tests/test_notebooks.py). Set
# before JAX starts; the workers, notebook kernels and subprocesses inherit it; a developer's
# XLA_FLAGS naming it win.
OPTIMISATION = "--xla_backend_optimization_level"
if OPTIMISATION not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPTIMISATION}=0".strip()

from jaxbed.cli import use_legacy_emitters  # noqa: E402  (no JAX import)

use_legacy_emitters()  # as the command does: the suite compiles 15-25 % faster

import jaxbed  # noqa: E402, F401
from jaxbed import engine  # noqa: E402

# The suite's time is mostly XLA compilation, and its processes (the two workers, the notebooks'
# kernels, the subprocesses) compile some of the same programs: a persistent cache for this
# session, of the programs that take over half a second to compile, shares them. Set before the
# workers start (they inherit the environment) and before JAX compiles anything.
CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"


def pytest_configure(config):
    if CACHE_ENV not in os.environ and not hasattr(config, "workerinput"):
        os.environ[CACHE_ENV] = config._jaxbed_cache = tempfile.mkdtemp(prefix="jaxbed-jit-")
        os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"


def pytest_unconfigure(config):
    if getattr(config, "_jaxbed_cache", None):
        shutil.rmtree(config._jaxbed_cache, ignore_errors=True)


@contextlib.contextmanager
def _optimised():
    """The engines built inside compile at LLVM level 1 (`engine.CPU_COMPILER_OPTIONS`): their
    code runs about 5× faster than level 0's (the demo's chunk: 1.1 s against 5.9 s for ten gas
    steps) for 1.4 s more compile (4.8 s against 3.4 s)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(engine.CPU_COMPILER_OPTIONS, OPTIMISATION.lstrip("-"), 1)
        yield


@pytest.fixture(scope="session")
def optimised():
    """`with optimised():` around a run that runs more than it compiles (the tests' beds that
    run for seconds)."""
    return _optimised


# pytest-xdist (--dist loadgroup, --no-loadscope-reorder) hands whole groups to the workers in
# collection order: a long group collected last runs alone while the other worker idles. A
# group is a test file (its module fixtures share their compiled engines), or one notebook
# (each runs in its own kernel). These take longest here (mostly XLA compilation); the others
# keep their order after them.
LONGEST_FIRST = ("05_differentiable_beds.ipynb", "test_coupled.py", "test_ensemble.py",
                 "test_driver.py", "test_calibrate.py", "test_study.py", "test_dem.py",
                 "01_single_collisions.ipynb", "test_collision.py", "02_fluidized_bed.ipynb",
                 "test_gas.py", "test_model.py", "test_simulate.py", "test_lammps_parity.py")


def _group(item) -> str:
    notebook = item.callspec.params.get("path") if hasattr(item, "callspec") else None
    return notebook.name if item.path.name == "test_notebooks.py" else item.path.name


def pytest_collection_modifyitems(items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    items.sort(key=lambda item: rank.get(_group(item), len(rank)))  # stable within a group
