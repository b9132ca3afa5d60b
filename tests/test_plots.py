"""The default plots of a run (`jaxbed.plots`): PNGs of a record's series, side view,
coordination, pressure drop and gas fraction."""

import numpy as np
import pytest
from matplotlib.image import imread

from jaxbed import io, plots, report
from jaxbed.analysis import minimum_fluidization


def test_fluidization_plots_write_pngs(tmp_path):
    """ΔP(U) of a synthetic ramp (a fixed-bed line, then the bed's weight) with and without its
    fit, and ε maps at three times."""
    weight, u_mf = 50.0, 5e-3
    u = np.linspace(0.0, 4 * u_mf, 121)
    dp = np.minimum(weight * u / u_mf, weight) + np.random.default_rng(1).normal(0, 0.3, u.size)
    fit = minimum_fluidization(u, dp, weight)
    for name, f in (("fit", fit), ("bare", None)):
        path = plots.plot_pressure_drop(u, dp, f, tmp_path / f"dp_{name}.png")
        assert imread(path).shape[0] > 100
    eps = np.clip(np.random.default_rng(0).uniform(0.3, 1.0, (3, 2, 20, 50)), 0.3, 1.0)
    path = plots.plot_gas_fraction(eps, 0.18e-3, tmp_path / "eps.png", times=[0.0, 0.1, 0.2])
    assert imread(path).shape[0] > 100
    with pytest.raises(ValueError, match="times"):
        plots.plot_gas_fraction(eps, 0.18e-3, tmp_path / "bad.png", times=[0.0])


def test_plot_run_adds_pressure_drop_and_gas_fraction_when_recorded(tmp_path):
    h5 = tmp_path / "bed.h5"
    n, eps = 5, np.full((2, 20, 50), 0.6)
    with io.Recorder(h5, "bed") as rec:
        for k in range(3):
            rec.write_frame(0.1 * k, {"position": np.full((n, 3), 1e-3), "radius": np.full(n, 3e-5),
                                      "grid": {"origin": np.zeros(3), "spacing": 0.18e-3,
                                               "gas_fraction": eps}})
            rec.append_series(time=0.1 * k, kinetic_energy=1.0 + k, inlet_velocity=1e-3 * k,
                              pressure_drop=10.0 * k)
    names = sorted(p.name for p in plots.plot_run(h5, tmp_path / "png"))
    assert names == ["bed_gas_fraction.png", "bed_pressure_drop.png", "bed_series.png",
                     "bed_side.png"]


def test_a_constant_inlet_plots_the_pressure_drop_against_time_beside_the_weight(tmp_path,
                                                                                 monkeypatch):
    """A scene's record at a constant inlet: ΔP(t) with the weight per area from its config
    (Σ m g / (Lx Ly) with the scene's density and gravity), not ΔP(U) at one velocity."""
    from jaxbed.scenes import load_scene

    scene = load_scene("demo")
    h5 = tmp_path / "demo.h5"
    radius = np.full(300, 30e-6)
    with io.Recorder(h5, "demo", {"config": scene.as_dict()}) as rec:
        for k in range(3):
            rec.write_frame(0.01 * k, {"position": np.full((300, 3), 1e-4), "radius": radius})
            rec.append_series(time=0.01 * (k + 1), kinetic_energy=1.0, inlet_velocity=0.02,
                              pressure_drop=5.0 + k)
    history, ramp = [], []
    real = plots.plot_pressure_history
    monkeypatch.setattr(plots, "plot_pressure_history",
                        lambda t, dp, weight, path, title: history.append(weight)
                        or real(t, dp, weight, path, title))
    monkeypatch.setattr(plots, "plot_pressure_drop", lambda *args: ramp.append(args))
    written = {p.name for p in plots.plot_run(h5, tmp_path)}
    assert {"demo_pressure_drop.png", "demo_side.png", "demo_series.png"} <= written
    assert not ramp and history == [pytest.approx(
        300 * 2200.0 * 4 / 3 * np.pi * 30e-6**3 * 9.81 / 0.36e-3**2, rel=1e-12)]


def _axes_of(monkeypatch):
    """The Figure each plot function saves, caught at `_save`."""
    saved = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: saved.append(fig) or path)
    return saved


def test_study_figures_drop_empty_panels_say_no_bubbles_and_show_mm(monkeypatch, tmp_path):
    saved = _axes_of(monkeypatch)
    nan = {"mean": float("nan"), "error": float("nan")}
    rows = [{"name": f"m{k}", "settings": {"material.youngs_modulus": e},
             "measures": {"bed_height": {"mean": 1.5e-3 * (k + 1), "error": 1e-5},
                          "bubble_volume": nan, "bubble_count": {"mean": 0.0, "error": 0.0},
                          "bubble_volume_pdf": {"x": [], "density": [], "samples": 0}}}
            for k, e in enumerate((3.162e6, 3.162e7))]
    plots.plot_study_means(rows, ["material.youngs_modulus"],
                           ("bed_height", "bubble_volume", "bubble_count"), report.LABELS,
                           tmp_path / "means.png")
    axes = saved[-1].axes
    assert [ax.get_ylabel().replace("\n", " ") for ax in axes] == [
        "bed height (mm)", "central bubbles per frame"]  # no panel without a value
    np.testing.assert_allclose(np.asarray(axes[0].containers[0].lines[0].get_ydata(), float),
                               [1.5, 3.0])  # in mm
    plots.plot_study_pdfs(rows, "bubble_volume_pdf", report.LABELS["bubble_volume_pdf"],
                          tmp_path / "pdf.png", empty="no bubbles")
    assert [t.get_text() for t in saved[-1].axes[0].texts] == ["no bubbles in any member"]
