"""Run time against error of the two-body collision, per steps per contact period N_c (§7).

For each N_c and variant (float64, mixed — `ContactModel(precision="mixed")`, the law in
float32 after float64 geometry — and float32 with the default swept contact law; float64 with
the point law `ContactModel(swept=False)`; docs/model.md §6) this measures, for the Table 1 pair of 60 µm
spheres (docs/model.md §1), at each of `PHASES` (where inside a step the contact starts,
`collision.oblique(lead=...)`; the error reported is the worst phase's):
- the restitution without adhesion, rebound/speed − e (the α(e) table is the truth, §3);
- the rebound speed of adhesive head-on impacts (constant adhesion, §4) at multiples of v_c;
- the critical sticking velocity v_c (`collision.critical_velocity`, §10);
- the wall time of one batch of head-on impacts (full model: adhesion + friction), compiled,
  best of several repeats.
References for the rebound and v_c are the library's own float64 results on a ladder of very large
N_c, Richardson-extrapolated where the ladder shows a steady order, else its finest rung.

Each precision runs in its own process (JAXBED_PRECISION=float32 switches jax's x64 off; float32
is meaningful only because a two-body collision sits near the origin: the bed needs float64
positions, docs/facts.md 'Precision'). Usage, from the repository root:

    python -m benchmarks.collision_accuracy [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

from benchmarks import common

NAME = "collision_accuracy"
DIAMETER = 60e-6  # m, both spheres
RESTITUTION_SPEEDS = (1e-3, 1e-2, 1e-1)  # m/s, impacts without adhesion
VC_MULTIPLES = (2.0, 5.0, 20.0)  # adhesive impact speeds, in units of the reference v_c
VC_TOLERANCE = 0.005  # the default N_c keeps |v_c error| below this
PHASES = (0.5, 0.75, 1.0, 1.25)  # steps of free flight before contact: one step's phases
# (precision, law): the default, its mixed and float32 runs, and the point law it replaced
VARIANTS = (("float64", "swept"), ("mixed", "swept"), ("float32", "swept"), ("float64", "point"))
REFERENCE = ("float64", "swept")


@dataclasses.dataclass(frozen=True)
class Settings:
    grid: tuple[int, ...]  # N_c measured in every variant
    ladder: tuple[int, ...]  # N_c of the float64 reference, each twice the one before
    batch: int  # impacts per timed batch
    repeats: int  # timed repeats (best kept)


FULL = Settings(grid=(10, 20, 25, 35, 50, 100, 200, 400, 800, 1600), ladder=(1600, 3200, 6400),
                batch=4096, repeats=5)
QUICK = Settings(grid=(10, 50, 200), ladder=(400, 800, 1600), batch=512, repeats=2)


def _library():
    """Import jaxbed lazily: the parent process must not fix the precision before its workers."""
    import jax
    import jax.numpy as jnp

    import jaxbed
    from jaxbed import collision

    return jax, jnp, jaxbed, collision


def _restitution_key(speed):
    return f"restitution_at_{speed:g}m_s"


def _rebound_key(multiple):
    return f"rebound_at_{multiple:g}vc"


def contact_model(variant, **options):
    """The ContactModel of a (precision, law) variant; the process's JAXBED_PRECISION does the
    rest (`spawn_worker`)."""
    _, _, jaxbed, _ = _library()
    precision, law = variant
    return jaxbed.ContactModel(swept=law == "swept",
                               precision="mixed" if precision == "mixed" else "float64", **options)


def measure(n_c: int, vc_reference: float, variant=REFERENCE) -> dict:
    """Restitution, adhesive rebounds and v_c at `n_c` steps per period for the (precision,
    law) `variant`; each a list over `PHASES`."""
    jax, jnp, jaxbed, collision = _library()
    material = jaxbed.Material()
    lead = jnp.asarray(PHASES)
    speeds = jnp.asarray(RESTITUTION_SPEEDS)[:, None]
    elastic = collision.head_on(material, DIAMETER, DIAMETER, speeds,
                                model=contact_model(variant, adhesion="none"),
                                steps_per_period=n_c, lead=lead)
    model = contact_model(variant)
    adhesive = collision.head_on(material, DIAMETER, DIAMETER,
                                 vc_reference * jnp.asarray(VC_MULTIPLES)[:, None], model=model,
                                 steps_per_period=n_c, lead=lead)
    vc = jax.vmap(lambda k: collision.critical_velocity(material, DIAMETER, DIAMETER, model=model,
                                                        steps_per_period=n_c, lead=k))(lead)
    restitution = np.asarray(elastic.rebound) / np.asarray(speeds)
    return {
        **{_restitution_key(v): x.tolist() for v, x in zip(RESTITUTION_SPEEDS, restitution)},
        **{_rebound_key(m): np.asarray(x).tolist() for m, x in zip(VC_MULTIPLES, adhesive.rebound)},
        "vc": np.asarray(vc.velocity).tolist(),
        "vc_bracketed": bool(np.all(vc.bracketed)),
        "vc_resolution": float(np.max(vc.upper / vc.lower) - 1.0),
    }


def _worst(errors) -> float:
    """The error of largest magnitude, with its sign."""
    errors = np.asarray(errors, dtype=float).ravel()
    return float(errors[np.argmax(np.abs(errors))])


def time_batch(n_c: int, vc_reference: float, batch: int, repeats: int, variant) -> float:
    """Best wall time (s) of `batch` adhesive head-on impacts, speeds 2–20 v_c, after compiling."""
    jax, jnp, jaxbed, collision = _library()
    material = jaxbed.Material()
    speeds = jnp.geomspace(VC_MULTIPLES[0] * vc_reference, VC_MULTIPLES[-1] * vc_reference, batch)
    model = contact_model(variant)
    run = jax.jit(lambda v: collision.head_on(material, DIAMETER, DIAMETER, v, model=model,
                                              steps_per_period=n_c))
    return common.best_time(lambda: run(speeds), repeats)


def steps_per_impact(n_c: int) -> int:
    from jaxbed import collision

    return int(math.ceil(collision.DEFAULT_PERIODS * n_c))


def run_worker(settings: Settings, vc_reference: float, variant) -> list[dict]:
    """All grid measurements of the (precision, law) `variant`, in this process."""
    rows = []
    for n_c in settings.grid:
        row = {"n_c": n_c, "precision": variant[0], "law": variant[1],
               **measure(n_c, vc_reference, variant)}
        row["time_s"] = time_batch(n_c, vc_reference, settings.batch, settings.repeats, variant)
        row["ns_per_collision_step"] = 1e9 * row["time_s"] / (settings.batch * steps_per_impact(n_c))
        print(f"  {' '.join(variant)} N_c = {n_c}: done", file=sys.stderr, flush=True)
        rows.append(row)
    return rows


def spawn_worker(precision: str, law: str, settings: Settings, quick: bool,
                 vc_reference: float) -> list[dict]:
    """Run `run_worker` in a fresh process with JAXBED_PRECISION=`precision` (float64 for
    "mixed", which is a ContactModel setting)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "rows.json"
        command = [sys.executable, "-m", "benchmarks.collision_accuracy", "--worker",
                   "--vc-reference", repr(vc_reference), "--law", law, "--precision", precision,
                   "--out", str(out)]
        if quick:
            command.append("--quick")
        env = {**os.environ, "JAXBED_PRECISION": "float32" if precision == "float32" else "float64"}
        subprocess.run(command, cwd=common.REPO, env=env, check=True)
        return json.loads(out.read_text())


