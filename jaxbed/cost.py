"""What a run of a scene costs, before it runs: its particle Δt, its steps and its wall time.

The wall time is a linear model of the project's reference machine (a 2-core CPU, float64,
the full model): the compilation, then a fixed cost per step, one per particle-step and one
per gas cell and gas step. The particle-step cost is that of a packed bed, the dearest case:
a fluidized bed, with fewer contacts, runs faster than planned. `benchmarks/plan_accuracy.py`
measures the estimate against real runs of the built-in scenes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxbed import config, timestep

COMPILE_SECONDS = 12.0  # building the model and compiling its chunk (8-18 s for the scenes)
# 350 ns per particle-step (benchmarks/dem_throughput.py: 280-410 ns in packed beds of 4400 to
# 140 000 particles) above a fixed 150 µs per step (the demo's 300 particles take ≈ 250 µs a
# step), and 3 µs per gas cell and gas step (benchmarks/gas_step.py).
NS_PER_PARTICLE_STEP = 350.0
NS_PER_STEP = 150e3
NS_PER_GAS_CELL_STEP = 3000.0


@dataclasses.dataclass(frozen=True)
class Estimate:
    """What a run will cost: its Δt (s), particle steps, wall time on the reference machine (s),
    and the particles it moves."""

    dt: float
    steps: float
    seconds: float
    particles: int


def estimate(scene, t_end: float | None = None) -> Estimate:
    """The cost of running `scene` to `t_end` (default: its own run.t_end). Δt is the scene's
    fixed run.dt, or §7's for head-on impacts at dem.impact_speed of its smallest particles,
    which is the Δt a run starts from (a bed at rest); a scene starting from a saved bed
    (`initial`) takes their count and sizes from it."""
    t_end = scene.run.t_end if t_end is None else t_end
    if scene.particles is not None:
        n, r_min = scene.particles.count, 0.5 * scene.particles.min_diameter
    elif scene.initial is not None:  # the saved bed's own particles
        from jaxbed import io  # h5py: a scene with a saved bed is about to run

        radius = io.read_leaf(scene.initial, ".particles.bodies.radius")
        n, r_min = radius.size, float(np.min(radius))
    else:
        n, r_min = 0, 0.5 * config.DIAMETER_RANGE[0]
    dt = scene.run.dt or float(timestep.impact_timestep(
        scene.dem, scene.material, r_min, scene.dem.impact_speed, scene.wall_material, xp=np))
    steps = t_end / dt
    cells, gas_steps = (0, 0.0) if scene.gas is None else (
        scene.gas.shape[0] * scene.gas.shape[1] * scene.gas.shape[2], t_end / scene.gas.dt)
    seconds = COMPILE_SECONDS + 1e-9 * (steps * (NS_PER_STEP + n * NS_PER_PARTICLE_STEP)
                                        + cells * gas_steps * NS_PER_GAS_CELL_STEP)
    return Estimate(dt, steps, seconds, n)


def duration(seconds: float) -> str:
    """`seconds` in words: "41 s", "12.5 minutes", "5.56 hours", "2.1 days"."""
    for unit, size in (("days", 86400), ("hours", 3600), ("minutes", 60)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"
