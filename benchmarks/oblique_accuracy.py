"""Oblique impacts against the documented tangential model, per steps per contact period N_c
(docs/model.md §5, §6).

A 60 µm Table 1 sphere hits a wall of its own material at 0.1 m/s normal speed, without spin or
adhesion, at angles from 1° to 89° from the normal. For each angle and N_c it gives the error of
jaxbed's e_t (the rebound's tangential velocity over the incoming one) and of |ω| r / v_t,in
against the continuous-time solution of that model
(`benchmarks.tangential_reference.event_located_wall_impact`), the worst over four phases of the
contact's start inside a step, and the fitted order from N_c = 200 to 800.

Usage, from the repository root:

    python -m benchmarks.oblique_accuracy          # ≈ 1 min here
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks import common, tangential_reference
from jaxbed import ContactModel, Material, collision

NAME = "oblique_accuracy"
MATERIAL = Material()
RADIUS = 30e-6  # m
ANGLES = (1, 5, 10, 15, 17, 18, 25, 45, 70, 89)  # degrees from the normal
STEPS_PER_PERIOD = (50, 200, 800)  # N_c
PHASES = (0.5, 0.75, 1.0, 1.25)  # steps of flight before the contact: one step's phases


def main() -> None:
    model = ContactModel(adhesion="none")
    rows = []
    for degrees in ANGLES:
        theta = math.radians(degrees)
        e_ref, spin_ref = tangential_reference.event_located_wall_impact(MATERIAL, RADIUS, theta)
        v_in = tangential_reference.SPEED * math.tan(theta)
        row = {"degrees": degrees, "e_t_reference": e_ref, "spin_reference": spin_ref}
        for n_c in STEPS_PER_PERIOD:
            out = collision.oblique(MATERIAL, 2 * RADIUS, None, tangential_reference.SPEED,
                                    theta, model=model, steps_per_period=n_c,
                                    lead=np.asarray(PHASES))
            e_t = np.asarray(out.tangential) / v_in
            spin = np.linalg.norm(np.asarray(out.final.spin)[:, 0], axis=-1) * RADIUS / v_in
            e_err, s_err = e_t / e_ref - 1, spin / spin_ref - 1
            row[f"e_t_error_{n_c}"] = float(e_err[np.argmax(np.abs(e_err))])
            row[f"spin_error_{n_c}"] = float(s_err[np.argmax(np.abs(s_err))])
        a, b = (abs(row[f"e_t_error_{n}"]) for n in (200, 800))
        row["e_t_order_200_800"] = math.log(a / b) / math.log(4) if a > 0 and b > 0 else None
        rows.append(row)
    columns = [("degrees", "angle (°)", "d"), ("e_t_reference", "e_t ref", ".4f")]
    columns += [(f"e_t_error_{n}", f"e_t N_c={n}", "+.2%") for n in STEPS_PER_PERIOD]
    columns += [(f"spin_error_{n}", f"|ω| N_c={n}", "+.2%") for n in STEPS_PER_PERIOD]
    columns += [("e_t_order_200_800", "order", ".2f")]
    print(f"60 µm Table 1 sphere on a wall at {tangential_reference.SPEED} m/s, worst of "
          f"{len(PHASES)} contact phases, against the documented model in continuous time")
    print(common.format_table(rows, columns))
    common.write_results(NAME, rows, {"radius": RADIUS, "speed": tangential_reference.SPEED,
                                      "angles_degrees": list(ANGLES),
                                      "steps_per_period": list(STEPS_PER_PERIOD),
                                      "phases": list(PHASES),
                                      "reference": "event_located_wall_impact"})


if __name__ == "__main__":
    main()
