"""Every notebook in notebooks/ executes without a cell error, in quick mode (JAXBED_QUICK=1)."""

import os
import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# Notebooks that run more than they compile (fits, finite differences) get XLA:CPU's LLVM
# optimisation back (level 1; the suite compiles at level 0, tests/conftest.py): 05 takes
# 225 s at level 1 and 374 s at level 0 here.
OPTIMISED = {"05_differentiable_beds.ipynb"}
OPTIMISATION = "--xla_backend_optimization_level"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    monkeypatch.setenv("JAXBED_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    paths = [str(ROOT), os.environ.get("PYTHONPATH")]  # the kernel imports jaxbed from the checkout
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))
    if path.name in OPTIMISED:
        flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if OPTIMISATION not in f]
        monkeypatch.setenv("XLA_FLAGS", " ".join(flags + [f"{OPTIMISATION}=1"]))
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError, naming the cell, on any error
