"""Scene configuration: defaults, built-in scenes, and validation before any work (DESIGN.md §9).

A config is the DEFAULTS below updated by a TOML file (a built-in scene under `dem/scenes/`
or a user file); unknown keys are rejected. A scene file may carry a `[quick]` table whose
keys override the scene when `--quick` is asked for (a small specimen for a few minutes).
Every bad value raises `common.config.ConfigError(field, value, allowed)`.

Units: mm, N, s, tonne (stress N/mm² = MPa, density t/mm³).
"""

from __future__ import annotations

import copy
from pathlib import Path

from common.config import ConfigError, check_choice, check_number, deep_merge, get, load_toml

SCENES_DIR = Path(__file__).resolve().parent / "scenes"

DEFAULTS: dict = {
    "title": "",
    "seed": 1,
    "scene": "biaxial",          # "biaxial" or "file" (generic scene from CSV/HDF5)
    "engine": "numba",           # "numba" (dem.engine) or "lammps" (docs/dem-lammps.md)
    "dim": 2,
    "material": {                # paper Table 1
        "E_n": 1.0e4,            # N/mm², Hertz contact modulus (eq. 4)
        "E_t": 1.0e2,            # N/mm, tangential spring (eq. 7)
        "D_n": 1.0e2,            # N s/mm, normal dashpot (eq. 4)
        "mu0": 0.8,              # static friction (eq. 6)
        "mu": 0.6,               # sliding friction (eq. 5)
        "damping": "paper",      # "paper": eq. (4) dashpot D_n; "restitution": LIGGGHTS/Tsuji
                                 # normal + tangential dashpots from the restitution below
        "restitution": 0.5,      # coefficient of restitution (damping = "restitution" only)
        "D_t": 0.0,              # N s/mm, optional tangential dashpot (paper law: none)
        "density": 2.65e-9,      # t/mm³ (quartz); scaled up for quasi-static runs
    },
    "membrane": {
        "E_m": 1.0e3,            # N/mm, tension-only chain spring (eq. 8)
        "gap_factor": 1.0,       # re-identify when a link opens > gap_factor x smallest diameter
    },
    "packing": {
        "kind": "hexagonal",     # hexagonal (2-d), fcc / hcp (3-d), inflation (poly, 2-d/3-d)
        "diameter": 1.0,         # mm, grain diameter (mono) or mean diameter (inflation)
        "nx": 20,                # lattice: grains per row
        "ny": 40,                # lattice: rows
        "nz": 4,                 # lattice 3-d: layers along e3
        "radius_jitter": 0.0,    # lattice: relative random radius perturbation (0 = exact)
        "n_particles": 800,      # inflation: number of grains
        "d_min": 0.5,            # inflation: smallest diameter of the drawn distribution, mm
        "d_max": 1.5,            # inflation: largest diameter, mm
        "target_coordination": 3.8,   # inflation: mean coordination c* to reach
        "growth_rate": 0.15,     # inflation: g in r <- r [1 + g max(0, c* - c_i)/c*]
        "initial_scale": 0.5,    # inflation: radii scaled by this at placement
        "max_cycles": 120,       # inflation: growth cycles before giving up
        "balance_tol": 0.02,     # inflation: unbalanced-force ratio for a relaxed cycle
    },
    "specimen": {
        "width": 0.0,            # mm; 0 = from the lattice (nx); required for inflation
        "height": 0.0,           # mm; 0 = from the lattice (ny); required for inflation
        "depth": 0.0,            # mm (3-d, e3 extent); 0 = from the lattice (nz)
        "thickness": 0.0,        # mm, 2-d out-of-plane h for stresses; 0 = mean diameter
        "plane_strain_walls": "smooth",  # 3-d e3 walls: "smooth" (no friction) or "rough"
        "platens": "rough",      # top/bottom platens: "rough" (the law's mu0, mu) or "smooth"
    },
    "loading": {
        "pressure": 20.0,        # N/mm², confining pressure p (and consolidation target)
        "strain_rate": 1.0e-4,   # 1/s, axial strain rate of the shearing stage
        "final_strain": 0.10,    # axial strain at which shearing stops
        "inertia_number": 2.0e-4,  # target I = eps_rate d sqrt(rho/p) for density scaling
        "mass_scaling": True,    # scale the density to reach inertia_number
        "max_inertia_number": 1.0e-3,  # a run whose I exceeds this is refused
        "consolidation_tol": 0.01,  # |sigma - p| / p at the end of consolidation
        "consolidation_rate": 2.5e-4,  # 1/s, platen servo speed limit (strain rate)
        "balance_tol": 0.005,    # unbalanced-force ratio ending the consolidation
        "max_consolidation_strain": 0.2,  # give up consolidating beyond this platen travel
        "dt_safety": 0.2,        # fraction of the critical time step
        "max_steps": 20_000_000,  # a run needing more steps is refused before it starts
    },
    "output": {
        "n_frames": 40,          # frames written during shearing (+ the consolidated state)
        "history_every": 200,    # steps between history samples
        "checkpoint_every": 20000,  # steps between checkpoints (0 = none)
        "checkpoint_every_s": 300.0,  # and at least every this many wall seconds (0 = none)
        "progress": True,
    },
    "lammps": {                  # engine = "lammps" only
        "single_mu": False,      # run mu0 != mu with LAMMPS' one mu = material.mu
        "ranks": 1,              # MPI ranks the workflow launches the engine on
        "membrane_every": 1,     # steps between membrane and pressure force updates
    },
    "file": {                    # scene = "file"
        "particles": "",         # CSV or HDF5 with x, y, (z), radius, v*, omega*, density
        "walls": "",             # optional CSV: point, normal, velocity, kind per row
        "duration": 0.0,         # s of simulated time
        "dt": 0.0,               # s; 0 = stable_time_step
        "gravity": [0.0, 0.0, 0.0],
        "n_frames": 20,
        "thickness": 0.0,        # 2-d out-of-plane h; 0 = mean diameter
    },
}


