"""Soft particles calibrated to collide like stiff ones (docs/model.md §4, 'Softer particles that
collide like stiffer ones'; `jaxbed.calibrate.reduced`).

The Table 1 pair of 60 µm spheres at E = 3.162e8 Pa is the target; at E = 3.162e7 and 3.162e6
Pa the soft material is (a) the target's material at the lower E ('unscaled'), (b) the rule that
keeps the velocity scale ('velocity_scale', Δγ ∝ E*^(2/5)), (c) fitted by gradients (α, Δγ, μ),
and (d) fitted with the static pull-off force weighted in (`cohesion_weight` = 1). Each row gives
the weighted rms mismatch of the collisions (normal rebound, tangential and contact-point
velocity, over the impact speed), the pull-off force over the target's, v_c, the fitted values,
the bed's cost at that E relative to the target's (Δt ∝ E^-2/5 of §7, so particle steps ∝
E^2/5) and the fit's wall time. The impacts are log-spaced normal speeds from 1.2 to 100 v_c of
the target at four angles (0 to 1.2 rad), weighted equally, or by the approach speeds of a
bed's recorded frames (`--record`, `reduced.approach_speeds` within 0.1 d). Each adhesion law of
`--adhesion` is calibrated on its own (the target and the soft material both use it): the
constant adhesion (the paper's) and JKR (docs/model.md §4).

Usage, from the repository root:

    python -m benchmarks.reduced_stiffness                 # ≈ 5 min here
    python -m benchmarks.reduced_stiffness --record out/demo/demo.h5
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks import common
from jaxbed import ContactModel, Material, collision, damping, io
from jaxbed.calibrate import reduced

NAME = "reduced_stiffness"
TARGET = Material(youngs_modulus=3.162e8)
SOFT = (3.162e7, 3.162e6)
D = 60e-6
ANGLES = (0.0, 0.4, 0.8, 1.2)


def _bed_weights(record: str, speeds: np.ndarray, after: float) -> np.ndarray:
    """The share of a record's approach speeds (frames after `after` s) nearest each of
    `speeds` in log."""
    config = io.read_metadata(record)["config"]
    box = [config["box"][k] for k in ("lx", "ly", "lz")]
    seen = []
    for k, t in enumerate(io.frame_times(record)):
        if t >= after:
            f = io.read_frame(record, k)
            seen.append(reduced.approach_speeds(f["position"], f["velocity"], f["radius"], box,
                                                gap=0.1 * D))
    seen = np.concatenate(seen) if seen else np.zeros(0)
    if seen.size == 0:
        raise ValueError(f"{record}: no approaching pairs in its frames after {after} s")
    edges = np.sqrt(speeds[1:] * speeds[:-1])
    counts = np.bincount(np.searchsorted(edges, seen), minlength=speeds.size)
    return counts / counts.sum()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", help="weight the speeds by this bed's approach speeds")
    parser.add_argument("--after", type=float, default=0.05, help="its frames after this time (s)")
    parser.add_argument("--speeds", type=int, default=8, help="log-spaced normal speeds")
    parser.add_argument("--adhesion", nargs="+", default=["constant", "jkr"],
                        choices=["constant", "jkr"], help="the adhesion laws to calibrate")
    args = parser.parse_args()
    rows, targets, settings = [], {}, None
    for law in args.adhesion:
        model = ContactModel(adhesion=law)
        v_c = float(collision.critical_velocity(TARGET, D, D, model=model).velocity)
        speeds = v_c * np.geomspace(1.2, 100.0, args.speeds)
        weights = _bed_weights(args.record, speeds, args.after) if args.record else None
        targets[law] = v_c
        rows += _calibrate(model, reduced.impacts(speeds, weights, ANGLES))
        settings = settings or {"speeds_over_target_critical_velocity":
                                np.geomspace(1.2, 100.0, args.speeds).tolist(),
                                "weights": None if weights is None else weights.tolist()}
    columns = [("adhesion", "adhesion", "s"), ("youngs_modulus", "E (Pa)", ".3g"),
               ("material", "soft material", "s"),
               ("residual", "rms mismatch", ".2e"), ("cohesion", "F_a / target", ".3f"),
               ("critical_velocity", "v_c (m/s)", ".3e"), ("alpha", "α", ".4f"),
               ("work_of_adhesion", "Δγ (J/m²)", ".3e"), ("friction", "μ", ".4f"),
               ("cost_over_target", "cost", ".3f"), ("fit_seconds", "fit (s)", ".1f")]
    print(f"target: E = {TARGET.youngs_modulus:.4g} Pa, Δγ = {TARGET.work_of_adhesion:g} J/m², "
          + ", ".join(f"v_c ({law}) = {v:.4e} m/s" for law, v in targets.items())
          + f"; {args.speeds * len(ANGLES)} impacts each")
    print(common.format_table(rows, columns))
    common.write_results(NAME, rows, {"target": TARGET.youngs_modulus, "soft": list(SOFT),
                                      "diameter": D, "angles": list(ANGLES),
                                      "record": args.record, **settings},
                         {"target_critical_velocity": targets,
                          "calibrations": [_calibration(rows, modulus, law)
                                           for law in args.adhesion for modulus in SOFT]})


def _calibrate(model: ContactModel, sample) -> list[dict]:
    """The rows of every candidate soft material at each modulus of SOFT, for one law."""
    rows = []
    for modulus in SOFT:
        for label, weight in (("fit", 0.0), ("fit, cohesion weighted", 1.0)):
            tic = time.perf_counter()
            fit = reduced.reduced_stiffness(TARGET, modulus, D, sample=sample, model=model,
                                            cohesion_weight=weight)
            seconds = time.perf_counter() - tic
            candidates = [(label, fit.material, fit.residual, fit.cohesion, seconds)]
            if weight == 0.0:
                candidates = [(name, m, res, coh, None) for name, (m, res, coh)
                              in fit.rules.items()] + candidates
            for name, m, residual, cohesion, wall in candidates:
                rows.append({
                    "adhesion": model.adhesion, "youngs_modulus": modulus, "material": name,
                    "residual": residual,
                    "cohesion": cohesion, "critical_velocity": float(collision.critical_velocity(
                        m, D, D, model=model).velocity),
                    "alpha": float(m.damping_constant()),
                    "work_of_adhesion": float(m.work_of_adhesion), "friction": float(m.friction),
                    "cost_over_target": (TARGET.youngs_modulus / modulus) ** -0.4,
                    "fit_seconds": wall, "iterations": fit.iterations if wall else None})
    return rows


def _material_keys(youngs_modulus, alpha, work_of_adhesion, friction, adhesion) -> dict:
    return {"youngs_modulus": youngs_modulus,
            "restitution": float(damping.restitution_from_alpha(alpha)),
            "work_of_adhesion": work_of_adhesion, "friction": friction, "adhesion": adhesion}


def _calibration(rows: list[dict], modulus: float, adhesion: str) -> dict:
    """The fitted soft material at `modulus` for one law, the target and every candidate's
    residuals."""
    mine = {r["material"]: r for r in rows
            if r["youngs_modulus"] == modulus and r["adhesion"] == adhesion}
    fit = mine["fit"]
    return {"calibrated": _material_keys(modulus, fit["alpha"], fit["work_of_adhesion"],
                                         fit["friction"], adhesion),
            "target": _material_keys(TARGET.youngs_modulus, float(TARGET.damping_constant()),
                                     TARGET.work_of_adhesion, TARGET.friction, adhesion),
            "residuals": {name: {"collisions": r["residual"], "pull_off_force_ratio":
                                 r["cohesion"]} for name, r in mine.items()}}


if __name__ == "__main__":
    main()