def richardson(levels, values) -> dict:
    """Converged value from a ladder N, 2N, 4N, …: extrapolated with the observed order p when the
    last two differences have one sign and give orders within 0.25 of each other (0.5 <= p <= 4),
    else the finest value; `uncertainty` is the extrapolation's size, or the spread of the last
    three rungs."""
    values = np.asarray(values, dtype=float)
    diffs = np.diff(values)
    with np.errstate(divide="ignore", invalid="ignore"):
        orders = np.log2(np.abs(diffs[:-1] / diffs[1:]))
    result = {"levels": list(levels), "values": values.tolist(),
              "orders": [float(p) if np.isfinite(p) else None for p in orders]}
    steady = (len(orders) >= 2 and np.sign(diffs[-1]) == np.sign(diffs[-2])
              and abs(orders[-1] - orders[-2]) < 0.25 and 0.5 <= orders[-1] <= 4.0)
    if steady:
        correction = diffs[-1] / (2.0 ** orders[-1] - 1.0)
        result.update(value=float(values[-1] + correction), method="richardson",
                      order=float(orders[-1]), uncertainty=float(abs(correction)))
    else:
        spread = values[-3:].max() - values[-3:].min()
        result.update(value=float(values[-1]), method="finest", order=None,
                      uncertainty=float(spread))
    return result


