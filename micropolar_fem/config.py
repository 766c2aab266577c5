"""Run configuration: defaults, TOML merge and validation before any work (DESIGN.md §9).

The material table holds the fields of `ehlers.EhlersParams` (fem-material) plus `model`
("ehlers" or "elastic"). The biaxial defaults below differ from `EhlersParams()` only where a
shear band needs it (softening, dilatancy); every number is documented in the README table.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np

from common.config import ConfigError, check_choice, check_number, deep_merge, load_toml

PROBLEMS = ("biaxial", "mesh")

# The material defaults are fem-material's documented set (ehlers.default_sand,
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
# < 1 % (README, benchmarks/results/fem_biaxial.md).
BIAXIAL_OVERRIDES = {"beta0": 0.16, "beta_res": 0.14, "xi_h": 0.002, "xi_s": 0.15,
                     "eta": 0.02}


def _material_defaults() -> dict:
    try:
        from dataclasses import asdict

        from micropolar_fem.ehlers import default_sand

        d = asdict(default_sand())
    except ImportError:  # pragma: no cover - fem-material's module missing: elastic only
        d = {"lam": 800.0, "mu": 800.0, "mu_c": 200.0, "l": 1.0, "p0": 20.0}
    d.update({k: v for k, v in BIAXIAL_OVERRIDES.items() if k in d})
    return d


DEFAULTS: dict = {
    "problem": "biaxial",
    "seed": 0,  # no random choice in the FEM; kept for the workflow's config hash
    # the DEM's biaxial-2d-mono scene: 40 x 92 grains of d = 1 mm, hexagonal packing
    # max_elements: the refusal limit of the mesh's estimated triangle count (raise it to
    # mesh a finer one anyway)
    "geometry": {"width": 40.5, "height": 79.7, "h": 1.0, "structured": False,
                 "max_elements": 500_000},
    "mesh": {"file": ""},
    "material": {"model": "ehlers", **_material_defaults()},
    "trigger": {"size": 8.0, "factor": 0.6},
    "loading": {"axial_strain": 0.08, "n_steps": 40, "max_step_factor": 1.0, "growth": 1.5,
                "cutback": 0.5, "max_cutbacks": 10, "easy_iterations": 6},
    "bc": {"platen_phi": 0.0, "top_platen": "smooth", "load_u": [0.0, -1.0],
           "traction": [0.0, 0.0], "pressure": 0.0, "couple_traction": 0.0,
           "fixed_phi": "free"},
    "newton": {"max_iter": 20, "rtol": 1e-9, "atol": 1e-10},
    "solver": {"quadrature_degree": 2, "linear_solver": "mumps"},
    "output": {"every": 1, "grid_spacing": 1.0, "fields": True, "format": "xdmf",
               "checkpoint_every": 5},
    # named probes, each {point = [x, y]} or {line = [[x0, y0], [x1, y1]], n = 51}
    "probes": {},
}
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
    problem = check_choice(cfg, "problem", PROBLEMS)
    check_number(cfg, "seed", lo=0, integer=True)
    check_number(cfg, "geometry.width", lo=0, lo_open=True)
    check_number(cfg, "geometry.height", lo=0, lo_open=True)
    h = check_number(cfg, "geometry.h", lo=0, lo_open=True)
    if not isinstance(cfg["geometry"]["structured"], bool):
        raise ConfigError("geometry.structured", cfg["geometry"]["structured"], "true or false")
    w, H = cfg["geometry"]["width"], cfg["geometry"]["height"]
    if problem == "biaxial" and h > min(w, H) / 4:
        raise ConfigError("geometry.h", h, f"(0, {min(w, H) / 4}] (at least 4 elements across)")
    limit = check_number(cfg, "geometry.max_elements", lo=1, integer=True)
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
    check_choice(cfg, "material.model", ("ehlers", "elastic"))
    for name in material_names():
        check_number(cfg, f"material.{name}", integer=name in ("max_iter", "max_substeps"))
    m = cfg["material"]
    check_number(cfg, "material.mu", lo=0, lo_open=True)
    if m["lam"] + 2 * m["mu"] / 3 <= 0:
        raise ConfigError("material.lam", m["lam"], f"> -2/3 mu = {-2 * m['mu'] / 3:.6g}")
    check_number(cfg, "material.mu_c", lo=0)
    check_number(cfg, "material.l", lo=0)
    check_number(cfg, "material.p0", lo=0)
    if m["model"] == "ehlers":
        ehlers_params(cfg)  # fem-material's validation, field names prefixed
    check_number(cfg, "trigger.size", lo=0, hi=min(w, H))
    check_number(cfg, "trigger.factor", lo=0, hi=1, lo_open=True)
    if m["model"] == "ehlers" and cfg["trigger"]["size"] > 0:
        ehlers_params(cfg, weak=True)
    ld = "loading."
    check_number(cfg, ld + "axial_strain", lo=0, hi=0.5, lo_open=True)
    check_number(cfg, ld + "n_steps", lo=1, hi=100000, integer=True)
    check_number(cfg, ld + "max_step_factor", lo=1)
    check_number(cfg, ld + "growth", lo=1)
    check_number(cfg, ld + "cutback", lo=0, hi=1, lo_open=True, hi_open=True)
    check_number(cfg, ld + "max_cutbacks", lo=0, hi=40, integer=True)
    check_number(cfg, ld + "easy_iterations", lo=1, integer=True)
    check_choice(cfg, "bc.top_platen", ("rough", "smooth"))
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
    check_number(cfg, "bc.pressure")
    check_number(cfg, "bc.couple_traction")
    check_number(cfg, "newton.max_iter", lo=1, hi=500, integer=True)
    check_number(cfg, "newton.rtol", lo=0, hi=1e-3, lo_open=True)
    check_number(cfg, "newton.atol", lo=0, lo_open=True)
    check_number(cfg, "solver.quadrature_degree", lo=2, hi=6, integer=True)
    check_choice(cfg, "solver.linear_solver", ("mumps", "petsc"))
    check_number(cfg, "output.every", lo=1, integer=True)
    sp = check_number(cfg, "output.grid_spacing", lo=0, lo_open=True)
    if problem == "biaxial":
        check_sampling_grid((w, H), sp)
    if not isinstance(cfg["output"]["fields"], bool):
        raise ConfigError("output.fields", cfg["output"]["fields"], "true or false")
    check_choice(cfg, "output.format", ("xdmf", "vtx", "both"))
    check_number(cfg, "output.checkpoint_every", lo=0, integer=True)  # 0: none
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
    """EhlersParams of the config (or of its weak zone), validated by fem-material's rules."""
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
