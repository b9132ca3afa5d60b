"""Shared test setup: XLA:CPU's backend at a lower optimisation level; import jaxbed first, so
float64 is on before any test builds an array; the longest files first, so that the workers
finish together; one compilation cache for the session's processes."""

import os
import shutil
import tempfile

# The tests compile far more than they run: XLA:CPU's LLVM backend at optimisation level 1
# instead of its default 2 compiles faster (≈ 8 % less CPU for a coupled chunk's compilation
# here, docs/facts.md) and every test passes as at level 2. (Level 0: 389 s, but then the rerun after a buffer
# re-allocation and the run with ample buffers from the start, two programs, round apart by
# 6e-9 over 1 ms of a falling pile, beyond `test_driver._same`.) Set before JAX starts; the
# workers, notebook kernels and subprocesses inherit it; a developer's XLA_FLAGS naming it win.
OPTIMISATION = "--xla_backend_optimization_level"
if OPTIMISATION not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPTIMISATION}=1".strip()

import jaxbed  # noqa: E402, F401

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

# pytest-xdist (--dist loadfile) hands whole files to the workers in collection order: a long
# file collected last runs alone while the other worker idles. These take longest here
# (mostly XLA compilation); the others keep their order after them.
LONGEST_FIRST = ("test_notebooks.py", "test_study.py", "test_coupled.py", "test_ensemble.py",
                 "test_gradients.py", "test_driver.py", "test_simulate.py", "test_model.py",
                 "test_collision.py", "test_dem.py")


def pytest_collection_modifyitems(items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable within a file