def reference(settings: Settings) -> dict:
    """float64 references for v_c and the adhesive rebounds, from the ladder of large N_c."""
    _, _, jaxbed, collision = _library()
    material = jaxbed.Material()
    vc_values = [float(collision.critical_velocity(material, DIAMETER, DIAMETER,
                                                   steps_per_period=n).velocity)
                 for n in settings.ladder]
    vc = richardson(settings.ladder, vc_values)
    rebounds = [measure(n, vc["value"]) for n in settings.ladder]  # phases agree there to 1e-7
    out = {"vc": vc, "rebound": [],
           "restitution_finest": [float(np.median(rebounds[-1][_restitution_key(v)]))
                                  for v in RESTITUTION_SPEEDS]}
    for m in VC_MULTIPLES:
        out["rebound"].append(richardson(settings.ladder,
                                         [float(np.median(r[_rebound_key(m)])) for r in rebounds]))
    # the period of the v_c impact sets the timestep a bed needs for this accuracy (§7)
    c = jaxbed.materials.pair_constants(material, 0.5 * DIAMETER, 0.5 * DIAMETER)
    out["vc_period_s"] = float(jaxbed.timestep.collision_timestep(
        vc["value"], c, jaxbed.materials.pull_off_force(c), 1))
    return out


def add_errors(rows: list[dict], ref: dict, restitution: float) -> dict:
    """Signed errors of the worst phase: restitution absolute (worst speed too), rebound and v_c
    relative; the per-phase values are replaced by their medians and returned, per row."""
    per_phase = {}
    for row in rows:
        keys = [_restitution_key(v) for v in RESTITUTION_SPEEDS] + [
            _rebound_key(m) for m in VC_MULTIPLES] + ["vc"]
        per_phase[f"{row['precision']} {row['law']} N_c={row['n_c']}"] = {k: row[k] for k in keys}
        row["restitution_error"] = _worst([np.asarray(row[_restitution_key(v)]) - restitution
                                           for v in RESTITUTION_SPEEDS])
        for multiple, r_ref in zip(VC_MULTIPLES, ref["rebound"]):
            row[f"rebound_error_{multiple:g}vc"] = _worst(
                np.asarray(row[_rebound_key(multiple)]) / r_ref["value"] - 1.0)
        row["vc_error"] = _worst(np.asarray(row["vc"]) / ref["vc"]["value"] - 1.0)
        row["vc_phase_spread"] = float(np.max(row["vc"]) / np.min(row["vc"]) - 1.0)
        for k in keys:
            row[k] = float(np.median(row[k]))
    return per_phase


def _of(rows: list[dict], variant=REFERENCE) -> list[dict]:
    """The rows of one (precision, law) variant, by N_c."""
    return sorted((r for r in rows if (r["precision"], r["law"]) == tuple(variant)),
                  key=lambda r: r["n_c"])


def fitted_order(rows: list[dict], key: str, variant=REFERENCE, n_min: int = 50) -> float | None:
    """Least-squares slope of −log|error| against log N_c for N_c >= n_min."""
    pts = [(math.log(r["n_c"]), math.log(abs(r[key]))) for r in _of(rows, variant)
           if r["n_c"] >= n_min and r[key] != 0.0]
    if len(pts) < 2:
        return None
    x, y = np.array(pts).T
    return float(-np.polyfit(x, y, 1)[0])


