"""Oblique impacts against the documented tangential model, per steps per contact period N_c
(docs/model.md §5, §6).

A 60 µm Table 1 sphere hits a wall of its own material, or an equal sphere, at 0.1 m/s normal
speed, without spin or adhesion, at angles from 1° to 89° from the normal (the pair to 45°). The
pair's spheres are 10⁴ times stiffer: at Table 1's modulus the line of centres turns by about
v_t t_c/(2r) during the contact (e_t +0.7 % at 10°–45°, |ω| −3.3 % at 70°, at every N_c), which
the reference, a sphere of the reduced mass and radius on a wall, leaves out; the stick–slip
modes depend on G*/E*, ν, e and μ, not on E. For each of the two stick/slip treatments
(`ContactModel.stick_slip`: "step", the default, and "located"), each angle and N_c it gives the
error of jaxbed's e_t (the rebound's tangential velocity over the incoming one) and of |ω| r /
v_t,in against the continuous-time solution of that model
(`benchmarks.tangential_reference.event_located_wall_impact`), the worst over four phases of the
contact's start inside a step, and the fitted order from N_c = 200 to 800.

Usage, from the repository root:

    python -m benchmarks.oblique_accuracy          # ≈ 5 min here (13 min beside two niced runs)
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks import common, tangential_reference
from jaxbed import ContactModel, Material, collision
from jaxbed.config import STICK_SLIP

NAME = "oblique_accuracy"
MATERIAL = Material()
PAIR_MATERIAL = MATERIAL.replace(youngs_modulus=1e4 * MATERIAL.youngs_modulus)
RADIUS = 30e-6  # m
ANGLES = (1, 5, 10, 15, 17, 18, 25, 45, 70, 89)  # degrees from the normal
STEPS_PER_PERIOD = (50, 200, 800)  # N_c
PHASES = (0.5, 0.75, 1.0, 1.25)  # steps of flight before the contact: one step's phases
TARGETS = ("wall", "pair")
PAIR_ANGLES = tuple(a for a in ANGLES if a <= 45)  # beyond, even the stiff pair's line of
# centres turns by more than the errors measured (|ω| −36 % at 89°)


def _errors(theta, target, stick_slip, reference):
    """{name: worst error} of e_t and |ω| at each N_c against `reference` (e_t, |ω| r/v_t,in)."""
    v_in = tangential_reference.SPEED * math.tan(theta)
    model = ContactModel(adhesion="none", stick_slip=stick_slip)
    material = MATERIAL if target == "wall" else PAIR_MATERIAL
    row = {}
    for n_c in STEPS_PER_PERIOD:
        out = collision.oblique(material, 2 * RADIUS, None if target == "wall" else 2 * RADIUS,
                                tangential_reference.SPEED, theta, model=model,
                                steps_per_period=n_c, lead=np.asarray(PHASES))
        e_t = np.asarray(out.tangential) / v_in
        spin = np.linalg.norm(np.asarray(out.final.spin)[:, 0], axis=-1) * RADIUS / v_in
        e_err, s_err = e_t / reference[0] - 1, spin / reference[1] - 1
        row[f"e_t_error_{n_c}"] = float(e_err[np.argmax(np.abs(e_err))])
        row[f"spin_error_{n_c}"] = float(s_err[np.argmax(np.abs(s_err))])
    for name in ("e_t", "spin"):
        a, b = (abs(row[f"{name}_error_{n}"]) for n in (200, 800))
        row[f"{name}_order_200_800"] = math.log(a / b) / math.log(4) if a > 0 and b > 0 else None
    return row


def main() -> None:
    rows = []
    for target in TARGETS:
        for degrees in ANGLES if target == "wall" else PAIR_ANGLES:
            theta = math.radians(degrees)
            pair = target == "pair"
            reference = tangential_reference.event_located_wall_impact(
                PAIR_MATERIAL if pair else MATERIAL, RADIUS, theta, pair=pair)
            for stick_slip in STICK_SLIP:
                rows.append({"target": target, "degrees": degrees, "stick_slip": stick_slip,
                             "e_t_reference": reference[0], "spin_reference": reference[1],
                             **_errors(theta, target, stick_slip, reference)})
    columns = [("target", "target", "s"), ("degrees", "angle (°)", "d"),
               ("stick_slip", "stick_slip", "s"), ("e_t_reference", "e_t ref", ".4f")]
    columns += [(f"e_t_error_{n}", f"e_t N_c={n}", "+.2%") for n in STEPS_PER_PERIOD]
    columns += [(f"spin_error_{n}", f"|ω| N_c={n}", "+.2%") for n in STEPS_PER_PERIOD]
    columns += [("e_t_order_200_800", "order e_t", ".2f"),
                ("spin_order_200_800", "order |ω|", ".2f")]
    print(f"60 µm Table 1 sphere on a wall and on an equal sphere at {tangential_reference.SPEED} "
          f"m/s, worst of {len(PHASES)} contact phases, against the documented model in "
          "continuous time")
    print(common.format_table(rows, columns))
    common.write_results(NAME, rows, {"radius": RADIUS, "speed": tangential_reference.SPEED,
                                      "angles_degrees": list(ANGLES), "targets": list(TARGETS),
                                      "pair_youngs_modulus": PAIR_MATERIAL.youngs_modulus,
                                      "stick_slip": list(STICK_SLIP),
                                      "steps_per_period": list(STEPS_PER_PERIOD),
                                      "phases": list(PHASES),
                                      "reference": "event_located_wall_impact"})


if __name__ == "__main__":
    main()
