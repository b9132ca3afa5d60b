"""Parameter studies: the study file, the members' runs (resumed after an interruption) and
the report, on a tiny coupled bed; block averaging against processes of known error."""

import csv
import json
import os
import shutil
import signal
import threading

import h5py
import numpy as np
import pytest

from jaxbed import fields, io, report, restart, simulate
from jaxbed.analysis import minimum_fluidization
from jaxbed.analysis.statistics import block_average, linear_drift, ratio_average
from jaxbed.model import load_state
from jaxbed.scenes import SceneError
from jaxbed.driver import Checkpoints, Interrupted
from jaxbed.study import AT_REST, write_plan, load_study, run_study, write_restarts

STUDY = """
name = "tiny"
scene = "demo"
settle = 0.0012
t_end = 0.0018
average_from = 0.001
[set]
"particles.count" = 60
"run.frame_interval" = 5e-4
"run.record_contacts" = true
[vary]
"material.youngs_modulus" = [3.162e6, 5e6]
"material.friction" = [0.35, 0.1]
"""


def _study_file(folder, text=STUDY):
    path = folder / "tiny.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    study = load_study(_study_file(folder))
    return study, folder / "out", run_study(study, folder / "out", progress=False)


def test_a_study_runs_every_member_from_one_settled_bed(ran):
    study, out, records = ran
    members = study.members()
    assert [m.name for m in members] == ["tiny-00", "tiny-01", "tiny-02", "tiny-03"]
    assert [m.settings for m in members][1] == {"material.youngs_modulus": 3.162e6,
                                                "material.friction": 0.1}
    settled = load_state(out / "settled.h5").particles
    for member, record in zip(members, records):
        config = io.read_metadata(record)["config"]
        assert config["material"]["youngs_modulus"] == member.settings["material.youngs_modulus"]
        assert config["material"]["friction"] == member.settings["material.friction"]
        assert config["initial"] == str((out / "settled.h5").resolve())
        assert io.read_series(record)["time"][-1] == pytest.approx(study.t_end, rel=1e-6)
        # every member starts from the settled bed: its first frame is that bed, a chunk on
        first = io.read_frame(record, 0)
        assert first["radius"].tolist() == np.asarray(settled.bodies.radius).tolist()
    assert json.loads((out / "study.json").read_text())["members"][3]["settings"] == {
        "material.youngs_modulus": 5e6, "material.friction": 0.1}


def test_a_rerun_keeps_finished_members_and_resumes_an_interrupted_one(ran):
    study, out, records = ran
    final = out / "tiny-03" / "tiny-03_final.h5"
    kept = out / "tiny-00" / "tiny-00_final.h5"
    before = load_state(final).particles.bodies.position
    stamp = kept.stat().st_mtime_ns
    final.unlink()  # as if killed after its last checkpoint
    assert run_study(study, out, progress=False, members=[3]) == [
        study.members()[3].scene.record_path(out / "tiny-03")]
    assert kept.stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(np.asarray(load_state(final).particles.bodies.position),
                                  np.asarray(before))


def test_members_run_batched_equal_their_runs_one_by_one(ran, tmp_path):
    """Members 00 and 01 (one E, two friction coefficients) as one ensemble, from the same
    settled bed: each member's record, checkpoints and final state as `run_scene` writes them,
    and the same trajectory as the member run alone (the same Δt: equal E)."""
    study, out, records = ran
    batched = tmp_path / "out"
    batched.mkdir()
    shutil.copy(out / "settled.h5", batched / "settled.h5")
    got = run_study(study, batched, progress=False, members=[0, 1], batched=True)
    assert [p.parent.name for p in got] == ["tiny-00", "tiny-01"]
    assert not (batched / "tiny-02").exists()
    for mine, alone in zip(got, records[:2]):
        assert (mine.parent / f"{mine.parent.name}_final.h5").exists()
        assert Checkpoints.paths(mine.parent, mine.parent.name)
        a, b = io.read_series(mine), io.read_series(alone)
        np.testing.assert_array_equal(a["time"], b["time"])
        np.testing.assert_array_equal(a["contacts"], b["contacts"])
        last = len(io.frame_times(alone)) - 1
        assert len(io.frame_times(mine)) == last + 1
        np.testing.assert_allclose(io.read_frame(mine, last)["position"],
                                   io.read_frame(alone, last)["position"], rtol=0, atol=1e-14)
    final = batched / "tiny-01" / "tiny-01_final.h5"  # as if killed after its last checkpoint
    before = np.asarray(load_state(final).particles.bodies.position)
    final.unlink()
    run_study(study, batched, progress=False, members=[0, 1], batched=True)  # resumes it alone
    np.testing.assert_array_equal(np.asarray(load_state(final).particles.bodies.position), before)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers are installed from the main thread only")
