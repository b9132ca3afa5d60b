"""The constants of one contact (docs/model.md §2–§5), which `jaxbed.materials` derives from
two materials and a normal law, and every contact sub-model takes."""

from __future__ import annotations

from typing import Any, NamedTuple


class PairConstants(NamedTuple):
    """Constants of one contact (docs/model.md §2–§5); arrays broadcast over a batch of contacts."""

    r_eff: Any  # r* (m)
    m_eff: Any  # m* (kg)
    e_eff: Any  # E* (Pa)
    g_eff: Any  # G* (Pa)
    k_n: Any  # the normal law's k (§3): Hertz's K_n = 4/3 E* √r* (N/m^1.5), or the linear k_n (N/m)
    alpha: Any  # the damping constant of its dashpot α √(m* k) (Tsuji's for Hertz)
    friction: Any  # μ_f
    work_of_adhesion: Any  # Δγ (J/m²)
    equilibrium_distance: Any  # ε₀ (m)
