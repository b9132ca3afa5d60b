"""JAX for the formulas that also run on the host, imported when first used.

The physics that a scene's checks and a run's plan evaluate before anything is compiled (the
materials' pair constants, the Tsuji damping, the Δt of docs/model.md §7, the drag laws, the
adhesion laws' pull-off forces) is written once for any array namespace `xp`, jax.numpy by
default. Their modules take `jnp` from here: it imports jax.numpy at its first attribute
lookup, so that reading, checking and planning a scene (`jaxbed scenes`, `jaxbed studies`,
`jaxbed.load_scene`) imports no JAX. `jax` does the same for `jaxbed.io`, whose records and
checkpoint leaves are read with h5py alone.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any


class _Deferred:
    """A module imported at the first lookup of one of its attributes."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attribute: str) -> Any:
        return getattr(importlib.import_module(self._name), attribute)

    def __repr__(self) -> str:
        return f"<{self._name}, imported when first used>"


jnp = _Deferred("jax.numpy")
jax = _Deferred("jax")


def jax_imported() -> bool:
    """Whether JAX is imported in this process (by jaxbed or by its user)."""
    return "jax" in sys.modules


def is_tracer(value: Any) -> bool:
    """Whether `value` is traced by jit, vmap or grad: never, before JAX is imported."""
    return jax_imported() and isinstance(value, sys.modules["jax"].core.Tracer)