def test_a_batch_stopped_by_sigint_checkpoints_its_members_and_resumes(ran, tmp_path,
                                                                     monkeypatch):
    """SIGINT during a batched run stops the batch after the chunk under way: `Interrupted`,
    every member checkpointed there and none finished; the rerun goes on member by member to
    the trajectory of the members run alone."""
    study, out, records = ran
    batched = tmp_path / "out"
    batched.mkdir()
    shutil.copy(out / "settled.h5", batched / "settled.h5")
    save, sent = Checkpoints.__call__, []

    def interrupt_after_first_chunk(self, model, state, stats):
        save(self, model, state, stats)
        if not sent:  # one signal: a second one would end the process at once
            sent.append(os.kill(os.getpid(), signal.SIGINT))

    monkeypatch.setattr(Checkpoints, "__call__", interrupt_after_first_chunk)
    with pytest.raises(Interrupted, match=r"study members \['tiny-00', 'tiny-01'\] stopped at t = "):
        run_study(study, batched, progress=False, members=[0, 1], batched=True)
    monkeypatch.undo()
    for name in ("tiny-00", "tiny-01"):
        assert len(Checkpoints.paths(batched / name, name)) == 1
        assert not (batched / name / f"{name}_final.h5").exists()
    got = run_study(study, batched, progress=False, members=[0, 1], batched=True)
    for mine, alone in zip(got, records[:2]):
        last = len(io.frame_times(alone)) - 1
        np.testing.assert_allclose(io.read_frame(mine, last)["position"],
                                   io.read_frame(alone, last)["position"], rtol=0, atol=1e-14)


def test_an_interrupted_settling_resumes_from_its_checkpoint(ran, tmp_path, monkeypatch):
    """A settling killed before its end leaves checkpoints (every chunk here); the rerun resumes
    from the newest, gives the bed of the uninterrupted settling bit for bit, and removes them."""
    study, out, _ = ran
    path, scene = tmp_path / "settled.h5", study.settling_scene()

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(simulate, "save_state", killed)
        with pytest.raises(KeyboardInterrupt):
            simulate.settled_bed(scene, path, AT_REST, progress=False, checkpoint_seconds=0.0)
    left = Checkpoints.paths(tmp_path, "settled-settling")
    assert not path.exists() and len(left) == 2
    left[-1].unlink()  # killed before its last chunk: the rerun has a chunk to run
    simulate.settled_bed(scene, path, AT_REST, progress=False, checkpoint_seconds=0.0)
    assert not Checkpoints.paths(tmp_path, "settled-settling")
    resumed, uninterrupted = load_state(path).particles, load_state(out / "settled.h5").particles
    np.testing.assert_array_equal(np.asarray(resumed.bodies.position),
                                  np.asarray(uninterrupted.bodies.position))


def test_a_study_goes_on_in_a_fresh_folder_from_its_restarts(ran, tmp_path):
    """Stopped a chunk before its last member's end, the study packs into restarts of its
    settled bed and that member only (a finished member's restart is removed); a fresh folder
    with nothing but those restarts unpacks the bed and resumes the member, which ends as the
    uninterrupted one, its fields over the whole run included. Once it has finished, packing
    removes its restart."""
    study, out, _ = ran
    stopped = tmp_path / "stopped"
    shutil.copytree(out, stopped)
    (stopped / "tiny-03" / "tiny-03_final.h5").unlink()
    Checkpoints.paths(stopped / "tiny-03", "tiny-03")[-1].unlink()
    folder = tmp_path / "restarts"
    stale = restart.path_of(folder / "tiny", "tiny-00")
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"an older restart of a member that has finished since")
    written = write_restarts(stopped, folder)
    assert sorted(p.name for p in written) == ["settled.restart.npz", "tiny-03.restart.npz"]
    assert not stale.exists()
    fresh = tmp_path / "fresh"
    record, = run_study(study, fresh, progress=False, members=[3], restarts=folder)
    final = {k: restart.compact_arrays(load_state(f / "tiny-03" / "tiny-03_final.h5"))
             for k, f in (("straight", out), ("resumed", fresh))}
    for name, value in final["straight"].items():
        np.testing.assert_allclose(final["resumed"][name], value, rtol=1e-12, atol=1e-300,
                                   err_msg=name)
    a, b = fields.record_fields(out / "tiny-03" / "tiny-03.h5"), fields.record_fields(record)
    assert a.keys() == b.keys()
    for name in set(a) - {"wall_seconds"}:
        np.testing.assert_allclose(b[name], a[name], rtol=1e-12, atol=0, err_msg=name)
    write_restarts(fresh, folder)
    assert not restart.path_of(folder / "tiny", "tiny-03").exists()
    assert restart.path_of(folder / "tiny", "settled").exists()  # members 0-2 are still to run


