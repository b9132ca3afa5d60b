"""The deposition and interpolation kernels of the gas–particle coupling (docs/model.md §8), one
axis at a time: the node a particle is nearest by the kernel's rule, the offsets of the nodes it
spreads over from there, and their weights. The 3-D stencil is their product
(`coupling.stencil`); the weights of every particle sum to one."""

from __future__ import annotations

import dataclasses
from typing import Callable

from jaxbed.lazy import jnp


@dataclasses.dataclass(frozen=True)
class Kernel:
    """A 1-D kernel (static, hashable)."""

    name: str
    nearest: Callable  # s (position in node spacings) -> the base node, as a float
    offsets: tuple  # the nodes it weights, relative to the base node
    weights: Callable  # f = s − base -> the offsets' weights, (..., len(offsets))


def _linear(f):
    return jnp.stack([1.0 - f, f], axis=-1)


def _quadratic(f):
    """The quadratic B-spline over the nearest node and its two neighbours."""
    return jnp.stack([0.5 * (0.5 - f) ** 2, 0.75 - f**2, 0.5 * (0.5 + f) ** 2], axis=-1)


def _below(s):
    return jnp.floor(s)


def _nearest(s):
    return jnp.round(s)


_KERNELS = {k.name: k for k in (Kernel("cic", _below, (0, 1), _linear),
                                Kernel("tsc", _nearest, (-1, 0, 1), _quadratic))}
KERNELS = tuple(_KERNELS)


def get(name: str) -> Kernel:
    """The kernel named `name` (one of `KERNELS`)."""
    if name not in _KERNELS:
        raise ValueError(f"kernel {name!r}: choose one of {KERNELS}")
    return _KERNELS[name]
