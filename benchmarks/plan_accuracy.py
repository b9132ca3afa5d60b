"""How well the start-up plan's wall time (`jaxbed.cost.estimate`) predicts the run.

`jaxbed run` prints "about N s here" before it starts. This benchmark runs built-in scenes
through the production path (`build`, then `jaxbed.run` in the scene's own chunks, the §7
adaptive Δt) and sets the plan beside what the run took: in all (build and compilation
included, what the user waits for) and in its chunks after the first (the steady pace, to set beside the plan's
part after compilation). The ratio measured/planned is the figure; the plan promises it within
2× on the demo. Each scene runs to its own t_end or to `T_END` where that is shorter.

    python -m benchmarks.plan_accuracy            # demo, jet_small, settle, bubbling (≈ 5 min)
    python -m benchmarks.plan_accuracy --quick    # demo to 5 ms
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import format_table, machine_info, write_results
from jaxbed import cost
from jaxbed.driver import run
from jaxbed.model import build
from jaxbed.scenes import load_scene

T_END = {"demo": None, "jet_small": 0.02, "settle": 0.005, "bubbling": 0.006}  # s; None: own
COLUMNS = [("scene", "scene", "s"), ("t_end", "t_end s", "g"), ("planned_s", "planned s", ".3g"),
           ("total_s", "total s", ".3g"), ("steady_s", "steady s", ".3g"),
           ("total_over_planned", "total/plan", ".2f"),
           ("steady_over_planned", "steady/plan", ".2f"), ("planned_dt", "plan Δt s", ".3g"),
           ("mean_dt", "run Δt s", ".3g")]


def measure(name: str, t_end: float | None) -> dict:
    """The plan of scene `name` to `t_end` and the run's wall times."""
    scene = load_scene(name)
    if t_end is not None:
        scene = dataclasses.replace(scene, run=dataclasses.replace(scene.run, t_end=t_end))
    t_end = scene.run.t_end
    plan = cost.estimate(scene)
    tic = time.perf_counter()
    model, state = build(scene)  # and the plan of its run, as `jaxbed run` runs it
    result = run(model, state, progress=False)
    total = time.perf_counter() - tic
    walls, times = result.series["wall_seconds"], result.series["time"]
    # the chunks after the first, scaled to the whole run: the pace without compilation
    steady = float(walls[1:].sum() * t_end / (times[-1] - times[0])) if len(walls) > 1 else None
    steps = int(result.state.particles.step) - int(state.particles.step)
    return dict(scene=name, t_end=t_end, planned_s=plan.seconds, total_s=total, steady_s=steady,
                total_over_planned=total / plan.seconds,
                steady_over_planned=(None if steady is None else
                                     steady / (plan.seconds - cost.COMPILE_SECONDS)),
                planned_dt=plan.dt, mean_dt=t_end / steps, chunks=len(walls),
                retries=int(result.counters.retries))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=list(T_END), choices=list(T_END))
    p.add_argument("--quick", action="store_true", help="smoke test: the demo to 5 ms")
    args = p.parse_args(argv)
    plan = {"demo": 0.005} if args.quick else {name: T_END[name] for name in args.scenes}
    info = machine_info()
    print(f"{info['cpu']}, {info['cores']} cores | load average "
          f"{info['load_average_1_5_15min']}", flush=True)
    rows = []
    for name, t_end in plan.items():
        rows.append(measure(name, t_end))
        print(format_table(rows[-1:], COLUMNS), flush=True)
    print(format_table(rows, COLUMNS))
    write_results("plan_accuracy_quick" if args.quick else "plan_accuracy", rows,
                  dict(t_end=plan, speed_model=dict(
                      compile_s=cost.COMPILE_SECONDS,
                      ns_per_particle_step=cost.NS_PER_PARTICLE_STEP,
                      ns_per_step=cost.NS_PER_STEP,
                      ns_per_gas_cell_step=cost.NS_PER_GAS_CELL_STEP)))


if __name__ == "__main__":
    main()