def test_a_settling_packed_before_its_end_goes_on_in_a_fresh_folder(ran, tmp_path, monkeypatch):
    """A study stopped while its bed settles packs the settling's newest checkpoint; a fresh
    folder with that restart only settles on from it to the bed of the uninterrupted study, bit
    for bit. Once the bed is settled, packing removes the settling's restart."""
    study, out, _ = ran
    stopped = tmp_path / "stopped"

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(simulate, "save_state", killed)
        with pytest.raises(KeyboardInterrupt):
            run_study(study, stopped, progress=False)
    assert [p.name for p in Checkpoints.paths(stopped, "settled-settling")] == [
        "settled-settling.checkpoint-00000001.h5"]  # its first chunk's: chunks before its end
    folder = tmp_path / "restarts"
    written = write_restarts(stopped, folder)
    assert [p.name for p in written] == ["settled-settling.restart.npz"]
    fresh = tmp_path / "fresh"
    run_study(study, fresh, progress=False, members=[0], restarts=folder)
    a, b = (load_state(f / "settled.h5").particles for f in (out, fresh))
    np.testing.assert_array_equal(np.asarray(a.bodies.position), np.asarray(b.bodies.position))
    np.testing.assert_array_equal(np.asarray(a.bodies.velocity), np.asarray(b.bodies.velocity))
    write_restarts(fresh, folder)
    assert not restart.path_of(folder / "tiny", "settled-settling").exists()
    assert restart.path_of(folder / "tiny", "settled").exists()


def test_a_folder_of_another_study_is_refused(ran, tmp_path):
    study, out, _ = ran
    other = load_study(_study_file(tmp_path, STUDY.replace("5e6]", "6e6]")))
    with pytest.raises(ValueError, match=r"another study.*vary\.material\.youngs_modulus\[1\] "
                                         r"is 5000000\.0 there, 6000000\.0 here"):
        run_study(other, out, progress=False)


@pytest.mark.parametrize("members", [[4], ["tiny-7"], [-1]])
def test_a_member_the_study_lacks_is_refused(ran, members):
    study, out, _ = ran
    with pytest.raises(SceneError, match="no member"):
        run_study(study, out, progress=False, members=members)


def test_a_plan_from_before_a_key_existed_is_read_at_the_value_its_runs_had(ran, tmp_path):
    """A folder whose plan predates `contact.precision` ran in float64 (the default now: it
    resumes); one that predates `contact.swept` ran the point law (now not the default: it is
    refused, naming the key)."""
    study, out, _ = ran
    plan = json.loads((out / "study.json").read_text())
    for key, resumes in (("precision", True), ("swept", False)):
        old = json.loads(json.dumps(plan))
        del old["scene"]["contact"][key]
        folder = tmp_path / key
        folder.mkdir()
        (folder / "study.json").write_text(json.dumps(old))
        if resumes:
            write_plan(study, folder)
            assert json.loads((folder / "study.json").read_text()) == plan
        else:
            with pytest.raises(ValueError, match=r"scene\.contact\.swept is False there, True"):
                write_plan(study, folder)


