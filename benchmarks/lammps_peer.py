"""LAMMPS as the CPU peer of jaxbed's DEM: the same physics, timed by LAMMPS (issue 3, item 11).

`run_lammps` runs jaxbed's full particle model (docs/model.md §1–§6) in LAMMPS, SI units, on the
same box: periodic in x, granular walls at y = 0, Ly and z = 0, Lz. It writes the input and a
data file to a temporary folder, runs `mpirun -np R lmp` (the `lammps[mpi]` wheel; the plain
`lammps` wheel lacks libmpi, docs/facts.md) and parses LAMMPS's own loop time, which excludes setup.

How each piece of the model maps onto LAMMPS 2025.7 (`pair_style granular`, `fix wall/gran`):
- §3 normal: `hertz/material E e ν` + `damping coeff_restitution`. LAMMPS's damping is
  η_n = α_L √(m* F_el/δ) = α_L √(m* K_n) δ^{1/4}, jaxbed's form, with
  α_L = √5 (−ln e)/√(π² + ln² e). That closed form equals jaxbed's tabulated α(e) to the table's
  precision, so `_lammps_restitution` passes the e whose α_L is `material.damping_constant()` (an
  explicit `alpha` works too). `damping tsuji` is not used: its polynomial fit gives e = 0.891 for
  a requested 0.85 (docs/facts.md). LAMMPS does not clip f_n at zero either (no `limit_damping`).
- §4 constant adhesion F_a = 2π r* Δγ while δ > 0: LAMMPS refuses its cohesive normal models with
  these dampings, so it is a `lepton/sphere` term overlaid with `pair_style hybrid/overlay`, with
  energy F_a (r − r_i − r_j) for r < r_i + r_j (force −F_a along r, i.e. attractive); against the
  walls (r* = r_i) it is a `fix addforce` with per-atom variables. Lepton's /omp variant fails
  when the expression names a variable, and `pair granular` has no OpenMP variant (docs/facts.md), so
  ranks are MPI ranks and OMP_NUM_THREADS=1.
- §5 tangential: `tangential mindlin NULL x_γt μ_f`: k_t = 8 G* a (NULL: Mindlin's no-slip
  stiffness from E, ν), the spring a displacement kept over the contact's life, the Coulomb limit
  μ_f |f_n| with the Hertz–Tsuji f_n only (the adhesion lives in another pair style). LAMMPS's
  tangential damping is x_γt η_n; x_γt = √(6 G*/E*) makes it jaxbed's α √(m* k_t)
  (√(3(1−ν)/(2−ν)) = 1.097 for ν = 0.33, the same for the walls). Known differences from §5:
  on slip LAMMPS resets ξ ← −(f_t + η_t v_t)/k_t, the reset §5 warns against, and it does not
  apply the twist rotation ω_c of step 1 (it projects ξ onto the contact plane, keeping its
  length); its pair torques use the lever arm r_i − δ/2 instead of r_i (walls: r_i).
  `rolling none`, `twisting none`.
- §6: `fix nve/sphere` (velocity Verlet, I = 2/5 m r²), `fix gravity`, walls of infinite mass
  with r* = r_i and the particle's E, ν (LAMMPS's `wall` mixing; the parity tests verify K_n).
The domain is split among ranks along y only (`processors 1 * 1`): a bed fills the bottom of the
tall box, so LAMMPS's default split along z would leave one rank with every particle.

- §4 JKR: `jkr E 0 ν Δγ/2` with `damping viscoelastic` (η_n0 = 0: undamped; LAMMPS refuses
  its cohesive laws with the Tsuji-form dampings) and no friction. LAMMPS's γ is the surface
  energy per surface, so its √(16πγE*a³) is jaxbed's √(8πΔγE*a³); it also makes a contact at
  δ = 0 and holds it to −δ_c.

`tests/test_lammps_parity.py` verifies the mapping (it skips where LAMMPS is not installed):
static pair and wall forces against `jaxbed.materials` (to 1e-9), head-on restitution = e, and
pair and wall impacts against `jaxbed.collision` at the same Δt (to 1e-9; oblique only where the
slip resets cannot differ). `--n 4400 --steps 2000` times a packed bed on 1 and 2 ranks, with and
without adhesion.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np

if __package__ in (None, ""):  # run as a script: the repository root holds jaxbed
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from jaxbed import materials, particles  # noqa: E402
from jaxbed.materials import GRAVITY, Material  # noqa: E402
from jaxbed.config import DEFAULT_SKIN  # noqa: E402

TABLE1_BOX = (0.36e-3, 3.6e-3, 9e-3)  # m, docs/model.md §1
SKIN = DEFAULT_SKIN  # neighbour skin (m): that of jaxbed's pair slots
LOG_TAIL_LINES = 40

_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_VERSION = re.compile(r"LAMMPS \((.+?)\)")
_CPU_USE = re.compile(r"([0-9.]+)% CPU use")


def _lammps_restitution(material: Material) -> float:
    """The e for LAMMPS's `coeff_restitution`: α_L = √5 (−ln e)/√(π² + ln² e) is jaxbed's α (§3)."""
    alpha = float(material.damping_constant())
    if not 0.0 <= alpha < math.sqrt(5.0):
        raise ValueError(f"material damping constant α = {alpha}: "
                         "LAMMPS's coeff_restitution needs 0 <= α < √5")
    return math.exp(-alpha * math.pi / math.sqrt(5.0 - alpha * alpha))


def _tangential_damping_ratio(material: Material) -> float:
    """x_γt = η_t/η_n = √(k_t/(K_n √δ)) = √(6 G*/E*), which makes η_t = α √(m* k_t) (§5)."""
    c = materials.pair_constants(material, 1.0, 1.0)
    return math.sqrt(6.0 * float(c.g_eff) / float(c.e_eff))


def _linear_model(material: Material, friction: bool) -> str:
    """The linear law of §3 as LAMMPS' `hooke` with `coeff_restitution` damping, whose η_n is
    jaxbed's α √(m* k_n) with α = 2ζ(e), and `linear_history` with jaxbed's k_t = (4 G*/E*) k_n
    and x_γt = η_t/η_n = √(k_t/k_n), which makes η_t = α √(m* k_t) (§5)."""
    c = materials.pair_constants(material, 1.0, 1.0)
    k_n = float(material.stiffness)
    k_t = 4.0 * float(c.g_eff) / float(c.e_eff) * k_n
    tangential = (f"tangential linear_history {k_t!r} {math.sqrt(k_t / k_n)!r} "
                  f"{float(material.friction)!r}" if friction
                  else "tangential linear_nohistory 0.0 0.0")
    return (f"hooke {k_n!r} {float(material.restitution)!r} damping coeff_restitution "
            f"{tangential} rolling none twisting none")


def _granular_model(material: Material, friction: bool, jkr: bool = False,
                    linear: bool = False) -> str:
    """The `pair granular` / `fix wall/gran granular` model words for §3 and §5; `jkr`: the JKR
    normal law of §4 without damping and without friction (LAMMPS refuses its cohesive laws with
    the Tsuji-form damping; its surface energy γ is Δγ/2); `linear`: the linear law of §3."""
    if linear:
        return _linear_model(material, friction)
    if jkr:
        return (f"jkr {float(material.youngs_modulus)!r} 0.0 {float(material.poisson_ratio)!r} "
                f"{0.5 * float(material.work_of_adhesion)!r} damping viscoelastic "
                "tangential linear_nohistory 0.0 0.0 rolling none twisting none")
    e = _lammps_restitution(material)
    normal = f"hertz/material {float(material.youngs_modulus)!r} {e!r} {float(material.poisson_ratio)!r}"
    if friction:
        tangential = (f"tangential mindlin NULL {_tangential_damping_ratio(material)!r} "
                      f"{float(material.friction)!r}")
    else:
        tangential = "tangential linear_nohistory 0.0 0.0"
    return f"{normal} damping coeff_restitution {tangential} rolling none twisting none"


def _adhesion_energy(material: Material) -> str:
    """Lepton energy of the constant adhesion −2π r* Δγ along r while r < r_i + r_j (§4), J.

    2πΔγ is a number: Lepton in LAMMPS knows no `pi` and silently reads an unknown name as 0.
    """
    two_pi_dg = 2.0 * math.pi * float(material.work_of_adhesion)
    return f"{two_pi_dg!r}*radi*radj/(radi+radj)*(r-radi-radj)*step(radi+radj-r)"


def _model_commands(material, box, max_radius, adhesion, friction, gravity, dt,
                    jkr: bool = False, linear: bool = False) -> list[str]:
    """Pair styles, walls, gravity and integrator of jaxbed's full model (§3–§6); `jkr`: the
    undamped JKR law of §4 instead of §3 and the constant adhesion; `linear`: the linear normal
    law of §3 instead of Hertz–Tsuji."""
    lx, ly, lz = (float(b) for b in box)
    model = _granular_model(material, friction, jkr, linear)
    adhesion = adhesion and not jkr
    cut = 2.0 * float(max_radius)
    lines = []
    if adhesion:
        lines += [f"pair_style hybrid/overlay granular lepton/sphere {cut!r}",
                  f"pair_coeff * * granular {model}",
                  f'pair_coeff * * lepton/sphere "{_adhesion_energy(material)}" {cut!r}']
    else:
        lines += ["pair_style granular", f"pair_coeff * * {model}"]
    lines += [f"fix walls_y all wall/gran granular {model} yplane 0.0 {ly!r}",
              f"fix walls_z all wall/gran granular {model} zplane 0.0 {lz!r}"]
    if adhesion:
        f_a = f"2*PI*{float(material.work_of_adhesion)!r}*radius"  # r* = r_i against a wall (§2)
        lines += [f'variable adh_y atom "{f_a}*((y>({ly!r}-radius))-(y<radius))"',
                  f'variable adh_z atom "{f_a}*((z>({lz!r}-radius))-(z<radius))"',
                  "fix walls_adhesion all addforce 0.0 v_adh_y v_adh_z"]
    if gravity:
        lines.append(f"fix gravity all gravity {GRAVITY!r} vector 0 0 -1")
    lines += ["fix integrate all nve/sphere", f"timestep {dt!r}"]
    return lines


def _write_data(path, positions, radii, box, density, velocities=None) -> None:
    lx, ly, lz = box
    n = len(radii)
    ids = np.arange(1, n + 1)
    atoms = np.column_stack([ids, np.ones(n), 2.0 * radii, np.full(n, density), positions])
    with open(path, "w") as f:
        f.write(f"jaxbed lammps_peer\n\n{n} atoms\n1 atom types\n\n"
                f"0.0 {lx!r} xlo xhi\n0.0 {ly!r} ylo yhi\n0.0 {lz!r} zlo zhi\n\nAtoms # sphere\n\n")
        np.savetxt(f, atoms, fmt=["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.17g"])
        if velocities is not None:
            f.write("\nVelocities\n\n")
            np.savetxt(f, np.column_stack([ids, velocities, np.zeros((n, 3))]),
                       fmt=["%d"] + ["%.17g"] * 6)


def _validate(positions, radii, box, steps, dt, ranks):
    positions = np.array(positions, dtype=float)  # a copy: x is wrapped below
    radii = np.asarray(radii, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions has shape {positions.shape}: must be (N, 3), metres")
    if radii.shape != (positions.shape[0],):
        raise ValueError(f"radii has shape {radii.shape}: must be (N,) = ({positions.shape[0]},)")
    if not np.all(radii > 0):
        raise ValueError("radii must all be > 0 m")
    box = tuple(float(b) for b in box)
    if len(box) != 3 or min(box) <= 0:
        raise ValueError(f"box = {box}: must be three lengths (lx, ly, lz) > 0 m")
    positions[:, 0] %= box[0]
    if np.any(positions[:, 1:] < 0) or np.any(positions[:, 1:] >= np.asarray(box[1:])):
        raise ValueError("positions: y and z must lie inside the box, 0 <= y < ly, 0 <= z < lz")
    if int(steps) != steps or steps < 0:
        raise ValueError(f"steps = {steps}: must be an integer >= 0")
    if not dt > 0:
        raise ValueError(f"dt = {dt}: must be > 0 s")
    if int(ranks) != ranks or ranks < 1:
        raise ValueError(f"ranks = {ranks}: must be an integer >= 1")
    return positions, radii, box


def _mpirun_command(ranks: int) -> list[str]:
    """`mpirun -np R lmp` from this Python's environment; Open MPI also needs root/oversubscribe flags."""
    bindir = pathlib.Path(sys.executable).parent
    mpirun = shutil.which("mpirun", path=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    lmp = shutil.which("lmp", path=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    if mpirun is None or lmp is None:
        raise RuntimeError('mpirun or lmp not found: pip install "lammps[mpi]" (the bench extra)')
    cmd = [mpirun, "-np", str(ranks)]
    version = subprocess.run([mpirun, "--version"], capture_output=True, text=True).stdout
    if "Open MPI" in version:
        cmd += ["--oversubscribe"] + (["--allow-run-as-root"] if os.geteuid() == 0 else [])
    return cmd + [lmp]


def _run_script(commands: list[str], data: dict, ranks: int, timeout: float | None = None,
                read: str | None = None):
    """Write the data file and input, run LAMMPS on `ranks` MPI ranks.

    Returns (log text, seconds of the whole mpirun, text of the file `read` the input wrote or None).
    """
    with tempfile.TemporaryDirectory(prefix="lammps_peer_") as tmp:
        tmp = pathlib.Path(tmp)
        _write_data(tmp / "data.lmp", **data)
        (tmp / "in.lmp").write_text("\n".join(commands) + "\n")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        cmd = _mpirun_command(ranks) + ["-in", "in.lmp", "-log", "log.lammps", "-screen", "none"]
        start = time.perf_counter()
        proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout)
        seconds = time.perf_counter() - start
        log = (tmp / "log.lammps").read_text() if (tmp / "log.lammps").exists() else ""
        extra = (tmp / read).read_text() if read and (tmp / read).exists() else None
    if proc.returncode != 0 or "ERROR" in log:
        tail = "\n".join((log + proc.stdout + proc.stderr).splitlines()[-LOG_TAIL_LINES:])
        raise RuntimeError(f"LAMMPS failed (exit {proc.returncode}):\n{tail}")
    return log, seconds, extra


def _header(skin: float = SKIN) -> list[str]:
    """Units, atoms, box (periodic x; y, z walled), domain split along y only, neighbour lists."""
    return ["units si", "atom_style sphere", "atom_modify map array", "boundary p f f",
            "processors 1 * 1", "comm_modify vel yes", "read_data data.lmp",
            f"neighbor {float(skin)!r} bin", "neigh_modify delay 0 every 1 check yes"]


def run_lammps(positions, radii, box, material: Material = Material(), steps: int = 1000,
               dt: float = 1e-7, ranks: int = 2, adhesion: bool = True, friction: bool = True,
               gravity: bool = True, velocities=None, skin: float = SKIN, count_contacts: bool = True,
               timeout: float | None = None) -> dict:
    """Run `steps` steps of jaxbed's full DEM model (§1–§6) in LAMMPS and time them.

    positions (N, 3) m (x is wrapped into [0, lx); y, z must lie inside the box), radii (N,) m,
    box (lx, ly, lz) m, dt s, velocities (N, 3) m/s (default 0), skin m; `timeout` (s) bounds the
    whole mpirun. Returns wall_s (LAMMPS's loop time, setup excluded), ns_per_particle_step,
    n_contacts (particle–particle contacts after the last step, if `count_contacts`), n_atoms,
    steps, ranks, cpu_use_percent (LAMMPS's CPU time over its loop time per rank: well below 100
    on a loaded machine), cpu_ns_per_particle_step (ns_per_particle_step × cpu_use_percent/100:
    CPU time per rank, an estimate of the quiet-machine figure; MPI ranks that wait by spinning
    count as busy), lammps_version, process_s (the whole mpirun, startup included), log_tail.
    """
    positions, radii, box = _validate(positions, radii, box, steps, dt, ranks)
    commands = _header(skin) + _model_commands(material, box, radii.max(), adhesion, friction, gravity, dt)
    if count_contacts:
        commands += ["compute contacts all contact/atom", "compute n_contacts all reduce sum c_contacts",
                     "thermo_style custom step atoms c_n_contacts"]
    else:
        commands.append("thermo_style custom step atoms")
    commands += [f"thermo {max(int(steps), 1)}", "thermo_modify lost error", f"run {int(steps)}"]
    data = dict(positions=positions, radii=radii, box=box, density=float(material.density),
                velocities=velocities)
    log, seconds, _ = _run_script(commands, data, ranks, timeout)
    loop = _LOOP.search(log)
    if loop is None:
        tail = "\n".join(log.splitlines()[-LOG_TAIL_LINES:])
        raise RuntimeError(f"no 'Loop time' line in the LAMMPS log:\n{tail}")
    wall, procs, done, atoms = float(loop[1]), int(loop[2]), int(loop[3]), int(loop[4])
    n_contacts = None
    if count_contacts:
        thermo = log[:loop.start()].rstrip().splitlines()[-1].split()
        n_contacts = int(round(float(thermo[2]) / 2))  # contact/atom counts each contact twice
    version, cpu = _VERSION.search(log), _CPU_USE.search(log, loop.end())
    ns = 1e9 * wall / max(done * atoms, 1)
    cpu_use = float(cpu[1]) if cpu else None
    return dict(wall_s=wall, ns_per_particle_step=ns, n_contacts=n_contacts, n_atoms=atoms, steps=done,
                ranks=procs, cpu_use_percent=cpu_use,
                cpu_ns_per_particle_step=None if cpu_use is None else ns * cpu_use / 100.0,
                lammps_version=version[1] if version else None, process_s=seconds,
                log_tail="\n".join(log.splitlines()[-LOG_TAIL_LINES:]))


def final_atoms(material, positions, radii, box, fields, *, velocities=None, steps=0, dt=1e-9,
                 adhesion=False, jkr=False, linear=False) -> np.ndarray:
    """Per-atom `fields` (LAMMPS dump names) after `steps` steps without gravity, (N, len(fields));
    `jkr`: the undamped, frictionless JKR law; `linear`: the linear law (`_granular_model`)."""
    cmds = _header() + _model_commands(
        material, box, radii.max(), adhesion, friction=not jkr, gravity=False, dt=dt, jkr=jkr,
        linear=linear)
    cmds += [f"run {steps}",
             f"write_dump all custom final.dump id {' '.join(fields)} modify sort id format float %.17e"]
    data = dict(positions=positions, radii=radii, box=box, density=float(material.density),
                velocities=velocities)
    _, _, dump = _run_script(cmds, data, 1, read="final.dump")
    rows = dump.split("ITEM: ATOMS")[1].splitlines()[1:]
    return np.array([[float(v) for v in row.split()[1:]] for row in rows])


def packed_bed(n: int = 4400, box=TABLE1_BOX, seed: int = 0, fill_fraction: float = 0.6):
    """A random dense packing of n Table 1 particles (§1) from the floor of `box`
    (`particles.random_packing`). Returns (positions (N, 3), radii (N,)), m."""
    radii = 0.5 * np.asarray(particles.truncated_gaussian_diameters(jax.random.PRNGKey(seed), n))
    return particles.random_packing(radii, box, fill_fraction, seed=seed), radii


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=4400, help="particles in the packed bed")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--dt", type=float, default=1e-7, help="s")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--adhesion", choices=["on", "off", "both"], default="both")
    p.add_argument("--repeats", type=int, default=1, help="runs per setting; the fastest is shown")
    args = p.parse_args(argv)
    positions, radii = packed_bed(args.n)
    print(f"packed bed: N = {len(radii)}, top z = {positions[:, 2].max() * 1e3:.2f} mm, "
          f"box {TABLE1_BOX} m, {args.steps} steps of {args.dt} s")
    for adh in {"on": [True], "off": [False], "both": [False, True]}[args.adhesion]:
        for ranks in args.ranks:
            load = os.getloadavg()[0]
            out = min((run_lammps(positions, radii, TABLE1_BOX, steps=args.steps, dt=args.dt, ranks=ranks,
                                  adhesion=adh) for _ in range(args.repeats)),
                      key=lambda o: o["wall_s"])
            print(f"adhesion {'on ' if adh else 'off'} ranks {ranks}: "
                  f"{out['ns_per_particle_step']:.0f} ns/particle-step, "
                  f"{out['cpu_ns_per_particle_step']:.0f} CPU-ns/particle-step per rank "
                  f"(loop {out['wall_s']:.2f} s, {out['n_contacts']} contacts at the end, "
                  f"LAMMPS CPU use {out['cpu_use_percent']}%, load average before {load:.2f}, "
                  f"LAMMPS {out['lammps_version']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
