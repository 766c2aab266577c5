"""Run configuration: defaults, TOML merge and validation before any work (docs/design.md §9).

The material table holds the fields of `ehlers.EhlersParams` (the material law) plus `model`
("ehlers" or "elastic"). The biaxial defaults below differ from `EhlersParams()` only where a
shear band needs it (softening, dilatancy); every number is documented in docs/micropolar_fem.md.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np

from common.config import ConfigError, deep_merge, load_toml
from common.schema import Param, Schema

PROBLEMS = ("biaxial", "mesh")

# The material defaults are the material law's documented set (ehlers.default_sand,
# docs/ehlers_model.md §6) except the hardening/softening of the friction parameter and a
# small viscosity. beta0 = 0.75 beta and beta_res = 0.65 beta give a marked peak; xi_s = 0.15
# keeps the post-peak branch of the l = 1 mm specimen free of snap-back under displacement
# control (estimate: the elastic unloading after the peak, ~ 20 N/mm² / 2100 N/mm² * H ~
# 0.8 mm, must be taken up by the band within the softening scale, w xi_s >~ 1 mm).
# eta: Perzyna viscosity per unit axial strain rate (the biaxial pseudo-time is the axial
# strain): each load step's local and global problems stay solvable as the step is cut
# back (eta/dtau grows), so Newton gets past the peak also in the Cauchy limit l -> 0,
# where the band is as narrow as the mesh and the rate-independent branch snaps back.
# eta = 0.02 N/mm² raises the peak by 0.8 % (0.05: 1.5 %) and changes the band width by
# < 1 % (docs/micropolar_fem.md, benchmarks/results/fem_biaxial.md).
BIAXIAL_OVERRIDES = {"beta0": 0.16, "beta_res": 0.14, "xi_h": 0.002, "xi_s": 0.15,
                     "eta": 0.02}


def _material_defaults() -> dict:
    try:
        from dataclasses import asdict

        from micropolar_fem.ehlers import default_sand

        d = asdict(default_sand())
    except ImportError:  # pragma: no cover - the material law's module missing: elastic only
        d = {"lam": 800.0, "mu": 800.0, "mu_c": 200.0, "l": 1.0, "p0": 20.0}
    d.update({k: v for k, v in BIAXIAL_OVERRIDES.items() if k in d})
    return d


P = Param
_MAT = _material_defaults()
# (unit, meaning, allowed) of the Ehlers material fields; the ranges are checked by
# EhlersParams.validate (docs/micropolar_fem.md has the table generated from here)
_MATERIAL_DOC = {
    "lam": ("N/mm²", "Lamé λ", "> -2/3 mu (positive bulk modulus)"),
    "mu": ("N/mm²", "shear modulus μ", "> 0"),
    "mu_c": ("N/mm²", "Cosserat (rotational) shear modulus μc; N² = μc/(μ+μc)", ">= 0"),
    "l": ("mm", "internal length l; couple modulus B = 4 μ l²", ">= 0 (> 0 when c_m > 0)"),
    "p0": ("N/mm²", "initial isotropic pressure (stress -p0 in all three directions)",
           ">= 0, inside the yield surface"),
    "alpha": ("", "hydrostatic term of Φ", ">= 0"),
    "beta": ("", "peak friction parameter of β(ξ)", "> sqrt(alpha/2)"),
    "gamma": ("", "Lode-angle term", "[0, 3 sqrt(3)/2)"),
    "m": ("", "Lode exponent", ">= 0"),
    "delta": ("mm²/N", "cap term δ² I⁴", ">= 0"),
    "epsilon": ("mm²/N", "cap curvature ε I²", ">= 0"),
    "kappa": ("N/mm²", "cohesion", ">= 0"),
    "psi1": ("", "deviatoric flow factor of G", "> 0"),
    "psi2": ("", "dilatancy factor of G (0: isochoric flow on the cone)", "[0, 1]"),
    "c_m": ("", "weight of the couple stress in II^D (0: couple stress elastic)", ">= 0"),
    "beta0": ("", "β at first yield (start of hardening)", "(sqrt(alpha/2), beta]"),
    "beta_res": ("", "residual β after softening", "(sqrt(alpha/2), beta]"),
    "xi_h": ("", "hardening scale of ξ (<= 0: no hardening term)", "a number"),
    "xi_s": ("", "softening scale of ξ (<= 0: no softening term)", "a number"),
    "tol": ("", "relative tolerance of the local Newton", "(1e-15, 1e-3)"),
    "max_iter": ("", "local Newton iterations per (sub)step", "integer in [3, 200]"),
    "max_substeps": ("", "increment subdivisions before a point gives up",
                     "integer in [1, 4096]"),
    "eta": ("N/mm²", "Perzyna viscosity per unit pseudo-time (axial strain); 0: rate-"
            "independent", ">= 0"),
}
_FREE = '"free" or a number'
SCHEMA = Schema("micropolar_fem", [
    P("problem", "biaxial", choices=PROBLEMS,
      help="the built-in biaxial test, or a user gmsh mesh (`[mesh]`)"),
    P("seed", 0, lo=0, integer=True, help="no random choice in the FEM; kept for the "
      "workflow's config hash"),
    # the DEM's biaxial-2d-mono scene: 40 x 92 grains of d = 1 mm, hexagonal packing
    P("geometry.width", 40.5, "mm", "biaxial specimen width", lo=0, lo_open=True),
    P("geometry.height", 79.7, "mm", "biaxial specimen height", lo=0, lo_open=True),
    P("geometry.h", 1.0, "mm", "element size", lo=0, lo_open=True,
      allowed="(0, min(width, height)/4] (biaxial)"),
    P("geometry.structured", False, help="structured crossed triangles instead of gmsh's "
      "unstructured mesh"),
    P("geometry.max_elements", 500_000, "", "refusal limit of the biaxial mesh's estimated "
      "triangle count (raise it to mesh a finer one anyway)", lo=1, integer=True),
    P("mesh.file", "", help="gmsh .msh with named physical groups (problem = \"mesh\")",
      allowed="an existing gmsh .msh file"),
    P("material.model", "ehlers", choices=("ehlers", "elastic"),
      help="Ehlers elasto-plasticity or linear micropolar elasticity"),
    *[P(f"material.{k}", v, unit=u, help=h, allowed=a)
      for k, v in _MAT.items() for u, h, a in [_MATERIAL_DOC.get(k, ("", "", ""))]],
    P("trigger.size", 8.0, "mm", "side of the weak square at the top-left corner (0: none)",
      lo=0, allowed="[0, min(width, height)]"),
    P("trigger.factor", 0.6, "", "β, β0, β_res of the weak square scaled by this", lo=0,
      hi=1, lo_open=True),
    P("loading.axial_strain", 0.08, "", "final axial strain (compression)", lo=0, hi=0.5,
      lo_open=True),
    P("loading.n_steps", 40, "", "nominal load steps", lo=1, hi=100000, integer=True),
    P("loading.max_step_factor", 1.0, "", "largest step as a multiple of the nominal one",
      lo=1),
    P("loading.growth", 1.5, "", "step growth after an easy step", lo=1),
    P("loading.cutback", 0.5, "", "step factor after a failed Newton solve", lo=0, hi=1,
      lo_open=True, hi_open=True),
    P("loading.max_cutbacks", 10, "", "successive cut-backs before the run stops (exit 3)",
      lo=0, hi=40, integer=True),
    P("loading.easy_iterations", 6, "", "a step that converged in at most this many Newton "
      "iterations lets the next one grow", lo=1, integer=True),
    P("bc.platen_phi", 0.0, "rad", "micro-rotation on the platens", allowed=_FREE),
    P("bc.top_platen", "smooth", choices=("rough", "smooth"),
      help="top platen: \"rough\" (u_x = 0) or \"smooth\" (u_x free)"),
    P("bc.load_u", [0.0, -1.0], "mm", "mesh problem: displacement of the `load` group per "
      "unit load factor", allowed='two numbers or "free"'),
    P("bc.traction", [0.0, 0.0], "N/mm²", "mesh problem: traction on the `traction` group",
      allowed="two numbers"),
    P("bc.pressure", 0.0, "N/mm²", "mesh problem: pressure on the `traction` group (along -n)"),
    P("bc.couple_traction", 0.0, "N/mm", "mesh problem: couple traction m.n on the "
      "`couple_traction` group"),
    P("bc.fixed_phi", "free", "rad", "mesh problem: micro-rotation on the `fixed` group",
      allowed=_FREE),
    P("newton.max_iter", 20, "", "Newton iterations per load step", lo=1, hi=500,
      integer=True),
    P("newton.rtol", 1e-9, "", "relative residual tolerance", lo=0, hi=1e-3, lo_open=True),
    P("newton.atol", 1e-10, "", "absolute residual tolerance", lo=0, lo_open=True),
    P("newton.predictor", True, help="start each step from the last step's increment "
      "(false: from the converged state)"),
    P("solver.quadrature_degree", 2, "", "quadrature degree of the constitutive points",
      lo=2, hi=6, integer=True),
    P("solver.linear_solver", "mumps", choices=("mumps", "petsc"),
      help="direct (MUMPS) or PETSc's default"),
    P("output.every", 1, "", "write fields every this many accepted steps", lo=1,
      integer=True),
    P("output.grid_spacing", 1.0, "mm", "spacing of the regular sampling grid in fem.h5",
      lo=0, lo_open=True),
    P("output.fields", True, help="write the field files (XDMF/VTX) for ParaView"),
    P("output.format", "xdmf", choices=("xdmf", "vtx", "both"), help="field file format"),
    P("output.checkpoint_every", 5, "", "accepted steps between checkpoints (0: none)",
      lo=0, integer=True),
    P("probes", {}, help="named probes written to fem.h5: [probes.NAME] with point = [x, y] "
      "or line = [[x0, y0], [x1, y1]] and n (default 51) points",
      allowed="point = [x, y] or line = [[x0, y0], [x1, y1]], n in [2, 100000]"),
], title="python -m micropolar_fem run: config TOML")
DEFAULTS: dict = SCHEMA.defaults()
_S = SCHEMA.check

MAX_SAMPLING_POINTS = 2_000_000  # the fem.h5 grid
MAX_PROBE_POINTS = 100_000  # all probes together
PROBE_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
LINE_POINTS = 51  # default n of a line probe

QUICK = {"geometry": {"h": 2.0}, "loading": {"axial_strain": 0.06, "n_steps": 20},
         "output": {"every": 2}}


def material_names() -> list[str]:
    return [k for k in DEFAULTS["material"] if k != "model"]


def build_config(user: dict | None = None, quick: bool = False) -> dict:
    cfg = copy.deepcopy(DEFAULTS)
    if quick:
        cfg = deep_merge(cfg, QUICK)
    if user:
        user = dict(user)
        probes = user.pop("probes", None)  # user-named keys: not merged against DEFAULTS
        cfg = deep_merge(cfg, user)
        if probes is not None:
            cfg["probes"] = copy.deepcopy(probes)
    validate(cfg)
    return cfg


def load_config(path: str | Path | None = None, quick: bool = False,
                mesh_file: str | None = None) -> dict:
    """Defaults <- (quick) <- TOML file <- `--mesh FILE` (which selects problem = "mesh")."""
    user = load_toml(path) if path else {}
    if mesh_file is not None:
        user["problem"] = "mesh"
        user.setdefault("mesh", {})["file"] = str(mesh_file)
    return build_config(user, quick)


def _free_or_number(cfg, field):
    from common.config import get

    v = get(cfg, field)
    if v == "free":
        return v
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(field, v, '"free" or a number')
    return v


def validate(cfg: dict) -> None:
    """Every field checked; the first bad one raises ConfigError(field, value, allowed)."""
    problem = _S(cfg, "problem")
    _S(cfg, "seed")
    _S(cfg, "geometry.width")
    _S(cfg, "geometry.height")
    h = _S(cfg, "geometry.h")
    if not isinstance(cfg["geometry"]["structured"], bool):
        raise ConfigError("geometry.structured", cfg["geometry"]["structured"], "true or false")
    w, H = cfg["geometry"]["width"], cfg["geometry"]["height"]
    if problem == "biaxial" and h > min(w, H) / 4:
        raise ConfigError("geometry.h", h, f"(0, {min(w, H) / 4}] (at least 4 elements across)")
    limit = _S(cfg, "geometry.max_elements")
    if problem == "biaxial":
        n_est = estimated_triangles(w, H, h, cfg["geometry"]["structured"])
        if n_est > limit:
            raise ConfigError("geometry.h", h, f"a size giving at most geometry.max_elements "
                              f"= {limit} triangles (this h gives about {n_est:.3g} on the "
                              f"{w:g} x {H:g} mm specimen; raise geometry.max_elements to "
                              "mesh it anyway)")
    if problem == "mesh":
        f = cfg["mesh"]["file"]
        if not isinstance(f, str) or not f or not Path(f).is_file():
            raise ConfigError("mesh.file", f, "an existing gmsh .msh file")
    _S(cfg, "material.model")
    for name in material_names():
        _S(cfg, f"material.{name}", integer=name in ("max_iter", "max_substeps"))
    m = cfg["material"]
    _S(cfg, "material.mu", lo=0, lo_open=True)
    if m["lam"] + 2 * m["mu"] / 3 <= 0:
        raise ConfigError("material.lam", m["lam"], f"> -2/3 mu = {-2 * m['mu'] / 3:.6g}")
    _S(cfg, "material.mu_c", lo=0)
    _S(cfg, "material.l", lo=0)
    _S(cfg, "material.p0", lo=0)
    if m["model"] == "ehlers":
        ehlers_params(cfg)  # the material law's validation, field names prefixed
    _S(cfg, "trigger.size", hi=min(w, H))
    _S(cfg, "trigger.factor")
    if m["model"] == "ehlers" and cfg["trigger"]["size"] > 0:
        ehlers_params(cfg, weak=True)
    _S(cfg, "loading.axial_strain")
    _S(cfg, "loading.n_steps")
    _S(cfg, "loading.max_step_factor")
    _S(cfg, "loading.growth")
    _S(cfg, "loading.cutback")
    _S(cfg, "loading.max_cutbacks")
    _S(cfg, "loading.easy_iterations")
    _S(cfg, "bc.top_platen")
    _free_or_number(cfg, "bc.platen_phi")
    _free_or_number(cfg, "bc.fixed_phi")
    for vec in ("load_u", "traction"):
        v = cfg["bc"][vec]
        if not isinstance(v, list) or len(v) != 2:
            raise ConfigError(f"bc.{vec}", v, "a list of two entries (x, y)")
        for k, c in enumerate(v):
            if vec == "load_u" and c == "free":
                continue
            if isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c):
                raise ConfigError(f"bc.{vec}[{k}]", c, "a number" + (
                    ' or "free"' if vec == "load_u" else ""))
    _S(cfg, "bc.pressure")
    _S(cfg, "bc.couple_traction")
    _S(cfg, "newton.max_iter")
    _S(cfg, "newton.rtol")
    _S(cfg, "newton.atol")
    _S(cfg, "newton.predictor")
    _S(cfg, "solver.quadrature_degree")
    _S(cfg, "solver.linear_solver")
    _S(cfg, "output.every")
    sp = _S(cfg, "output.grid_spacing")
    if problem == "biaxial":
        check_sampling_grid((w, H), sp)
    if not isinstance(cfg["output"]["fields"], bool):
        raise ConfigError("output.fields", cfg["output"]["fields"], "true or false")
    _S(cfg, "output.format")
    _S(cfg, "output.checkpoint_every")  # 0: none
    probes = probe_points(cfg)
    if problem == "biaxial":  # the specimen is known: every probe point must lie on it
        for name, spec in probes.items():
            p = spec["points"]
            if not np.all((p >= -1e-12) & (p <= np.array([w, H]) + 1e-12)):
                key = f"probes.{name}.{spec['kind']}"
                raise ConfigError(key, cfg["probes"][name][spec["kind"]],
                                  f"points on the specimen [0, {w:g}] x [0, {H:g}] mm")


def estimated_triangles(width: float, height: float, h: float, structured: bool) -> float:
    """Triangles of `mesh.rectangle_mesh` (W x H, size h), estimated before meshing: 2 per
    h x h square when structured; otherwise equilateral triangles of side h (area
    sqrt(3)/4 h^2) plus 0.7 per boundary edge, which gmsh's Frontal-Delaunay meshes of
    these rectangles follow within 1 % at h = 1-4 mm (measured)."""
    if structured:
        return 2.0 * max(1, round(width / h)) * max(1, round(height / h))
    return 4.0 / math.sqrt(3.0) * width * height / h**2 + 0.7 * 2 * (width + height) / h


def check_sampling_grid(extent, spacing: float) -> None:
    """The fem.h5 grid over a box of `extent` (width, height) at `spacing` stays below
    MAX_SAMPLING_POINTS."""
    n = np.prod(np.asarray(extent, dtype=float) / spacing)
    if n > MAX_SAMPLING_POINTS:
        least = np.sqrt(np.prod(extent) / MAX_SAMPLING_POINTS)
        raise ConfigError("output.grid_spacing", spacing,
                          f">= {least:.3g} (at most {MAX_SAMPLING_POINTS:.0e} sampling points)")


def _xy(field: str, v) -> np.ndarray:
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c)
                   for c in v)):
        raise ConfigError(field, v, "a point [x, y] of two numbers (mm)")
    return np.array(v, dtype=float)


def probe_points(cfg: dict) -> dict[str, dict]:
    """The validated probes {name: {"kind": "point" | "line", "points": (n, 2)}}: a point
    probe is one point, a line probe n equidistant points from start to end (both
    included)."""
    probes = cfg["probes"]
    if not isinstance(probes, dict):
        raise ConfigError("probes", probes, "a table of named probes, e.g. [probes.edge] "
                          "with point = [x, y] or line = [[x0, y0], [x1, y1]]")
    out, total = {}, 0
    for name, spec in probes.items():
        field = f"probes.{name}"
        if not PROBE_NAME.match(name):
            raise ConfigError(field, spec, "a probe name of letters, digits, _ and -")
        if not isinstance(spec, dict):
            raise ConfigError(field, spec, "a table with point = [x, y] or line = "
                              "[[x0, y0], [x1, y1]] (and n)")
        for key in spec:
            if key not in ("point", "line", "n"):
                raise ConfigError(f"{field}.{key}", spec[key], "one of line, n, point")
        kinds = [k for k in ("point", "line") if k in spec]
        if len(kinds) != 1:
            raise ConfigError(field, spec, "exactly one of point = [x, y] or line = "
                              "[[x0, y0], [x1, y1]]")
        if kinds == ["point"]:
            if "n" in spec:
                raise ConfigError(f"{field}.n", spec["n"], "no n for a point probe (only "
                                  "with line)")
            pts = _xy(f"{field}.point", spec["point"])[None, :]
        else:
            ends = spec["line"]
            if not isinstance(ends, list) or len(ends) != 2:
                raise ConfigError(f"{field}.line", ends, "[[x0, y0], [x1, y1]] (mm)")
            a, b = (_xy(f"{field}.line[{k}]", e) for k, e in enumerate(ends))
            n = spec.get("n", LINE_POINTS)
            if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_PROBE_POINTS:
                raise ConfigError(f"{field}.n", n, f"an integer in [2, {MAX_PROBE_POINTS}]")
            pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        total += len(pts)
        if total > MAX_PROBE_POINTS:
            raise ConfigError(field, spec, f"probes of at most {MAX_PROBE_POINTS} points "
                              "together")
        out[name] = {"kind": kinds[0], "points": pts}
    return out


def ehlers_params(cfg: dict, weak: bool = False):
    """EhlersParams of the config (or of its weak zone), validated by the material law's rules."""
    from micropolar_fem.ehlers import EhlersParams

    d = {k: v for k, v in cfg["material"].items() if k != "model"}
    if weak:
        f = cfg["trigger"]["factor"]
        for k in ("beta", "beta0", "beta_res"):
            d[k] = d[k] * f
    try:
        p = EhlersParams(**d)
        p.validate()
    except ConfigError as err:
        prefix = "trigger.factor -> material." if weak else "material."
        raise ConfigError(prefix + err.field, err.value, err.allowed) from err
    except TypeError as err:  # a field the installed EhlersParams does not know
        raise ConfigError("material", sorted(d), f"the fields of EhlersParams ({err})") from err
    return p