def test_the_report_measures_every_member(ran):
    study, out, _ = ran
    written = report.study_report(out)
    names = {p.name for p in written}
    assert {"report.json", "summary.csv", "coordination_pdf.png", "means.png"} <= names
    rows = json.loads((out / "report.json").read_text())["members"]
    assert [r["status"] for r in rows] == ["finished"] * 4
    for row, record in zip(rows, (out / f"tiny-0{k}" / f"tiny-0{k}.h5" for k in range(4))):
        m = row["measures"]
        series = io.read_series(record)
        late = series["time"] >= study.average_from
        assert m["mean_coordination"]["mean"] == pytest.approx(
            np.mean(series["mean_coordination"][late]))
        assert m["mean_coordination"]["samples"] == late.sum()
        pdf = m["coordination_pdf"]
        assert sum(pdf["density"]) == pytest.approx(1.0)
        assert pdf["samples"] == 60 * m["frames"]
        assert m["weight_per_area"] > 0 and "bubble_count" in m
    sampled = report.measure(out / "tiny-00" / "tiny-00.h5", study.average_from,
                             sample_height=1e-3)
    assert sampled["velocity_at_height"]["samples"] == sampled["velocity_at_height_pdf"]["samples"]
    exported = np.load(fields.export_fields(out / "tiny-00" / "tiny-00.h5", out / "fields.npz"))
    assert exported["gas_fraction"].shape[1:] == (2, 2, 12)
    assert exported["weight_per_area"] == pytest.approx(rows[0]["measures"]["weight_per_area"])
    series = io.read_series(out / "tiny-00" / "tiny-00.h5")
    np.testing.assert_array_equal(exported["mean_coordination"], series["mean_coordination"])
    lines = (out / "summary.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("member,status,t_end,material.youngs_modulus")
    assert lines[0].endswith(",drifting")
    whole = report.measure(out / "tiny-00" / "tiny-00.h5")  # every chunk: enough for a line
    assert set(whole["drift"]) == {"bed_height", "mean_coordination"}
    assert whole["drift"]["mean_coordination"]["rate"] == pytest.approx(
        np.polyfit(series["time"], series["mean_coordination"], 1)[0])


def test_an_exported_study_reports_as_its_records_do(ran, tmp_path):
    """`export_study` keeps the plan and each member's fields (float32 ε): the report of the
    exported folder gives the records' measures and their states; a folder of another study
    is refused."""
    study, out, _ = ran
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    (folder / "tiny-02" / "tiny-02_final.h5").unlink()  # as if interrupted
    written = report.export_study(folder, tmp_path / "kept")
    assert [p.name for p in written] == ["study.json"] + [f"tiny-0{k}_fields.npz" for k in range(4)]
    report.study_report(tmp_path / "kept")
    rows = json.loads((tmp_path / "kept" / "report.json").read_text())["members"]
    assert [r["status"] for r in rows] == ["finished (from its exported fields)"] * 2 + [
        "running or interrupted (from its exported fields)",
        "finished (from its exported fields)"]
    for k, row in enumerate(rows):
        full = report.measure(folder / f"tiny-0{k}" / f"tiny-0{k}.h5", study.average_from)
        np.testing.assert_equal(row["measures"], json.loads(json.dumps(full)))
    assert "force_ratio_pdf" in rows[0]["measures"]
    (tmp_path / "kept" / "study.json").unlink()  # kept with its report alone: the plan is there
    report.study_report(tmp_path / "kept")
    assert json.loads((tmp_path / "kept" / "report.json").read_text())["members"] == rows
    plan = json.loads((folder / "study.json").read_text())
    plan["t_end"] *= 2
    (folder / "study.json").write_text(json.dumps(plan))
    with pytest.raises(ValueError, match="another study"):
        report.export_study(folder, tmp_path / "kept")


def test_the_report_reads_u_mf_and_the_bubbling_onsets_off_a_ramped_member(ran, tmp_path):
    """A member whose series has a ramped inlet (written into a copy of a record) gets the
    Fig. 9 measures: its ΔP(U) from t >= average_from, the fit of `minimum_fluidization` on
    exactly those points (or why it could not be fitted), the bubble onset, the summary's
    columns and the ramp figure; the members at a constant inlet get none."""
    study, out, _ = ran
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    record = folder / "tiny-01" / "tiny-01.h5"
    with h5py.File(record, "r+") as f:
        n = f["series/inlet_velocity"].shape[0]
        f["series/inlet_velocity"][...] = np.linspace(0.0, 0.02, n)
    written = {p.name for p in report.study_report(folder)}
    assert "ramp.png" in written
    rows = json.loads((folder / "report.json").read_text())["members"]
    assert ["ramp" in r["measures"] for r in rows] == [False, True, False, False]
    ramp, series = rows[1]["measures"]["ramp"], io.read_series(record)
    late = series["time"] >= study.average_from
    np.testing.assert_array_equal(ramp["u"], series["inlet_velocity"][late])
    np.testing.assert_array_equal(ramp["pressure_drop"], series["pressure_drop"][late])
    weight = rows[1]["measures"]["weight_per_area"]
    try:
        fit = minimum_fluidization(series["inlet_velocity"][late], series["pressure_drop"][late],
                                   weight)
    except ValueError as err:
        assert ramp["fit_error"] == str(err)
    else:
        assert ramp["u_mf"] == fit.u_mf or np.isnan(fit.u_mf) and np.isnan(ramp["u_mf"])
    u_frames = np.interp(io.frame_times(record), series["time"], series["inlet_velocity"])
    late_frames = io.frame_times(record) >= study.average_from
    measured = report.measure(out / "tiny-01" / "tiny-01.h5", study.average_from)
    counts = measured["bubble_count"]
    assert counts["samples"] == late_frames.sum()
    assert ramp["u_bubbles"] in u_frames[late_frames] or np.isnan(ramp["u_bubbles"])
    assert ramp["u_bed_bubbles"] in u_frames[late_frames] or np.isnan(ramp["u_bed_bubbles"])
    np.testing.assert_allclose(ramp["frame_u"], u_frames[late_frames])
    assert np.mean(ramp["frame_bubble_counts"]) == pytest.approx(counts["mean"])
    assert len(ramp["frame_bed_bubble_counts"]) == late_frames.sum()
    assert np.mean(ramp["frame_bed_height"]) == pytest.approx(measured["bed_height"]["mean"])
    lines = (folder / "summary.csv").read_text().splitlines()
    assert lines[0].endswith("u_mf,u_bubbling,u_bubbles,u_bed_bubbles,drifting")
    assert lines[1].endswith(",,,,")


def test_the_report_lists_a_member_stopped_before_its_first_chunk(ran, tmp_path):
    study, out, _ = ran
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    member = study.members()[1]
    simulate.new_record(member.scene, folder / member.name).close()  # a record, no chunk yet
    (folder / member.name / f"{member.name}_final.h5").unlink()
    report.study_report(folder)
    rows = json.loads((folder / "report.json").read_text())["members"]
    record = member.scene.record_path(folder / member.name)
    assert rows[1]["status"] == ("running or interrupted, not measurable yet: "
                                 f"{record}: no chunk recorded yet")
    assert "measures" not in rows[1] and "measures" in rows[0]


def test_the_report_lists_an_exported_member_that_has_not_reached_its_average(ran, tmp_path):
    """The export of a running study: a member's fields end before `average_from` (its frames
    and chunks cut there); the report lists it without measures, as for a record."""
    study, out, _ = ran
    folder = tmp_path / "kept"
    report.export_study(out, folder)
    path = folder / "tiny-01_fields.npz"
    with np.load(path) as data:
        fields = dict(data)
    frames = fields["times"] < study.average_from
    chunks = fields["series_time"] < study.average_from
    for key in ("times", "bed_height", "coordination_histogram", "gas_fraction",
                "force_ratio_histogram", "force_ratio_samples"):
        fields[key] = fields[key][frames]
    for key in ("series_time", "mean_coordination", "wall_seconds", "pressure_drop",
                "inlet_velocity"):
        fields[key] = fields[key][chunks]
    np.savez(path, **{**fields, "finished": np.array(False)})
    report.study_report(folder)
    rows = json.loads((folder / "report.json").read_text())["members"]
    assert rows[1]["status"] == ("running or interrupted (from its exported fields), not "
                                 f"measurable yet: {path}: fewer than two frames after t = "
                                 f"{study.average_from} s")
    assert "measures" not in rows[1] and all("measures" in rows[k] for k in (0, 2, 3))


@pytest.mark.parametrize("change, replacement", [
    ('average_from = 0.001', 'average_from = 0.01'),  # after t_end
    ('"material.friction"', '"particles.count"'),  # the settled bed's particles varied
    ('scene = "demo"', 'scene = "demo"\ncolour = "red"'),  # an unknown key
    ('"material.youngs_modulus" = [3.162e6, 5e6]', '"material.youngs_modulus" = [-1.0]'),
])
def test_bad_studies_are_refused(tmp_path, change, replacement):
    with pytest.raises(SceneError):
        load_study(_study_file(tmp_path, STUDY.replace(change, replacement)))


def test_block_average_of_independent_samples_is_the_naive_error():
    x = np.random.default_rng(0).normal(2.0, 3.0, 4096)
    avg = block_average(x)
    assert avg.mean == pytest.approx(np.mean(x))
    assert avg.error == pytest.approx(3.0 / np.sqrt(x.size), rel=0.15)
    assert avg.independent


def test_block_average_of_a_correlated_process_finds_its_larger_error():
    """AR(1), x_k = φ x_(k-1) + η_k: the mean's variance is Var(x) (1 + φ)/(1 − φ)/n."""
    phi, n = 0.9, 2**15
    rng = np.random.default_rng(1)
    eta, x = rng.normal(size=n), np.empty(n)
    x[0] = eta[0] / np.sqrt(1 - phi**2)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + eta[k]
    exact = np.sqrt(1 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)
    avg = block_average(x)
    assert avg.error == pytest.approx(exact, rel=0.25)
    assert avg.error > 3 * np.std(x) / np.sqrt(n)  # the naive error is far too small


def test_a_pooled_mean_of_one_sample_per_frame_is_the_block_average():
    x = np.random.default_rng(2).normal(1.0, 0.5, 300)
    pooled, blocked = ratio_average(x, np.ones_like(x)), block_average(x)
    assert (pooled.mean, pooled.samples) == pytest.approx((blocked.mean, blocked.samples))
    assert pooled.error == pytest.approx(blocked.error, rel=1e-12)


def test_the_error_of_a_pooled_mean_is_the_spread_of_its_repeats():
    """Frames of Poisson-many exponential volumes whose scale drifts slowly (an AR(1) in log
    volume, so the frames are correlated): the estimated error of Σ V / Σ n agrees with the
    spread of the estimate over independent repeats of the series, where the naive error of
    the pooled volumes is half as large."""
    rng = np.random.default_rng(3)
    frames, phi = 2048, 0.8

    def series():
        eta, drift = rng.normal(scale=0.3, size=frames), np.empty(frames)
        drift[0] = eta[0] / np.sqrt(1 - phi**2)
        for k in range(1, frames):
            drift[k] = phi * drift[k - 1] + eta[k]
        counts = rng.poisson(2.5, frames)
        frame = np.repeat(np.arange(frames), counts)
        volumes = rng.exponential(np.exp(drift[frame]))
        return np.bincount(frame, volumes, minlength=frames), counts, volumes

    repeats = [series() for _ in range(200)]
    pooled = [ratio_average(totals, counts) for totals, counts, _ in repeats]
    spread = np.std([p.mean for p in pooled], ddof=1)
    assert np.median([p.error for p in pooled]) == pytest.approx(spread, rel=0.2)
    naive = [np.std(v, ddof=1) / np.sqrt(v.size) for *_, v in repeats]
    assert np.median(naive) < 0.6 * spread


def test_block_average_is_not_stopped_by_white_noise_over_a_slow_drift():
    """White noise over a weak AR(1) drift (φ = 0.98): the errors of the finest block levels
    agree (the noise dominates them) while the drift makes the mean's error ≈ 3× the naive
    one; the error is read at blocks long enough to see the drift."""
    rng, n, phi, amplitude = np.random.default_rng(4), 1024, 0.98, 0.3
    ratios = []
    for _ in range(20):
        eta, drift = rng.normal(scale=amplitude * np.sqrt(1 - phi**2), size=n), np.empty(n)
        drift[0] = rng.normal(scale=amplitude)
        for k in range(1, n):
            drift[k] = phi * drift[k - 1] + eta[k]
        x = rng.normal(size=n) + drift
        ratios.append(block_average(x).error / (np.std(x, ddof=1) / np.sqrt(n)))
    assert np.median(ratios) > 1.4


def test_a_lifted_plug_drifts_and_a_fluctuating_bed_does_not():
    """A bed top rising at 16.6 mm/s with 2 µm of noise (the deep narrow bed's lifted plug) is
    drifting, its rate and change recovered; the same noise about a constant height, and an
    oscillation of many periods over the window, are not; a weak trend under strong noise
    is not either (the line explains little of the variance)."""
    rng = np.random.default_rng(5)
    t = np.linspace(0.05, 0.15, 50)
    plug = linear_drift(t, 5.3e-3 + 16.6e-3 * t + rng.normal(scale=2e-6, size=t.size))
    assert plug.drifting and plug.r_squared > 0.999
    assert plug.rate == pytest.approx(16.6e-3, rel=1e-3)
    assert plug.change == pytest.approx(16.6e-3 * 0.1, rel=1e-3)
    for steady in (2.4e-3 + rng.normal(scale=1e-4, size=t.size),
                   2.4e-3 + 2e-4 * np.sin(2 * np.pi * t / 0.013),
                   2.4e-3 + 1e-4 * t + rng.normal(scale=1e-4, size=t.size)):
        assert not linear_drift(t, steady).drifting
    with pytest.raises(ValueError):
        linear_drift(t[:2], t[:2])


def test_the_report_warns_of_the_member_whose_window_drifts(ran, tmp_path):
    """An exported study whose members' bed heights and coordinations fluctuate about constant
    values, except one member's bed top, which rises on a line (a lifted plug): the report
    warns of that member alone and its summary row names the drifting series."""
    _, out, _ = ran
    kept = tmp_path / "kept"
    report.export_study(out, kept)
    plan = json.loads((kept / "study.json").read_text())
    (kept / "study.json").write_text(json.dumps({**plan, "average_from": 0.0}))

    def wiggle(n):  # a fluctuation about 1 with no trend
        return 1.0 + 0.01 * (-1.0) ** np.arange(n)

    for k in range(4):
        path = kept / f"tiny-0{k}_fields.npz"
        fields = dict(np.load(path))
        fields["bed_height"] = 1e-3 * wiggle(fields["times"].size)
        fields["mean_coordination"] = wiggle(fields["series_time"].size)
        if k == 1:
            fields["bed_height"] = 1e-3 + 0.017 * fields["times"]
        np.savez(path, **fields)
    with pytest.warns(report.DriftWarning) as caught:
        report.study_report(kept)
    assert [str(w.message).split(":")[0] for w in caught
            if issubclass(w.category, report.DriftWarning)] == ["tiny-01"]
    with (kept / "summary.csv").open() as f:
        assert [row["drifting"] for row in csv.DictReader(f)] == ["", "bed_height", "", ""]


def test_the_bubbles_in_the_bed_count_wall_bubbles_and_leave_out_the_freeboard(tmp_path):
    """Exported fields of two synthetic frames (cells 0.5 mm, the bed 20 cells deep): two
    central voids, one of them rising, one against a y wall and the freeboard above the bed.
    The central bubbles are the two; the bubbles in the bed those and the wall one, not the
    freeboard, and their rise velocities are tracked like those of the central ones."""
    h, frames = 0.5e-3, 2
    eps = np.full((frames, 2, 12, 30), 0.4)
    eps[:, :, :, 22:] = 1.0  # the freeboard: touches both walls, above the bed
    eps[:, :, 0:2, 10:12] = 0.95  # 8 cells against the wall y = 0
    eps[0, :, 5:7, 5:7] = eps[1, :, 5:7, 6:8] = 0.95  # 8 cells, rising one cell a frame
    eps[:, :, 8, 15] = 0.95  # 2 cells
    series_time = np.array([1e-3, 2e-3])
    np.savez(tmp_path / "fields.npz", times=series_time, gas_fraction=eps, cell_size=h,
             bed_height=np.full(frames, 20 * h), series_time=series_time,
             mean_coordination=np.ones(frames), pressure_drop=np.ones(frames),
             weight_per_area=1.0, periodic_x=False)
    m = report.measure_fields(tmp_path / "fields.npz")
    assert m["bubble_count"]["mean"] == 2 and m["bed_bubble_count"]["mean"] == 3
    assert m["bubble_volume"]["mean"] == pytest.approx(5 * h**3)
    assert m["bed_bubble_volume"]["mean"] == pytest.approx(6 * h**3)
    assert m["bed_bubble_volume"]["samples"] == 6
    assert m["bubble_velocity"]["mean"] == pytest.approx(0.5 * h / 1e-3)  # (1 cell + 0) / 2
    assert m["bed_bubble_velocity"]["mean"] == pytest.approx(h / 1e-3 / 3)  # the wall one stays
    assert m["bed_bubble_velocity_pdf"]["samples"] == 3
