"""Measurements of the paper's figures (docs/model.md §10): pure functions of arrays, and
`records` to read them off a record file."""

from jaxbed.analysis import bubbles, records
from jaxbed.analysis.coordination import coordination_pdf, mean_coordination
from jaxbed.analysis.fluidization import (FluidizationFit, bed_expansion, bed_height,
                                          bed_weight_per_area, bubbling_onset,
                                          ergun_pressure_gradient, gas_fraction_profile,
                                          minimum_fluidization)
from jaxbed.analysis.forces import force_ratio_pdf, tangential_force_ratio

__all__ = ["FluidizationFit", "bed_expansion", "bed_height", "bed_weight_per_area",
           "bubbles", "bubbling_onset", "coordination_pdf", "ergun_pressure_gradient",
           "force_ratio_pdf", "gas_fraction_profile", "mean_coordination", "minimum_fluidization",
           "records", "tangential_force_ratio"]
