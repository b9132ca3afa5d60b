"""Measurements of the paper's figures (PHYSICS.md §10): pure functions of arrays."""

from jaxbed.analysis.coordination import coordination_pdf, mean_coordination
from jaxbed.analysis.forces import force_ratio_pdf, tangential_force_ratio

__all__ = ["coordination_pdf", "force_ratio_pdf", "mean_coordination", "tangential_force_ratio"]
