"""Coordination numbers: particle–particle contacts (δ > 0) per particle (docs/model.md §10, Figs. 6, 11, 12)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def _counts(counts) -> np.ndarray:
    c = np.asarray(counts)
    if c.size == 0:
        raise ValueError("counts: empty; need at least one particle")
    if c.dtype.kind not in "iu" or c.min() < 0:
        raise ValueError(f"counts: must be non-negative integers (got dtype {c.dtype}, min {c.min()})")
    return c.ravel()


def coordination_pdf(counts, max_count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """PDF of coordination numbers (§10, Fig. 6a): returns (k, P(k)) for k = 0 … max_count.

    `counts` holds per-particle contact counts of any shape (e.g. frames × particles, pooled);
    P sums to 1 over k when max_count covers the largest count (default: it does).
    """
    c = _counts(counts)
    top = int(c.max()) if max_count is None else int(max_count)
    if top < 0:
        raise ValueError(f"max_count = {max_count}: must be >= 0")
    hist = np.bincount(c[c <= top], minlength=top + 1)
    return np.arange(top + 1), hist / c.size


def mean_coordination(counts, axis=None):
    """Mean contacts per particle, particles without contacts included (§10, Fig. 6b).

    jnp, so it works inside a jitted step; `axis=-1` gives one mean per frame of (frames, N).
    """
    return jnp.mean(jnp.asarray(counts, dtype=float), axis=axis)