def builtin_scenes() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_config(scene_or_path: str | Path, quick: bool = False) -> dict:
    """Defaults + scene (built-in name or TOML path) [+ its `quick` table], validated."""
    name = str(scene_or_path)
    path = SCENES_DIR / f"{name}.toml" if name in builtin_scenes() else Path(name)
    if not path.is_file():
        raise ConfigError("scene", name, "a built-in scene (" + ", ".join(builtin_scenes())
                          + ") or an existing TOML file")
    user = load_toml(path)
    quick_over = user.pop("quick", {})
    cfg = deep_merge(DEFAULTS, user)
    if quick:
        cfg = deep_merge(cfg, quick_over, "quick.") if quick_over else cfg
    cfg["_source"] = str(path.resolve())
    cfg["_quick"] = bool(quick)
    base = path.resolve().parent
    for key in ("particles", "walls"):  # relative data files are relative to the TOML file
        val = cfg["file"][key]
        if val and not Path(val).is_absolute():
            cfg["file"][key] = str(base / val)
    validate(cfg)
    return cfg


def from_dict(user: dict) -> dict:
    """Defaults + a dict (Python API and tests), validated."""
    cfg = deep_merge(DEFAULTS, user)
    validate(cfg)
    return cfg


def validate(cfg: dict) -> dict:
    """Raise ConfigError on the first invalid field; return cfg unchanged otherwise."""
    check_number(cfg, "seed", lo=0, integer=True)
    scene = check_choice(cfg, "scene", ["biaxial", "file"])
    dim = check_choice(cfg, "dim", [2, 3])
    check_number(cfg, "material.E_n", lo=0.0, lo_open=True)
    check_number(cfg, "material.E_t", lo=0.0)
    check_number(cfg, "material.D_n", lo=0.0)
    mu = check_number(cfg, "material.mu", lo=0.0)
    check_number(cfg, "material.mu0", lo=mu)   # static >= sliding friction (eq. 6)
    check_choice(cfg, "material.damping", ["paper", "restitution"])
    check_number(cfg, "material.restitution", lo=0.0, lo_open=True, hi=1.0)
    check_number(cfg, "material.D_t", lo=0.0)
    check_number(cfg, "material.density", lo=0.0, lo_open=True)
    if check_choice(cfg, "engine", ["numba", "lammps"]) == "lammps":
        from dem.lammps_engine import check_representable

        check_choice(cfg, "lammps.single_mu", [False, True])
        check_number(cfg, "lammps.ranks", lo=1, integer=True)
        check_number(cfg, "lammps.membrane_every", lo=1, hi=1000, integer=True)
        check_representable(cfg)
    if scene == "file":
        _validate_file_scene(cfg, dim)
        return cfg
    check_number(cfg, "membrane.E_m", lo=0.0, lo_open=True)
    check_number(cfg, "membrane.gap_factor", lo=0.0, lo_open=True)
    kinds = ["hexagonal", "inflation"] if dim == 2 else ["fcc", "hcp", "inflation"]
    kind = check_choice(cfg, "packing.kind", kinds)
    check_number(cfg, "packing.diameter", lo=0.0, lo_open=True)
    if kind == "inflation":
        check_number(cfg, "packing.n_particles", lo=1, integer=True)
        if get(cfg, "packing.n_particles") < 8:
            raise ConfigError("packing.n_particles", cfg["packing"]["n_particles"],
                              "an integer in [8, inf) (a specimen needs grains)")
        dmin = check_number(cfg, "packing.d_min", lo=0.0, lo_open=True)
        check_number(cfg, "packing.d_max", lo=dmin)
        lo_c, hi_c = (2.0, 6.0) if dim == 2 else (3.0, 12.0)
        check_number(cfg, "packing.target_coordination", lo=lo_c, hi=hi_c)
        check_number(cfg, "packing.growth_rate", lo=0.0, lo_open=True, hi=1.0)
        check_number(cfg, "packing.initial_scale", lo=0.05, hi=1.0)
        check_number(cfg, "packing.max_cycles", lo=1, integer=True)
        check_number(cfg, "packing.balance_tol", lo=0.0, lo_open=True, hi=0.5)
        for ax in ("width", "height") + (("depth",) if dim == 3 else ()):
            val = check_number(cfg, f"specimen.{ax}", lo=0.0, lo_open=True)
            if val < 4 * get(cfg, "packing.d_max"):
                raise ConfigError(f"specimen.{ax}", val,
                                  f"a length >= 4 d_max = {4 * cfg['packing']['d_max']} mm")
    else:
        check_number(cfg, "packing.nx", lo=2, integer=True)
        check_number(cfg, "packing.ny", lo=2, integer=True)
        if dim == 3:
            check_number(cfg, "packing.nz", lo=1, integer=True)
        check_number(cfg, "packing.radius_jitter", lo=0.0, hi=0.1)
        for ax in ("width", "height", "depth"):
            if check_number(cfg, f"specimen.{ax}", lo=0.0) != 0.0:
                raise ConfigError(f"specimen.{ax}", cfg["specimen"][ax],
                                  "0 (lattice specimens take their size from nx, ny, nz)")
    check_number(cfg, "specimen.thickness", lo=0.0)
    check_choice(cfg, "specimen.plane_strain_walls", ["smooth", "rough"])
    check_choice(cfg, "specimen.platens", ["rough", "smooth"])
    check_number(cfg, "loading.pressure", lo=0.0, lo_open=True)
    check_number(cfg, "loading.strain_rate", lo=0.0, lo_open=True)
    check_number(cfg, "loading.final_strain", lo=0.0, lo_open=True, hi=0.5)
    check_choice(cfg, "loading.mass_scaling", [True, False])
    imax = check_number(cfg, "loading.max_inertia_number", lo=0.0, lo_open=True, hi=1.0)
    check_number(cfg, "loading.inertia_number", lo=0.0, lo_open=True, hi=imax)
    check_number(cfg, "loading.consolidation_tol", lo=1e-4, hi=0.2)
    check_number(cfg, "loading.consolidation_rate", lo=0.0, lo_open=True)
    check_number(cfg, "loading.balance_tol", lo=0.0, lo_open=True, hi=0.5)
    check_number(cfg, "loading.max_consolidation_strain", lo=0.0, lo_open=True, hi=0.5)
    check_number(cfg, "loading.dt_safety", lo=0.0, lo_open=True, hi=1.0)
    check_number(cfg, "loading.max_steps", lo=1, integer=True)
    _validate_output(cfg)
    return cfg


