"""How the narrow bed's onset of bubbling depends on how it is read (docs/studies.md, 'Reading
u_mb off a ramp'; Fig. 9).

From the exported fields of the recorded ramps (`benchmarks/results/studies/pressure_ramp_narrow*`:
the narrow bed ramped 0 -> 25 mm/s, at 100 mm/s per s and at half that, with and without
adhesion), without rerunning them, for each member:

- the bubble-count onset (`analysis.bubbling_onset`: five frames in a row holding a bubble, in
  the bed with wall-touching ones, and central ones) at ε thresholds 0.65, 0.7, 0.75, 0.8;
- the ΔP onset as the paper reads it (`analysis.minimum_fluidization`: where ΔP, past u_mf,
  fluctuates about its own straight line beyond 1 % or 2 % of the plateau), and u_mf;
- beside them Abrahamsen & Geldart's (1980) correlation for the minimum bubbling velocity,
  u_mb = 2.07 exp(0.716 F) d_p ρ_g^0.06 / μ_g^0.347 (SI units; F the mass fraction below
  45 µm, 0 for Table 1's powder, truncated at 47.6 µm), with d_p the powder's surface-volume
  (Sauter) mean diameter.

Usage, from the repository root (seconds; it reads files only):

    python -m benchmarks.bubbling_onset
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks import common
from jaxbed import report
from jaxbed.analysis import minimum_fluidization
from jaxbed.scenes import Particles

NAME = "bubbling_onset"
STUDIES = ("pressure_ramp_narrow", "pressure_ramp_narrow_slow", "pressure_ramp_narrow_dry")
THRESHOLDS = (0.65, 0.7, 0.75, 0.8)
DP_FRACTIONS = (0.01, 0.02)  # ΔP fluctuations beyond this fraction of the plateau: bubbling
GAS_DENSITY, GAS_VISCOSITY = 0.7118, 25.04e-6  # Table 1 hot air (kg/m³, Pa s)


def sauter_diameter(p: Particles = Particles(count=1)) -> float:
    """d_32 = <d³>/<d²> of the truncated Gaussian (m), by quadrature."""
    d = np.linspace(p.min_diameter, p.max_diameter, 2001)
    w = np.exp(-0.5 * ((d - p.mean_diameter) / p.sd_diameter) ** 2)
    return float(np.trapezoid(w * d**3, d) / np.trapezoid(w * d**2, d))


def abrahamsen_geldart_u_mb(d_p: float, fines: float = 0.0, rho_g: float = GAS_DENSITY,
                            mu_g: float = GAS_VISCOSITY) -> float:
    """Abrahamsen & Geldart's (1980) minimum bubbling velocity (m/s), SI units."""
    return 2.07 * math.exp(0.716 * fines) * d_p * rho_g**0.06 / mu_g**0.347


def _members():
    """(study, member, fields path, plan entry) of every exported ramp member."""
    from jaxbed.study import read_plan

    for study in STUDIES:
        folder = common.RESULTS_DIR / "studies" / study
        if not folder.is_dir():
            continue
        plan = read_plan(folder)
        for member in plan["members"]:
            path = folder / f"{member['name']}_fields.npz"
            if path.exists():
                yield study, member, path


def _ramp_rate(fields) -> float:
    """dU/dt of the ramp (m/s²), from the series."""
    t, u = np.asarray(fields["series_time"]), np.asarray(fields["inlet_velocity"])
    rising = np.flatnonzero(np.diff(u) > 0)
    return float(np.polyfit(t[rising], u[rising], 1)[0])


