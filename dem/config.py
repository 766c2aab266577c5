"""Scene configuration: defaults, built-in scenes, and validation before any work (docs/design.md §9).

A config is the DEFAULTS below updated by a TOML file (a built-in scene under `dem/scenes/`
or a user file); unknown keys are rejected. A scene file may carry a `[quick]` table whose
keys override the scene when `--quick` is asked for (a small specimen for a few minutes).
Every bad value raises `common.config.ConfigError(field, value, allowed)`.

Units: mm, N, s, tonne (stress N/mm² = MPa, density t/mm³).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

from common.config import ConfigError, deep_merge, get, load_toml
from common.schema import Param, Schema

SCENES_DIR = Path(__file__).resolve().parent / "scenes"

P = Param
SCHEMA = Schema("dem", [
    P("title", "", help="free text shown in logs and dem.h5"),
    P("seed", 1, lo=0, integer=True, help="drives every random choice (packing, jitter)"),
    P("scene", "biaxial", choices=("biaxial", "file"),
      help="the built-in biaxial test, or a generic scene read from files (`[file]`)"),
    P("engine", "numba", choices=("numba", "lammps"),
      help="the DEM engine: \"numba\" (dem/engine.py) or \"lammps\" (docs/dem-lammps.md; "
           "also under `mpirun -n N`)"),
    P("dim", 2, choices=(2, 3), help="2-d discs (plane strain) or 3-d spheres"),
    # paper Table 1
    P("material.E_n", 1.0e4, "N/mm²", "Hertz contact modulus (eq. 4)", lo=0.0, lo_open=True),
    P("material.E_t", 1.0e2, "N/mm", "tangential spring (eq. 7)", lo=0.0),
    P("material.D_n", 1.0e2, "N s/mm", "normal dashpot (eq. 4; damping = \"paper\")", lo=0.0),
    P("material.mu0", 0.8, "", "static friction coefficient (eq. 6)", lo=0.0,
      allowed="number in [mu, inf)"),
    P("material.mu", 0.6, "", "sliding friction coefficient (eq. 5)", lo=0.0),
    P("material.damping", "paper", choices=("paper", "restitution"),
      help="\"paper\": the eq. (4) dashpot D_n; \"restitution\": LIGGGHTS/Tsuji normal and "
           "tangential dashpots from `restitution`"),
    P("material.restitution", 0.5, "", "coefficient of restitution (damping = "
      "\"restitution\" only)", lo=0.0, lo_open=True, hi=1.0),
    P("material.D_t", 0.0, "N s/mm", "optional tangential dashpot (the paper's law has none)",
      lo=0.0),
    P("material.density", 2.65e-9, "t/mm³", "grain density (quartz); scaled up for "
      "quasi-static runs (`loading.mass_scaling`)", lo=0.0, lo_open=True),
    P("membrane.E_m", 1.0e3, "N/mm", "tension-only chain spring (eq. 8)", lo=0.0,
      lo_open=True),
    P("membrane.gap_factor", 1.0, "", "re-identify the chain when a link opens wider than "
      "gap_factor x the smallest diameter", lo=0.0, lo_open=True),
    P("packing.kind", "hexagonal", choices=("hexagonal", "fcc", "hcp", "inflation"),
      allowed="2-d: \"hexagonal\", \"inflation\"; 3-d: \"fcc\", \"hcp\", \"inflation\"",
      help="lattice packing, or a polydisperse packing grown by radius inflation"),
    P("packing.diameter", 1.0, "mm", "grain diameter (lattice) or mean diameter (inflation)",
      lo=0.0, lo_open=True),
    P("packing.nx", 20, "", "lattice: grains per row", lo=2, integer=True),
    P("packing.ny", 40, "", "lattice: rows", lo=2, integer=True),
    P("packing.nz", 4, "", "lattice, 3-d: layers along e3", lo=1, integer=True),
    P("packing.radius_jitter", 0.0, "", "lattice: relative random radius perturbation "
      "(0 = exact lattice)", lo=0.0, hi=0.1),
    P("packing.n_particles", 800, "", "inflation: number of grains", lo=1, integer=True,
      allowed="integer in [8, inf)"),
    P("packing.d_min", 0.5, "mm", "inflation: smallest diameter of the drawn distribution",
      lo=0.0, lo_open=True),
    P("packing.d_max", 1.5, "mm", "inflation: largest diameter", allowed="number in "
      "[d_min, inf)"),
    P("packing.target_coordination", 3.8, "", "inflation: mean coordination c* to reach",
      allowed="2-d: [2.0, 6.0]; 3-d: [3.0, 12.0]"),
    P("packing.growth_rate", 0.15, "", "inflation: g in r <- r [1 + g max(0, c* - c_i)/c*]",
      lo=0.0, lo_open=True, hi=1.0),
    P("packing.initial_scale", 0.5, "", "inflation: radii scaled by this at placement",
      lo=0.05, hi=1.0),
    P("packing.max_cycles", 120, "", "inflation: growth cycles before giving up", lo=1,
      integer=True),
    P("packing.balance_tol", 0.02, "", "inflation: unbalanced-force ratio of a relaxed cycle",
      lo=0.0, lo_open=True, hi=0.5),
    P("specimen.width", 0.0, "mm", "specimen width; 0 = from the lattice (nx)",
      allowed="lattice: 0; inflation: >= 4 d_max"),
    P("specimen.height", 0.0, "mm", "specimen height; 0 = from the lattice (ny)",
      allowed="lattice: 0; inflation: >= 4 d_max"),
    P("specimen.depth", 0.0, "mm", "3-d extent along e3; 0 = from the lattice (nz)",
      allowed="lattice: 0; inflation (3-d): >= 4 d_max"),
    P("specimen.thickness", 0.0, "mm", "2-d out-of-plane thickness h of the stresses; "
      "0 = the mean diameter", lo=0.0),
    P("specimen.plane_strain_walls", "smooth", choices=("smooth", "rough"),
      help="3-d: friction of the two e3 walls"),
    P("specimen.platens", "rough", choices=("rough", "smooth"),
      help="top/bottom platens: \"rough\" (the contact law's mu0, mu) or \"smooth\""),
    P("loading.pressure", 20.0, "N/mm²", "confining pressure p (and consolidation target)",
      lo=0.0, lo_open=True),
    P("loading.strain_rate", 1.0e-4, "1/s", "axial strain rate of the shearing stage",
      lo=0.0, lo_open=True),
    P("loading.final_strain", 0.10, "", "axial strain at which shearing stops", lo=0.0,
      lo_open=True, hi=0.5),
    P("loading.inertia_number", 2.0e-4, "", "target I = strain rate x d sqrt(rho/p) of the "
      "density scaling", lo=0.0, lo_open=True, allowed="number in (0.0, max_inertia_number]"),
    P("loading.mass_scaling", True, help="scale the density to reach `inertia_number`"),
    P("loading.max_inertia_number", 1.0e-3, "", "a run whose I exceeds this is refused",
      lo=0.0, lo_open=True, hi=1.0),
    P("loading.consolidation_tol", 0.01, "", "|sigma - p| / p at the end of consolidation",
      lo=1e-4, hi=0.2),
    P("loading.consolidation_rate", 2.5e-4, "1/s", "platen servo speed limit (as a strain "
      "rate)", lo=0.0, lo_open=True),
    P("loading.balance_tol", 0.005, "", "unbalanced-force ratio ending the consolidation",
      lo=0.0, lo_open=True, hi=0.5),
    P("loading.max_consolidation_strain", 0.2, "", "give up consolidating beyond this platen "
      "travel", lo=0.0, lo_open=True, hi=0.5),
    P("loading.dt_safety", 0.2, "", "time step as a fraction of the critical one", lo=0.0,
      lo_open=True, hi=1.0),
    P("loading.max_steps", 20_000_000, "", "a run needing more steps is refused before it "
      "starts", lo=1, integer=True),
    P("output.n_frames", 40, "", "frames written during shearing (plus the consolidated "
      "state)", lo=1, hi=100000, integer=True),
    P("output.history_every", 200, "", "steps between history samples", lo=1, integer=True),
    P("output.checkpoint_every", 20000, "", "steps between checkpoints (0 = none)", lo=0,
      integer=True),
    P("output.checkpoint_every_s", 300.0, "s", "and at least every this many wall seconds "
      "(0 = none)", lo=0.0),
    P("output.progress", True, help="progress line on stderr"),
    # engine = "lammps" only
    P("lammps.single_mu", False, help="run mu0 != mu with LAMMPS' one friction coefficient "
      "(mu = material.mu for sticking and sliding)"),
    P("lammps.ranks", 1, "", "MPI ranks the paper workflow launches the engine on "
      "(`mpirun -n`)", lo=1, integer=True),
    P("lammps.membrane_every", 1, "", "steps between membrane and pressure force updates",
      lo=1, hi=1000, integer=True),
    # scene = "file"
    P("file.particles", "", help="CSV or HDF5 with x, y, (z), radius, v*, omega*, density",
      allowed="an existing .csv, .h5 or .hdf5 file"),
    P("file.walls", "", help="optional CSV: point, normal, velocity, kind per row",
      allowed="an existing .csv file or empty"),
    P("file.duration", 0.0, "s", "simulated time", lo=0.0, lo_open=True),
    P("file.dt", 0.0, "s", "time step; 0 = the stable time step", lo=0.0),
    P("file.gravity", [0.0, 0.0, 0.0], "mm/s²", "body acceleration",
      allowed="a list of dim (or 3) numbers"),
    P("file.n_frames", 20, "", "frames written over the duration", lo=1, hi=100000,
      integer=True),
    P("file.thickness", 0.0, "mm", "2-d out-of-plane thickness h; 0 = the mean diameter",
      lo=0.0),
    P("file.allow_overlap", 0.0, "", "largest initial overlap of two grains, x the smaller "
      "radius (0: touching only; a duplicated grain overlaps by 2)", lo=0.0, hi=0.5),
    P("file.periodic", [False, False, False], "", "periodic axes (x, y, z) of the box: pairs "
      "interact through their nearest images", allowed="a list of dim (or 3) booleans"),
    P("file.box_lo", [], "mm", "lower corner of the box (with a periodic axis)",
      allowed="a list of dim finite numbers"),
    P("file.box_hi", [], "mm", "upper corner of the box (with a periodic axis)",
      allowed="a list of dim finite numbers, > box_lo and longer than 2 (2 r_max + skin) "
      "along the periodic axes"),
], title="python -m dem run: scene TOML")
DEFAULTS: dict = SCHEMA.defaults()
_S = SCHEMA.check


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
    _S(cfg, "seed")
    scene = _S(cfg, "scene")
    dim = _S(cfg, "dim")
    _S(cfg, "material.E_n")
    _S(cfg, "material.E_t")
    _S(cfg, "material.D_n")
    mu = _S(cfg, "material.mu")
    _S(cfg, "material.mu0", lo=mu)   # static >= sliding friction (eq. 6)
    _S(cfg, "material.damping")
    _S(cfg, "material.restitution")
    _S(cfg, "material.D_t")
    _S(cfg, "material.density")
    _S(cfg, "engine")
    if scene == "file":
        _validate_file_scene(cfg, dim)
        _validate_engine(cfg)
        return cfg
    _S(cfg, "membrane.E_m")
    _S(cfg, "membrane.gap_factor")
    kinds = ["hexagonal", "inflation"] if dim == 2 else ["fcc", "hcp", "inflation"]
    kind = _S(cfg, "packing.kind", choices=kinds)
    _S(cfg, "packing.diameter")
    if kind == "inflation":
        _S(cfg, "packing.n_particles")
        if get(cfg, "packing.n_particles") < 8:
            raise ConfigError("packing.n_particles", cfg["packing"]["n_particles"],
                              "an integer in [8, inf) (a specimen needs grains)")
        dmin = _S(cfg, "packing.d_min")
        _S(cfg, "packing.d_max", lo=dmin)
        lo_c, hi_c = (2.0, 6.0) if dim == 2 else (3.0, 12.0)
        _S(cfg, "packing.target_coordination", lo=lo_c, hi=hi_c)
        _S(cfg, "packing.growth_rate")
        _S(cfg, "packing.initial_scale")
        _S(cfg, "packing.max_cycles")
        _S(cfg, "packing.balance_tol")
        for ax in ("width", "height") + (("depth",) if dim == 3 else ()):
            val = _S(cfg, f"specimen.{ax}", lo=0.0, lo_open=True)
            if val < 4 * get(cfg, "packing.d_max"):
                raise ConfigError(f"specimen.{ax}", val,
                                  f"a length >= 4 d_max = {4 * cfg['packing']['d_max']} mm")
    else:
        _S(cfg, "packing.nx")
        _S(cfg, "packing.ny")
        if dim == 3:
            _S(cfg, "packing.nz")
        _S(cfg, "packing.radius_jitter")
        for ax in ("width", "height", "depth"):
            if _S(cfg, f"specimen.{ax}", lo=0.0) != 0.0:
                raise ConfigError(f"specimen.{ax}", cfg["specimen"][ax],
                                  "0 (lattice specimens take their size from nx, ny, nz)")
    _S(cfg, "specimen.thickness")
    _S(cfg, "specimen.plane_strain_walls")
    _S(cfg, "specimen.platens")
    _S(cfg, "loading.pressure")
    _S(cfg, "loading.strain_rate")
    _S(cfg, "loading.final_strain")
    _S(cfg, "loading.mass_scaling")
    imax = _S(cfg, "loading.max_inertia_number")
    _S(cfg, "loading.inertia_number", hi=imax)
    _S(cfg, "loading.consolidation_tol")
    _S(cfg, "loading.consolidation_rate")
    _S(cfg, "loading.balance_tol")
    _S(cfg, "loading.max_consolidation_strain")
    _S(cfg, "loading.dt_safety")
    _S(cfg, "loading.max_steps")
    _validate_output(cfg)
    _validate_engine(cfg)
    return cfg


def _validate_engine(cfg: dict) -> None:
    if cfg["engine"] != "lammps":
        return
    from dem.lammps_engine import check_representable

    _S(cfg, "lammps.single_mu")
    _S(cfg, "lammps.ranks")
    _S(cfg, "lammps.membrane_every")
    check_representable(cfg)


def _validate_output(cfg: dict) -> None:
    _S(cfg, "output.n_frames")
    _S(cfg, "output.history_every")
    _S(cfg, "output.checkpoint_every")
    _S(cfg, "output.checkpoint_every_s")
    _S(cfg, "output.progress")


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
    _S(cfg, "file.duration")
    _S(cfg, "file.dt")
    _S(cfg, "file.n_frames")
    _S(cfg, "file.thickness")
    _S(cfg, "file.allow_overlap")
    g = cfg["file"]["gravity"]
    if (not isinstance(g, list) or len(g) not in (dim, 3)
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in g)):
        raise ConfigError("file.gravity", g, f"a list of {dim} numbers (mm/s²)")
    _validate_box(cfg, dim)
    _validate_output(cfg)


def _validate_box(cfg: dict, dim: int) -> None:
    """file.periodic: dim (or 3) booleans; with a periodic axis, file.box_lo/box_hi: dim
    numbers each, hi > lo along the periodic axes."""
    fc = cfg["file"]
    per = fc["periodic"]
    if (not isinstance(per, list) or len(per) not in (dim, 3)
            or not all(isinstance(c, bool) for c in per)):
        raise ConfigError("file.periodic", per, f"a list of {dim} booleans (periodic axes)")
    if not any(per[:dim]):
        return
    for key in ("box_lo", "box_hi"):
        b = fc[key]
        if (not isinstance(b, list) or len(b) != dim or not all(
                isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                for c in b)):
            raise ConfigError(f"file.{key}", b, f"a list of {dim} finite numbers (mm) with a "
                              "periodic axis")
    for k in range(dim):
        if per[k] and not fc["box_hi"][k] > fc["box_lo"][k]:
            raise ConfigError(f"file.box_hi[{k}]", fc["box_hi"][k],
                              f"> file.box_lo[{k}] = {fc['box_lo'][k]} (a periodic axis)")


def contact_params(cfg: dict):
    """The engine's ContactParams of the config's [material] (one law per run)."""
    from dem.contact_laws import ContactParams

    m = cfg["material"]
    return ContactParams(E_n=float(m["E_n"]), E_t=float(m["E_t"]), D_n=float(m["D_n"]),
                         mu0=float(m["mu0"]), mu=float(m["mu"]), D_t=float(m["D_t"]),
                         damping=m["damping"], restitution=float(m["restitution"]))


def public(cfg: dict) -> dict:
    """The config without private bookkeeping keys (what is stored in dem.h5)."""
    return {k: copy.deepcopy(v) for k, v in cfg.items() if not k.startswith("_")}
