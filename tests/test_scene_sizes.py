"""Beds of any size without tuned numbers (issue: 20 µm to 5 mm): a scene that states only its
particles, box and material, scaled to the particle size, validates, builds and runs with the
library's defaults (the size-aware skins, §7's Δt), without a storm of list rebuilds."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxbed
from jaxbed.scenes import scene_from_dict

STEPS = 300


def _scene(diameter: float) -> dict:
    """60 spheres of one size resting in a walled box of 6 × 12 × 30 diameters, under gravity."""
    return {"name": "sized", "particles": {"count": 60, "mean_diameter": diameter,
                                           "sd_diameter": 0.0, "min_diameter": diameter,
                                           "max_diameter": diameter},
            "box": {"lx": 6 * diameter, "ly": 12 * diameter, "lz": 30 * diameter},
            "material": {"density": 2500.0}, "run": {"t_end": 1.0, "frame_interval": 1.0}}


@settings(max_examples=3, deadline=None, derandomize=True)
@given(st.floats(math.log(20e-6), math.log(5e-3)))
def test_a_bed_of_any_size_runs_on_the_defaults(log_diameter):
    diameter = math.exp(log_diameter)
    scene = scene_from_dict(_scene(diameter))
    assert scene.dem.skin == pytest.approx(diameter / 30, rel=1e-12)
    model, state = jaxbed.build(scene)
    result = jaxbed.run(model, state, n_steps=STEPS, chunk_steps=STEPS, progress=False)
    rebuilds = int(result.state.particles.neighbors.rebuilds)
    assert rebuilds <= STEPS // 10, (diameter, rebuilds)
    assert float(result.state.particles.time) > 0
