"""The compact restarts committed in the repository (docs/outputs.md 'Compact restarts'), whose
runs go on for hours from them on other machines: `build(scene, resume=...)` restores each
member's bit for bit, the arrays the restart holds, and plans the run that wrote it — the
t_end and chunk length of its plan, the Δt policy and recorded contacts of its scene — whether
it comes from the restart or from a checkpoint holding the same plan. Nothing is run; with no
run in flight there is nothing to check."""

from pathlib import Path

import jax
import numpy as np
import pytest

from jaxbed import restart
from jaxbed.model import Plan, Saved, build
from jaxbed.scenes import same_setup
from jaxbed.study import load_study

FOLDER = Path(__file__).parents[1] / restart.FOLDER


def _committed() -> list:
    """(member, restart path) of every study member with a restart in the repository."""
    return [(member, restart.path_of(study, member.name))
            for study in sorted(p for p in FOLDER.iterdir() if p.is_dir())
            for member in load_study(study.name).members()
            if restart.path_of(study, member.name).exists()]


COMMITTED = _committed()


@pytest.fixture(scope="module", params=COMMITTED, ids=[m.name for m, _ in COMMITTED])
def restored(request):
    """(member scene, restart, the (model, state) that `build` restores from it)."""
    member, path = request.param
    scene = member.scene
    packed = restart.read(path)
    assert same_setup(packed.meta["plan"]["scene"], scene, bed=False)
    return scene, packed, build(scene, resume=packed)


def _same_state(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _expected_plan(scene, plan: dict) -> Plan:
    """The plan a run resumed from `plan` (a checkpoint's or a restart's metadata) took before
    the plan was the model's: `run(..., t_end=plan['t_end'], chunk_steps=plan['chunk_steps'],
    dt=scene.run.dt, record_contacts=scene.run.record_contacts)`."""
    return Plan(t_end=plan["t_end"], chunk_steps=plan["chunk_steps"], dt=scene.run.dt,
                record_contacts=scene.run.record_contacts)


def test_a_committed_restart_resumes_bit_for_bit_with_its_plan(restored):
    scene, packed, (resumed, again) = restored
    a, bodies, p = packed.arrays, again.particles.bodies, again.particles
    for name in ("position", "velocity", "spin", "radius", "force", "torque"):
        np.testing.assert_array_equal(np.asarray(getattr(bodies, name)), a[name], err_msg=name)
    for name in ("time", "dt", "step"):
        np.testing.assert_array_equal(np.asarray(getattr(p, name)), a[name], err_msg=name)
    assert tuple(resumed.capacities) == tuple(int(c) for c in a["capacities"])
    _same_state(build(scene, resume=packed)[1], again)  # restored alike every time
    assert resumed.plan == _expected_plan(scene, packed.meta["plan"])
    assert float(again.particles.time) == float(packed.meta["time"]) < resumed.plan.t_end
    # the checkpoints it writes hold the same plan, which old code reads as before
    meta = resumed.plan.as_meta(scene)
    assert {k: meta[k] for k in ("t_end", "chunk_steps")} == {
        k: packed.meta["plan"][k] for k in ("t_end", "chunk_steps")}
    assert same_setup(meta["scene"], scene) and same_setup(packed.meta["plan"]["scene"],
                                                           scene, bed=False)


def test_a_checkpoint_of_todays_plan_resumes_as_its_restart_does(restored):
    """A working checkpoint's metadata hold the plan as {scene, t_end, chunk_steps}."""
    scene, packed, (model, state) = restored
    resumed, again = build(scene, resume=Saved(state, packed.meta["plan"]))
    assert again is state and resumed.capacities == model.capacities
    assert resumed.plan == _expected_plan(scene, packed.meta["plan"])


def test_a_resumed_run_is_extended_or_refused_a_t_end_it_has_passed(restored):
    scene, packed, (_, state) = restored
    later = 1.2 * packed.meta["plan"]["t_end"]
    assert build(scene, later, resume=Saved(state, packed.meta["plan"]))[0].plan.t_end == later
    with pytest.raises(ValueError, match="the run to resume is at"):
        build(scene, 0.5 * float(packed.meta["time"]), resume=Saved(state, packed.meta["plan"]))
