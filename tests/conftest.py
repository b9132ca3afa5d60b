"""Shared test setup: import jaxbed first, so float64 is on before any test builds an array;
the longest files first, so that the workers finish together."""

import jaxbed  # noqa: F401

# pytest-xdist (--dist loadfile) hands whole files to the workers in collection order: a long
# file collected last runs alone while the other worker idles. These take longest here
# (mostly XLA compilation); the others keep their order after them.
LONGEST_FIRST = ("test_notebooks.py", "test_study.py", "test_coupled.py", "test_ensemble.py",
                 "test_gradients.py", "test_driver.py", "test_simulate.py", "test_model.py",
                 "test_collision.py", "test_dem.py")


def pytest_collection_modifyitems(items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable within a file
