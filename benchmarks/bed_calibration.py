"""Calibration of contact parameters to bed observables, gradient route against derivative-free
(docs/gradients.md 'Calibration to bed measurements').

The synthetic experiment: the demo column with 100 adhesive Table 1 particles (E = 3.16e6 Pa)
falls and settles in the gas stream (U = 20 mm/s); K = 8 states along that run, 2 ms apart from
6 ms, each start a window of one gas step (647 particle steps at the §7 Δt), whose observables
(bed height, translational and rotational granular temperature) are the measurements, made with
the Table 1 parameters (α(e = 0.85), Δγ = 5e-5 J/m², μ = 0.35). Each fit starts 2× off in every
fitted field, once each way. Gradient route: `calibrate.beds.fit` (Levenberg–Marquardt,
forward-mode AD Jacobians); derivative-free: `calibrate.beds.fit_derivative_free` (Nelder–Mead)
with as many forward runs as the gradient route's cost in forward runs (each Jacobian counted at
its measured cost). First, the identifiability: the Gauss–Newton spread of each fitted field at
1 % measurement noise. Fits resume from `out/bed_calibration/fits.json`.

Usage, from the repository root:

    python -m benchmarks.bed_calibration [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from benchmarks import common

NAME = "bed_calibration"
OUT = common.REPO / "out" / NAME
WINDOW_STARTS = tuple(6e-3 + 2e-3 * k for k in range(8))  # s
NOISE = 0.01  # relative, for the predicted spread
NOISY_SEEDS = (1, 2, 3)  # fits of the three fields to noisy measurements, from the first start
CASES = {  # fitted fields: the starts, as factors of the truth
    ("alpha", "work_of_adhesion", "friction"): ((2.0, 0.5, 0.5), (0.5, 2.0, 2.0)),
    ("alpha", "friction"): ((2.0, 0.5), (0.5, 2.0)),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 windows, the (α, μ) case only")
    args = parser.parse_args(argv)
    import jax.numpy as jnp

    import jaxbed
    from jaxbed import coupled
    from jaxbed.calibrate import beds
    from jaxbed.scenes import load_scene

    starts_at = WINDOW_STARTS[:4] if args.quick else WINDOW_STARTS
    cases = {k: v for k, v in CASES.items() if not args.quick or len(k) == 2}
    scene = load_scene("demo")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=100))
    model, state = jaxbed.build(scene)
    states = []
    for t in starts_at:
        result = jaxbed.run(model, state, t_end=t, chunk_steps=10, progress=False)
        model, state = result.model, result.state
        states.append(state)
    n_sub = coupled.sub_steps(model.gas, min(float(s.particles.dt) for s in states))
    model, windows = beds.make_windows(model, states, n_sub)
    material = model.materials.particle
    truth = {"alpha": float(material.damping_constant()),
             "work_of_adhesion": float(material.work_of_adhesion),
             "friction": float(material.friction)}
    OUT.mkdir(parents=True, exist_ok=True)
    done_path = OUT / ("fits_quick.json" if args.quick else "fits.json")
    done = json.loads(done_path.read_text()) if done_path.exists() else {}
    rows, spreads, problems = [], {}, {}
    for fields, factors in cases.items():
        observables = beds.make_window_observables(model, n_sub, 1, fields)
        target = beds.measure(observables, windows, truth)
        problems[fields] = observables, target
        residuals = beds.make_residuals(observables, windows, target)
        x = jnp.asarray(beds.log_params(truth, fields))
        t_f = _timed(lambda: residuals.values(x))
        t_j = _timed(lambda: residuals.with_jacobian(x))
        _, jac = residuals.with_jacobian(x)
        singular = np.linalg.svd(jac, compute_uv=False)
        spread = beds.predicted_spread(residuals, truth, target, NOISE)
        spreads["+".join(fields)] = {"predicted_spread_at_1pct_noise": spread,
                                     "singular_values": singular.tolist(),
                                     "forward_s": t_f, "jacobian_s": t_j}
        print(f"{fields}: forward {t_f:.2f} s, Jacobian {t_j:.2f} s; singular values "
              f"{np.array2string(singular, precision=3)}; predicted spread at 1 % noise "
              + ", ".join(f"{f} {s:.3f}" for f, s in spread.items()), flush=True)
        for factor in factors:
            start = {f: truth[f] * c for f, c in zip(fields, factor)}
            key = f"{'+'.join(fields)} from {factor}"
            if key not in done:
                gradient = beds.fit(residuals, start)
                budget = int(round(gradient.evaluations + gradient.jacobians * t_j / t_f))
                free = beds.fit_derivative_free(residuals, start, max_evaluations=budget)
                done[key] = {"budget_forward_runs": budget, "truth": truth,
                             "gradient": _summary(gradient), "derivative_free": _summary(free)}
                done_path.write_text(json.dumps(done, indent=1))
            for route in ("gradient", "derivative_free"):
                fit = done[key][route]
                rows.append({"fields": "+".join(fields), "start": str(factor), "route": route,
                             "forward_runs": fit["evaluations"], "jacobians": fit["jacobians"],
                             "budget": done[key]["budget_forward_runs"],
                             "wall_s": fit["wall_s"], "initial_cost": fit["cost_history"][0],
                             "final_cost": min(fit["cost_history"]),
                             **{f"{f}_error": fit["values"][f] / truth[f] - 1 if f in fields
                                else float("nan") for f in beds.FIELDS}})
    fields = next(iter(cases))
    observables, target = problems[fields]  # compiled above: the noisy refits compile nothing
    start = {f: truth[f] * c for f, c in zip(fields, cases[fields][0])}
    noisy = []
    for seed in NOISY_SEEDS if not args.quick else ():
        key = f"{'+'.join(fields)} from {cases[fields][0]}, {NOISE:.0%} noise, seed {seed}"
        if key not in done:
            measured = beds.with_noise(target, NOISE, seed)
            fit = beds.fit(beds.make_residuals(observables, windows, measured), start)
            done[key] = {"truth": truth, "gradient": _summary(fit)}
            done_path.write_text(json.dumps(done, indent=1))
        noisy.append(np.log([done[key]["gradient"]["values"][f] / truth[f] for f in fields]))
    if noisy:
        observed = dict(zip(fields, np.std(noisy, axis=0, ddof=1).tolist()))
        spreads["+".join(fields)]["observed_spread_at_1pct_noise"] = observed
        print(f"{len(noisy)} fits to measurements with {NOISE:.0%} noise: spread of ln(value) "
              + ", ".join(f"{f} {s:.3f}" for f, s in observed.items())
              + "; mean error " + ", ".join(f"{f} {m:+.3f}" for f, m in
                                            zip(fields, np.mean(noisy, axis=0))))
    print(common.format_table(rows, [
        ("fields", "fields", "s"), ("start", "start (× truth)", "s"), ("route", "route", "s"),
        ("forward_runs", "forward runs", "d"), ("jacobians", "Jacobians", "d"),
        ("wall_s", "wall s", ".0f"), ("initial_cost", "cost at start", ".2e"),
        ("final_cost", "final cost", ".2e"), ("alpha_error", "α error", "+.4f"),
        ("work_of_adhesion_error", "Δγ error", "+.4f"), ("friction_error", "μ error", "+.4f")]))
    common.write_results(NAME + ("_quick" if args.quick else ""), rows,
                         {"scene": "demo", "particles": 100, "windows": len(starts_at),
                          "window_starts_s": list(starts_at), "sub_steps": n_sub,
                          "gas_steps_per_window": 1, "truth": truth},
                         {"identifiability": spreads, "fits": done})


def _timed(call) -> float:
    call()  # compiles
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def _summary(fit) -> dict:
    return {"values": fit.values, "cost_history": [float(c) for c in fit.cost_history],
            "evaluations": fit.evaluations, "jacobians": fit.jacobians, "wall_s": fit.wall_s,
            "converged": fit.converged, "message": fit.message}


if __name__ == "__main__":
    main()
