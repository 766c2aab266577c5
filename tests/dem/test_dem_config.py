"""Config validation: field, value and allowed range named; exit status 2; nothing written."""

import subprocess
import sys
from pathlib import Path

import pytest

from common.config import ConfigError
from dem.config import DEFAULTS, builtin_scenes, from_dict, load_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("scene", ["biaxial-2d-mono", "biaxial-2d-poly", "biaxial-3d-mono"])
def test_builtin_scenes_validate_in_both_sizes(scene):
    assert scene in builtin_scenes()
    full = load_config(scene)
    quick = load_config(scene, quick=True)
    assert full["seed"] == quick["seed"]
    size = ("n_particles",) if full["packing"]["kind"] == "inflation" else ("nx", "ny")
    assert all(quick["packing"][k] < full["packing"][k] for k in size)


@pytest.mark.parametrize("override, field, allowed", [
    ({"material": {"E_n": -1.0}}, "material.E_n", "(0.0, inf)"),
    ({"material": {"mu0": 0.5, "mu": 0.6}}, "material.mu0", "[0.6, inf)"),
    ({"membrane": {"E_m": 0.0}}, "membrane.E_m", "(0.0, inf)"),
    ({"packing": {"nx": 0}}, "packing.nx", "[2, inf)"),
    ({"packing": {"kind": "inflation", "n_particles": 0},
      "specimen": {"width": 20.0, "height": 40.0}}, "packing.n_particles", "[1, inf)"),
    ({"packing": {"kind": "fcc"}}, "packing.kind", "'hexagonal', 'inflation'"),
    ({"loading": {"pressure": -20.0}}, "loading.pressure", "(0.0, inf)"),
    ({"loading": {"inertia_number": 0.01}}, "loading.inertia_number", "(0.0, 0.001]"),
    ({"seed": 1.5}, "seed", "an integer"),
    ({"specimen": {"plane_strain_walls": "sticky"}}, "specimen.plane_strain_walls",
     "'smooth', 'rough'"),
    ({"scene": "file", "file": {"particles": "/nonexistent.csv"}}, "file.particles",
     "an existing .csv or .h5 file"),
])
def test_invalid_values_name_field_value_and_allowed(override, field, allowed):
    with pytest.raises(ConfigError) as err:
        from_dict(override)
    msg = str(err.value)
    assert err.value.field == field
    assert field in msg and allowed in msg


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError, match="material.E_nn"):
        from_dict({"material": {"E_nn": 1.0}})


def test_defaults_are_valid_and_table_1():
    cfg = from_dict({})
    m = cfg["material"]
    assert (m["E_n"], m["E_t"], m["D_n"], m["mu0"], m["mu"]) == (1e4, 1e2, 1e2, 0.8, 0.6)
    assert DEFAULTS["membrane"]["E_m"] == 1e3


@pytest.mark.parametrize("body, field", [
    ("[material]\nE_t = -5.0\n", "material.E_t"),
    ("[material]\nmu0 = 0.3\n", "material.mu0"),
    ("[packing]\nkind = \"inflation\"\nn_particles = 0\n[specimen]\nwidth = 20.0\n"
     "height = 40.0\n", "packing.n_particles"),
    ("scene = \"file\"\n[file]\nparticles = \"missing.csv\"\nduration = 1.0\n",
     "file.particles"),
])
def test_cli_exit_status_2_and_nothing_written(tmp_path, body, field):
    toml = tmp_path / "bad.toml"
    toml.write_text(body)
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "dem", "run", str(toml), "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert field in res.stderr and "allowed" in res.stderr
    assert not out.exists()


def test_cli_missing_config_file(tmp_path):
    res = subprocess.run([sys.executable, "-m", "dem", "run", str(tmp_path / "no.toml"),
                          "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and "scene" in res.stderr
    assert not (tmp_path / "o").exists()