def choose_default(rows: list[dict], variant=REFERENCE) -> int | None:
    """Cheapest N_c whose |v_c error| and that of every larger N_c are within tolerance."""
    choice = None
    for row in reversed(_of(rows, variant)):
        if abs(row["vc_error"]) > VC_TOLERANCE:
            break
        choice = row["n_c"]
    return choice


def plot(rows: list[dict], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = [("restitution_error", "|rebound/speed − e|, no adhesion", "C0")]
    series += [(f"rebound_error_{m:g}vc", f"rebound at {m:g} v_c (relative)", f"C{k + 1}")
               for k, m in enumerate(VC_MULTIPLES)]
    series += [("vc_error", "v_c (relative)", "k")]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharey=True)
    styles = dict(zip(VARIANTS, ("-", (0, (5, 1)), "--", ":")))
    for variant, style in styles.items():
        sel = _of(rows, variant)
        for key, label, color in series:
            err = [max(abs(r[key]), 1e-12) for r in sel]
            kw = dict(color=color, ls=style, marker="o", ms=3)
            axes[0].loglog([r["time_s"] for r in sel], err, label=label, **kw)
            axes[1].loglog([r["n_c"] for r in sel], err, **kw)
        if variant == REFERENCE:
            for r in sel:
                axes[0].annotate(str(r["n_c"]), (r["time_s"], abs(r["vc_error"])), fontsize=7,
                                 textcoords="offset points", xytext=(3, 3))
    for ax in axes:
        ax.axhline(VC_TOLERANCE, color="grey", ls="-.", lw=1)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_xlabel(f"wall time per batch of {rows[0]['batch']} impacts (s)")
    axes[1].set_xlabel("steps per contact period N_c")
    axes[0].set_ylabel("|error| against the converged float64 reference")
    handles = axes[0].get_lines()[:len(series)]
    handles += [plt.Line2D([], [], color="grey", ls=style, label=" ".join(variant))
                for variant, style in styles.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle("Two-body head-on collision, Table 1 pair of 60 µm spheres "
                 f"(labels: N_c; dash-dotted: {VC_TOLERANCE:.1%})")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


COLUMNS = [("n_c", "N_c", "d"), ("precision", "prec", "s"), ("law", "law", "s"),
           ("restitution_error", "e err", "+.2e")]
COLUMNS += [(f"rebound_error_{m:g}vc", f"reb {m:g}vc", "+.2e") for m in VC_MULTIPLES]
COLUMNS += [("vc_error", "v_c err", "+.2e"), ("time_s", "batch (s)", ".4f"),
            ("ns_per_collision_step", "ns/coll-step", ".1f")]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grid, ladder and batch")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--vc-reference", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=pathlib.Path, help=argparse.SUPPRESS)
    parser.add_argument("--law", default="swept", help=argparse.SUPPRESS)
    parser.add_argument("--precision", default="float64", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    if args.worker:
        args.out.write_text(json.dumps(run_worker(settings, args.vc_reference,
                                                  (args.precision, args.law))))
        return

    if os.environ.get("JAXBED_PRECISION", "float64") != "float64":
        raise SystemExit("run the benchmark with JAXBED_PRECISION unset: it needs a float64 reference")
    _, _, jaxbed, _ = _library()
    load_start = os.getloadavg()
    print(f"reference: float64, N_c = {settings.ladder}", file=sys.stderr, flush=True)
    ref = reference(settings)
    rows = []
    for precision, law in VARIANTS:
        rows += spawn_worker(precision, law, settings, args.quick, ref["vc"]["value"])
    restitution = float(jaxbed.Material().restitution)
    per_phase = add_errors(rows, ref, restitution)
    for row in rows:
        row["batch"] = settings.batch
        row["steps_per_impact"] = steps_per_impact(row["n_c"])

    summary = {}  # per float64 or mixed law: observed orders, the v_c error's C/N_c^p, the cheapest N_c
    for variant in (v for v in VARIANTS if v[0] != "float32"):
        orders = {key: fitted_order(rows, key, variant) for key, _, _ in COLUMNS[3:-2]}
        p = round(orders["vc_error"]) if orders["vc_error"] else None
        mid = [r for r in _of(rows, variant) if 50 <= r["n_c"] <= 400]
        summary[" ".join(variant)] = {
            "observed_orders": orders, "vc_error_order": p,
            "vc_error_times_n_c_to_the_order": (float(np.median(
                [r["vc_error"] * r["n_c"] ** p for r in mid])) if mid and p else None),
            "cheapest_n_c": choose_default(rows, variant)}
    choice = summary[" ".join(REFERENCE)]["cheapest_n_c"]
    extra = {
        "reference": ref,
        "summary": summary,
        "default_n_c": choice,
        "load_average_at_start": list(load_start),
        "per_phase": per_phase,
    }
    settings_doc = {**dataclasses.asdict(settings), "diameter_m": DIAMETER,
                    "restitution": restitution, "restitution_speeds_m_s": RESTITUTION_SPEEDS,
                    "vc_multiples": VC_MULTIPLES, "vc_tolerance": VC_TOLERANCE,
                    "phases_steps_before_contact": PHASES,
                    "timed_model": "contact_model(variant) (constant adhesion, friction)",
                    "timed_speeds": "geomspace(2 v_c, 20 v_c, batch)"}
    name = f"{NAME}_quick" if args.quick else NAME  # a smoke run keeps the real results
    json_path, _ = common.write_results(name, rows, settings_doc, extra)
    plot(rows, json_path.with_suffix(".png"))

    vc = ref["vc"]
    print(f"Table 1 pair, d = {DIAMETER * 1e6:g} µm, e = {restitution}; machine shared with other "
          f"jobs (load average {load_start[0]:.1f} at start): times are best of {settings.repeats}.")
    print(f"reference v_c = {vc['value']:.6e} m/s ({vc['method']}, order {vc['order']}, "
          f"± {vc['uncertainty']:.1e}); rebound references: "
          + ", ".join(f"{m:g} v_c: {r['value']:.5e} m/s ({r['method']}, ± {r['uncertainty']:.1e})"
                      for m, r in zip(VC_MULTIPLES, ref["rebound"])))
    print(f"e at N_c = {settings.ladder[-1]}: "
          + ", ".join(f"{x - restitution:+.1e}" for x in ref["restitution_finest"]))
    print(common.format_table(rows, COLUMNS))
    for name, result in summary.items():
        print(f"{name}: orders seen (fit over N_c >= 50): "
              + ", ".join(f"{k}: {v:.2f}" for k, v in result["observed_orders"].items()
                          if v is not None))
        coefficient, p = result["vc_error_times_n_c_to_the_order"], result["vc_error_order"]
        if coefficient is not None:
            n_needed = (abs(coefficient) / VC_TOLERANCE) ** (1.0 / p)
            print(f"  v_c error ≈ {coefficient:+.2f}/N_c^{p}: |error| <= {VC_TOLERANCE:.1%} needs "
                  f"N_c >= {n_needed:.0f}, i.e. dt <= T(v_c)/{n_needed:.0f} = "
                  f"{ref['vc_period_s'] / n_needed:.2e} s for this pair (T(v_c) = "
                  f"{ref['vc_period_s']:.3e} s); cheapest on the grid: {result['cheapest_n_c']}")
    print(f"wrote {json_path}, {json_path.with_suffix('.csv')}, {json_path.with_suffix('.png')}")
    if choice is None:
        print(f"default N_c: none of {settings.grid} keeps v_c within {VC_TOLERANCE:.1%}")
    else:
        print(f"default N_c (cheapest keeping float64 swept v_c within {VC_TOLERANCE:.1%} at "
              f"every phase): {choice}")


if __name__ == "__main__":
    main()