def _figure(rows: list[dict], u_ag: float) -> None:
    """Onset against threshold per member, the ΔP onsets and Abrahamsen–Geldart beside them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for k, row in enumerate(rows):
        label = (f"{row['member']}: E = {row['youngs_modulus']:.3g} Pa, {row['adhesion']}, "
                 f"{row['ramp_rate_mm_s_per_s']:.0f} mm/s²")
        line, = ax.plot(THRESHOLDS, [row[f"u_bed_bubbles_{t}"] for t in THRESHOLDS], "o-",
                        label=label)
        for fraction, marker in zip(DP_FRACTIONS, ("^", "s")):
            ax.plot([0.83 + 0.01 * k], [row[f"u_dp_fluctuation_{fraction}"]], marker,
                    color=line.get_color(), mfc="none")
    ax.axhline(1e3 * u_ag, color="k", ls="--", lw=1, label="Abrahamsen–Geldart u_mb")
    ax.axhspan(7.5, 17.5, color="0.9", zorder=0, label="the paper's u_mb, 3.16e8 to 3.16e6 Pa")
    ax.set_xlabel("ε threshold of a bubble cell (bubble-count onset);  right: ΔP onset "
                  "(△ 1 %, □ 2 %)", fontsize=8)
    ax.set_ylabel("onset of bubbling (mm/s)")
    ax.legend(fontsize=7, loc="upper left")
    fig.savefig(common.RESULTS_DIR / f"{NAME}.png", dpi=120)
    plt.close(fig)


def main() -> None:
    d32 = sauter_diameter()
    u_ag = abrahamsen_geldart_u_mb(d32)
    u_ag_mean = abrahamsen_geldart_u_mb(Particles(count=1).mean_diameter)
    rows = []
    for study, member, path in _members():
        with np.load(path) as data:
            fields = dict(data)
        settings = member.get("settings", {})
        row = {"study": study, "member": member["name"],
               "youngs_modulus": settings.get("material.youngs_modulus"),
               "adhesion": settings.get("contact.adhesion", "constant"),
               "ramp_rate_mm_s_per_s": 1e3 * _ramp_rate(fields),
               "u_end_mm_s": 1e3 * float(fields["inlet_velocity"][-1])}
        for threshold in THRESHOLDS:
            ramp = report.measure_fields(path, 0.0, threshold=threshold)["ramp"]
            row[f"u_bed_bubbles_{threshold}"] = 1e3 * ramp["u_bed_bubbles"]
            row[f"u_bubbles_{threshold}"] = 1e3 * ramp["u_bubbles"]
        for fraction in DP_FRACTIONS:
            fit = minimum_fluidization(ramp["u"], ramp["pressure_drop"], ramp["weight_per_area"],
                                       threshold_fraction=fraction)
            row[f"u_dp_fluctuation_{fraction}"] = 1e3 * fit.u_bubbling
        row.update(u_mf_mm_s=1e3 * ramp["u_mf"],
                   plateau_over_weight=ramp["plateau"] / ramp["weight_per_area"],
                   u_mb_abrahamsen_geldart_mm_s=1e3 * u_ag)
        rows.append(row)
    columns = [("member", "member", "s"), ("adhesion", "adhesion", "s"),
               ("youngs_modulus", "E (Pa)", ".3g"), ("ramp_rate_mm_s_per_s", "dU/dt", ".0f"),
               *[(f"u_bed_bubbles_{t}", f"bed {t}", ".1f") for t in THRESHOLDS],
               *[(f"u_bubbles_{t}", f"central {t}", ".1f") for t in THRESHOLDS],
               *[(f"u_dp_fluctuation_{f}", f"ΔP {f:.0%}", ".1f") for f in DP_FRACTIONS],
               ("u_mf_mm_s", "u_mf", ".2f")]
    print("onsets of bubbling (mm/s): five frames in a row with a bubble (ε > threshold), in the\n"
          "bed (walls too) and central; ΔP fluctuating beyond 1 % and 2 % of its plateau; u_mf")
    print(common.format_table(rows, columns))
    print(f"Abrahamsen–Geldart u_mb = {1e3 * u_ag:.2f} mm/s (d_32 = {1e6 * d32:.2f} µm, F = 0; "
          f"{1e3 * u_ag_mean:.2f} mm/s at the mean diameter)")
    _figure(rows, u_ag)
    common.write_results(NAME, rows, {"studies": list(STUDIES), "thresholds": list(THRESHOLDS),
                                      "frames_in_a_row": 5, "dp_fluctuation_fractions": list(DP_FRACTIONS)},
                         {"abrahamsen_geldart": {"sauter_diameter_m": d32, "fines": 0.0,
                                                 "u_mb_m_s": u_ag, "u_mb_at_mean_m_s": u_ag_mean}})


if __name__ == "__main__":
    main()
