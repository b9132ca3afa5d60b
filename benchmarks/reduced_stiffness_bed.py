"""Does the reduced-stiffness calibration hold in a bed? (docs/studies.md, `reduced_stiffness_narrow`)

The narrow bed's adhesive members at the target modulus E = 3.16e8 Pa and softened to 3.16e6 Pa
(`elastic_modulus_narrow` 00 and 04) beside the soft member calibrated to collide like the stiff
one (`reduced_stiffness_narrow` 00, Δγ = 7.92e-6 J/m²), all branched from the same settled bed and
blown at 20 mm/s, measured from 0.05 s from their exported fields: mean coordination and its
PDF, bed height, ΔP and its fluctuation, bubbles in the bed (walls too) and their volume, each
with its blocked error, and the particle steps each member cost (Δt ∝ E^-2/5). Reads files only.

Usage, from the repository root:

    python -m benchmarks.reduced_stiffness_bed
"""

from __future__ import annotations

import numpy as np

from benchmarks import common
from jaxbed import report
from jaxbed.study import read_plan

NAME = "reduced_stiffness_bed"
MEMBERS = (("stiff target, 3.16e8 Pa", "elastic_modulus_narrow", "elastic_modulus_narrow-00"),
           ("softened, 3.16e6 Pa", "elastic_modulus_narrow", "elastic_modulus_narrow-04"),
           ("calibrated, 3.16e6 Pa", "reduced_stiffness_narrow", "reduced_stiffness_narrow-00"))
MEASURES = ("mean_coordination", "bed_height", "pressure_drop", "bed_bubble_count",
            "bed_bubble_volume")


def main() -> None:
    rows, pdfs = [], {}
    for label, study, member in MEMBERS:
        folder = common.RESULTS_DIR / "studies" / study
        plan = read_plan(folder)
        path = folder / f"{member}_fields.npz"
        m = report.measure_fields(path, plan["average_from"])
        with np.load(path) as f:
            dp = f["pressure_drop"][f["series_time"] >= plan["average_from"]]
        row = {"member": label, "name": member}
        for key in MEASURES:
            row[key], row[f"{key}_error"] = m[key]["mean"], m[key]["error"]
        row["pressure_drop_rms"] = float(np.std(dp))
        row["zero_coordination"] = m["coordination_pdf"]["density"][0]
        rows.append(row)
        pdfs[label] = m["coordination_pdf"]
    target = rows[0]
    for row in rows:
        row["coordination_off_by_errors"] = ((row["mean_coordination"] - target["mean_coordination"])
                                             / np.hypot(row["mean_coordination_error"],
                                                        target["mean_coordination_error"]))
        row["particle_steps_over_target"] = (3.162e6 / 3.162e8) ** 0.4 if "3.16e6" in row["member"] \
            else 1.0
    columns = [("member", "member", "s"), ("mean_coordination", "coordination", ".3f"),
               ("mean_coordination_error", "±", ".3f"), ("coordination_off_by_errors",
                                                          "off (errors)", ".1f"),
               ("zero_coordination", "P(0)", ".2f"), ("bed_height", "bed height (m)", ".4e"),
               ("pressure_drop", "ΔP (Pa)", ".2f"), ("pressure_drop_rms", "ΔP rms", ".2f"),
               ("bed_bubble_count", "bubbles", ".2f"), ("bed_bubble_volume", "volume (m³)", ".2e"),
               ("particle_steps_over_target", "steps", ".3f")]
    print(common.format_table(rows, columns))
    common.write_results(NAME, rows, {"members": [list(m) for m in MEMBERS],
                                      "measured_from": "each study's average_from"},
                         {"coordination_pdfs": pdfs})


if __name__ == "__main__":
    main()