def _validate_output(cfg: dict) -> None:
    check_number(cfg, "output.n_frames", lo=1, hi=100000, integer=True)
    check_number(cfg, "output.history_every", lo=1, integer=True)
    check_number(cfg, "output.checkpoint_every", lo=0, integer=True)
    check_number(cfg, "output.checkpoint_every_s", lo=0.0)
    check_choice(cfg, "output.progress", [True, False])


def _validate_file_scene(cfg: dict, dim: int) -> None:
    for key in ("particles", "walls"):
        val = get(cfg, f"file.{key}")
        if not isinstance(val, str):
            raise ConfigError(f"file.{key}", val, "a path string")
    p = Path(cfg["file"]["particles"])
    if not cfg["file"]["particles"] or not p.is_file():
        raise ConfigError("file.particles", cfg["file"]["particles"],
                          "an existing .csv or .h5 file")
    if p.suffix.lower() not in (".csv", ".h5", ".hdf5"):
        raise ConfigError("file.particles", str(p), "a .csv, .h5 or .hdf5 file")
    w = cfg["file"]["walls"]
    if w and not Path(w).is_file():
        raise ConfigError("file.walls", w, "an existing .csv file or empty")
    check_number(cfg, "file.duration", lo=0.0, lo_open=True)
    check_number(cfg, "file.dt", lo=0.0)
    check_number(cfg, "file.n_frames", lo=1, hi=100000, integer=True)
    check_number(cfg, "file.thickness", lo=0.0)
    g = cfg["file"]["gravity"]
    if (not isinstance(g, list) or len(g) not in (dim, 3)
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in g)):
        raise ConfigError("file.gravity", g, f"a list of {dim} numbers (mm/s²)")
    _validate_output(cfg)


def public(cfg: dict) -> dict:
    """The config without private bookkeeping keys (what is stored in dem.h5)."""
    return {k: copy.deepcopy(v) for k, v in cfg.items() if not k.startswith("_")}
