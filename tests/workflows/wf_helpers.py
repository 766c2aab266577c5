"""Stand-in stages for the paper workflow: small synthetic files written to the contracts
(docs/design.md §4, docs/file-formats.md 'fem.h5') in place of the DEM, homogenisation and FEM runs, so
the runner, calibration, comparison and report run end to end in seconds."""

from __future__ import annotations

import functools
import json
import math
import sys
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pytest

from common.h5meta import standard_attrs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "comparison"))
from cmp_helpers import rev_centres, write_fem_h5, write_homog_h5  # noqa: E402


def dem_curves(n=60, e_max=0.08, p=20.0, phi_deg=30.0, psi_deg=8.0):
    """Shearing-stage curves (compression positive) with a peak friction φ and a final
    dilatancy ψ: R = σ1/σ3 rises to (1 + sin φ)/(1 − sin φ); ε_v contracts, then dilates at
    dε_v/dε_1 = −2 sin ψ/(1 − sin ψ) (plane strain)."""
    e = np.linspace(0.0, e_max, n)
    Rp = (1 + math.sin(math.radians(phi_deg))) / (1 - math.sin(math.radians(phi_deg)))
    R = 1 + (Rp - 1) * np.tanh(e / 0.01)
    sp = math.sin(math.radians(psi_deg))
    rate = -2 * sp / (1 - sp)
    ev = 0.3 * e * np.exp(-e / 0.005) + rate * np.maximum(e - 0.01, 0.0)
    return e, p * R, np.full(n, p), ev


def write_dem_h5(path, dim=2, nx=12, ny=24, d=1.0, band_angle=60.0, seed=0):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    x = np.column_stack([((i + 0.5 * (j % 2)) * d).ravel() + 0.5,
                         (j * d * math.sqrt(3) / 2).ravel() + 0.5])
    if dim == 3:
        x = np.column_stack([x, np.full(len(x), 0.5)])
    N = len(x)
    r = np.full(N, 0.5 * d) * (1 + 0.02 * rng.uniform(-1, 1, N))
    th = math.radians(band_angle)
    c = np.array([nx * d / 2, ny * d * 0.43])
    dist = (x[:, :2] - c) @ np.array([math.sin(th), -math.cos(th)])
    phi_band = 0.2 * np.exp(-0.5 * dist**2 / 1.5**2)
    from scipy.spatial import cKDTree
    pair = np.array(sorted(cKDTree(x).query_pairs(1.05 * d)), dtype=np.int64)
    e, sa, sl, ev = dem_curves()
    with h5py.File(path, "w") as f:
        for k, v in standard_attrs("dem-1.0", {"loading": {"pressure": 20.0}}).items():
            f.attrs[k] = v
        f.attrs.update({"dim": dim, "thickness": d, "seed": seed, "status": "complete"})
        P = f.create_group("particles")
        P["radius"], P["mass"], P["inertia"] = r, r**2, 0.4 * r**4
        P["group"] = np.zeros(N, np.uint8)
        P["x0"] = x
        R = 1 if dim == 2 else 3
        for k, (strain, stage, amp) in enumerate(((0.0, "consolidation", 0.0),
                                                  (0.0, "shearing", 0.0),
                                                  (e[-1], "shearing", 1.0))):
            g = f.create_group(f"frames/{k:06d}")
            g.attrs.update({"t": float(k), "step": k, "axial_strain": strain, "stage": stage})
            phi = np.zeros((N, R))
            phi[:, -1] = amp * phi_band
            # frame 0 is the as-packed state: 2 % looser than the consolidated frames
            xk = x * 1.02 if stage == "consolidation" else x
            g["x"], g["u"], g["phi"] = xk, xk - x, phi
            g["v"], g["omega"] = np.zeros_like(x), np.zeros((N, R))
            C = len(pair)
            g["pair"] = pair
            g["force"] = np.zeros((C, dim))
            g["point"] = 0.5 * (x[pair[:, 0]] + x[pair[:, 1]])
            g["state"] = np.ones(C, np.uint8)
            g["dissipation"] = amp * 0.5 * (phi_band[pair[:, 0]] + phi_band[pair[:, 1]])
            g["kind"] = np.zeros(C, np.uint8)
        h = f.create_group("history")
        h["t"] = np.arange(len(e), dtype=float)
        h["axial_strain"], h["axial_stress"], h["lateral_stress"] = e, sa, sl
        h["volumetric_strain"] = ev
        h["stage"] = np.ones(len(e))
        for key in ("kinetic_energy", "elastic_energy", "dissipated_friction",
                    "dissipated_damping", "inertia_number", "n_contacts", "coordination"):
            h[key] = np.zeros(len(e))
        dd = 2 * r
        h["packing_d_drawn"] = dd * (1 + 0.3 * rng.uniform(-1, 1, N))
        h["packing_d_final"] = dd
    return path


def standin_dem(ctx):
    from workflows.figures import dem_summary
    dim = 3 if "3d" in ctx.name else 2
    write_dem_h5(ctx.dir / "dem.h5", dim=dim, band_angle=60.0 if "mono" in ctx.name else 45.0)
    return {"files": {"dem_h5": "dem.h5"}, **dem_summary(ctx.dir / "dem.h5")}


def standin_homog(ctx):
    """The compared frame of the stand-in DEM: REV centres of a 20 x 40 mm specimen with a
    60° band of FWHM 4 mm (cmp_helpers.band_fields), at the REV size of the stage."""
    frame = int(ctx.inputs[ctx.config["locate"]]["summary"]["compared_frame"])
    write_homog_h5(ctx.dir / "homog.h5", centres=rev_centres(W=20.0, H=40.0), angle_deg=60.0,
                   centre=(10.0, 20.0), width=4.0, strains=(0.08,),
                   rev_size=float(ctx.config["rev_size"]), frame_numbers=(frame,))
    return {"files": {"homog_h5": "homog.h5"}, "frame": frame, "reference": "1"}


# The stand-in FEM's band width against its internal length: the measured law of the
# DEM-sized specimen (docs/verification.md), w = 13.8 l^0.46 mm
def standin_width(ell):
    return 13.8 * ell**0.46


def standin_run_fem(config, out, ranks=1, log=print):
    """A FEM run of `config` replaced by synthetic fields: a 55° band whose FWHM follows
    standin_width(l), so the calibration's loop has a known solution."""
    from common.tomlw import dumps
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fem.toml").write_text(dumps(config))
    ell = float(config["material"]["l"])
    write_fem_h5(out / "fem.h5", W=20.0, H=40.0, angle_deg=55.0, centre=(10.5, 20.0),
                 width=standin_width(ell), spacing=1.0,
                 strains=(0.04, float(config["loading"]["axial_strain"])))
    return out


STANDINS = {"dem_mono2d": {"fn": standin_dem}, "dem_poly2d": {"fn": standin_dem},
            "dem_mono3d": {"fn": standin_dem},
            **{f"{k}_{r}": {"fn": standin_homog} for k in ("homog", "homog3")
               for r in ("mono2d", "poly2d")}}


@contextmanager
def sources_frozen():
    """Hash each stage's sources once for the whole test module: when dem/ or micropolar_fem/
    are edited while a test runs (a working tree in use), a rerun would otherwise miss
    the cache for a reason the test is not about (the code-version key itself is tested on
    private sources in test_wf_stages.py)."""
    import workflows.stages as stg

    real = stg.source_hash
    memo = functools.cache(lambda paths: real(paths))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stg, "source_hash", lambda paths, root=stg.ROOT: memo(tuple(paths)))
        yield


def read_json(p):
    return json.loads(Path(p).read_text())
