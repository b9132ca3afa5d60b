"""The damping constant α and the restitution it gives (docs/model.md §3): Tsuji's for Hertz,
from a table, and the linear spring–dashpot's in closed form (`linear_alpha`).

Scaling δ by L = (m* v²/K_n)^{2/5} and time by √(m*/K_n) L^{-1/4} turns a head-on Hertz–Tsuji
collision without adhesion into x'' + α x^{1/4} x' + x^{3/2} = 0, x(0) = 0, x'(0) = 1, so the
restitution e = -x'(exit) depends on α alone. `build_table` integrates that equation with an
adaptive 8th-order Runge–Kutta method (to ~1e-11) and stores α on a uniform grid of e in
`data/tsuji_restitution.npz`; `alpha_from_restitution` interpolates it inside `jit`
(interpolation error < 1e-8 in α). `jaxbed.calibrate.fit_alpha` finds the same α independently,
by gradient descent through the library's own collision.
"""

from __future__ import annotations

import functools
import math
import pathlib

import numpy as np

from jaxbed.lazy import jnp

MIN_RESTITUTION = 0.01
TABLE_PATH = pathlib.Path(__file__).parent / "data" / "tsuji_restitution.npz"
TABLE_SIZE = 9901  # uniform in e over [MIN_RESTITUTION, 1]: Δe = 1e-4


def restitution_reference(alpha: float, tol: float = 1e-12) -> float:
    """Restitution of the dimensionless collision for damping `alpha`, by adaptive DOP853 (host)."""
    from scipy.integrate import solve_ivp

    def rhs(_, y):
        x = max(y[0], 0.0)
        return [y[1], -alpha * x**0.25 * y[1] - x**1.5]

    def exit_(_, y):
        return y[0]

    exit_.terminal, exit_.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 1e3), [0.0, 1.0], method="DOP853", rtol=tol, atol=tol, events=exit_)
    if not sol.t_events[0].size:
        raise RuntimeError(f"alpha={alpha}: the dimensionless collision never ends")
    return float(-sol.y_events[0][0][1])


def build_table(path: pathlib.Path = TABLE_PATH, n_alpha: int = 1200) -> None:
    """Tabulate α on a uniform grid of e (maintainers run this once; the file ships)."""
    from scipy.interpolate import PchipInterpolator

    alphas = np.concatenate([np.linspace(0.0, 1.6, n_alpha), np.linspace(1.6, 2.0, n_alpha // 3)[1:]])
    es = np.array([restitution_reference(a) for a in alphas])
    keep = es >= 0.5 * MIN_RESTITUTION
    e_sorted, a_sorted = es[keep][::-1], alphas[keep][::-1]
    e_grid = np.linspace(MIN_RESTITUTION, 1.0, TABLE_SIZE)
    alpha_grid = PchipInterpolator(e_sorted, a_sorted)(e_grid)
    alpha_grid[-1] = 0.0
    np.savez(path, restitution=e_grid, alpha=alpha_grid)


@functools.lru_cache(maxsize=1)
def _table():
    data = np.load(TABLE_PATH)
    return np.asarray(data["restitution"]), np.asarray(data["alpha"])


def alpha_from_restitution(restitution, xp=jnp):
    """α(e) for e in [MIN_RESTITUTION, 1] (jit, vmap and grad safe; e outside is clipped);
    `xp` = numpy evaluates it on the host, compiling nothing."""
    e_grid, a_grid = _table()
    return xp.interp(restitution, xp.asarray(e_grid), xp.asarray(a_grid))


def linear_alpha(restitution, xp=jnp):
    """α = 2ζ of the linear spring–dashpot, whose dashpot η_n = α √(m* k_n) gives the
    restitution e exactly: ζ = −ln e / √(π² + ln² e) (§3 'Linear spring–dashpot')."""
    log_e = xp.log(restitution)
    return -2.0 * log_e / xp.sqrt(math.pi**2 + log_e**2)


def restitution_from_alpha(alpha):
    """e(α), the inverse of `alpha_from_restitution` on the same table."""
    e_grid, a_grid = _table()
    return jnp.interp(alpha, jnp.asarray(a_grid[::-1]), jnp.asarray(e_grid[::-1]))


if __name__ == "__main__":
    build_table()
    print(f"wrote {TABLE_PATH}")
