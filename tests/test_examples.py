"""Every example in examples/ runs and reproduces its one number: a closed form, a
conservation law or a stored value, with the tolerance of the method (examples/README.md)."""

import json
import runpy
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _main(script):
    """The example's main(), loaded without running it as __main__."""
    return runpy.run_path(str(EXAMPLES / script))["main"]


def _dem_cli(toml, out, *extra):
    from dem.cli import main

    assert main(["run", str(EXAMPLES / toml), "--out", str(out), "--no-progress", *extra]) == 0
    return out / "dem.h5"


def hertz_impact(tmp_path):
    r = _main("hertz_impact.py")()
    # velocity Verlet: the duration and the peak overlap are second order in dt/t_c
    tol = (r["dt"] / r["t_c_hertz"]) ** 2
    assert r["t_c"] == pytest.approx(r["t_c_hertz"], rel=tol)
    assert r["delta_max"] == pytest.approx(r["delta_max_hertz"], rel=tol)


def grains_in_a_box(tmp_path):
    path = _dem_cli("grains_in_a_box/box.toml", tmp_path)
    with h5py.File(path) as f:
        last = f["frames"][sorted(f["frames"], key=int)[-1]]
        wall = last["pair"][()][:, 1] < 0
        lift = last["force"][()][wall, 1].sum()          # the walls' push on the grains
        weight = f["particles/mass"][()].sum() * 9810.0
        ke = f["history/kinetic_energy"][()]
    assert ke[-1] < 1e-6 * ke.max()                      # settled
    assert lift == pytest.approx(weight, rel=1e-4)       # statics: the walls carry the weight


def biaxial(tmp_path):
    path = _dem_cli("biaxial/biaxial.toml", tmp_path, "--quick")
    with h5py.File(path) as f:
        cons = json.loads(f.attrs["consolidation"])
        p = json.loads(f.attrs["config"])["loading"]["pressure"]
    # the stop criterion is the platen stress; that the contact forces carry the membrane
    # pressure laterally follows from equilibrium (virial theorem), as tests/dem asserts
    assert abs(cons["lateral_stress"] - p) / p < 0.02


def homogenise_dem_file(tmp_path):
    rows = _main("homogenise_dem_file.py")(tmp_path)["rows"]
    for r in rows:        # exact on the lattice: round-off only
        assert r["ratio_polygon"] == pytest.approx(1 + 1 / (3 * r["k"]), rel=1e-10)
        assert np.allclose(r["T_tessellation"], [[-2.0, 0.4], [0.4, -1.0]], rtol=1e-10,
                           atol=0)


def cosserat_hole(tmp_path):
    r = _main("cosserat_hole.py")(tmp_path)
    # P2/P1 at h = 0.1 a: -0.1 % (tests/micropolar_fem); the plate of half-width 20 a adds
    # O((a/R)^2), +0.3 %; the Kirsch value 3 is 40 % away
    assert r["completed"] and abs(r["scf"] / r["exact"] - 1) < 0.01


def shear_layer(tmp_path):
    r = _main("shear_layer.py")(sizes=(8, 16, 32))
    assert np.all(r["rate"] > 1.8)                       # P2 / P1: second order


def compare_two_files(tmp_path):
    r = _main("compare_two_files.py")(tmp_path)
    assert r["status"] == 0
    # bands set at 60° and 55°: the detector is good to 0.2° on such fields
    assert r["metrics"]["band_agreement"]["angle_difference_deg"] == pytest.approx(5.0, abs=0.2)


CASES = [hertz_impact, grains_in_a_box, biaxial, homogenise_dem_file, cosserat_hole,
         shear_layer, compare_two_files]


def test_every_example_is_tested():
    scripts = {p.stem for p in EXAMPLES.glob("*.py")} | {p.name for p in EXAMPLES.iterdir()
                                                          if p.is_dir()}
    assert scripts <= {c.__name__ for c in CASES}, scripts


@pytest.mark.parametrize("case", CASES, ids=[c.__name__ for c in CASES])
def test_example(case, tmp_path):
    case(tmp_path)
