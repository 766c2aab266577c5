"""The shared config validation and atomic output behave as the conventions promise."""

import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from common.config import ConfigError, check_choice, check_number, cli_main, config_hash, deep_merge
from common.h5meta import UNITS, atomic_h5


def test_check_number_names_field_value_and_range():
    cfg = {"contact": {"E_n": -1.0}}
    with pytest.raises(ConfigError) as err:
        check_number(cfg, "contact.E_n", lo=0.0, lo_open=True)
    msg = str(err.value)
    assert "contact.E_n" in msg and "-1.0" in msg and "(0.0, inf)" in msg


def test_check_number_rejects_bool_nan_and_non_integer():
    for bad in (True, float("nan"), "3"):
        with pytest.raises(ConfigError):
            check_number({"a": bad}, "a", lo=0)
    with pytest.raises(ConfigError):
        check_number({"n": 2.5}, "n", lo=1, integer=True)
    assert check_number({"n": 3}, "n", lo=1, integer=True) == 3


def test_check_choice_and_missing_field():
    assert check_choice({"k": "a"}, "k", ["a", "b"]) == "a"
    with pytest.raises(ConfigError, match="one of 'a', 'b'"):
        check_choice({"k": "c"}, "k", ["a", "b"])
    with pytest.raises(ConfigError, match="missing"):
        check_number({}, "x.y")


def test_deep_merge_rejects_unknown_keys():
    base = {"a": 1, "b": {"c": 2}}
    assert deep_merge(base, {"b": {"c": 5}}) == {"a": 1, "b": {"c": 5}}
    assert base["b"]["c"] == 2
    with pytest.raises(ConfigError, match="b.x"):
        deep_merge(base, {"b": {"x": 1}})


def test_cli_main_exit_status_2(capsys):
    @cli_main
    def main(argv):
        raise ConfigError("scene.n", 0, "an integer in [1, inf)")

    assert main([]) == 2
    assert "scene.n = 0" in capsys.readouterr().err


def test_config_hash_order_independent_and_sensitive():
    assert config_hash({"a": 1, "b": 2}) == config_hash({"b": 2, "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})


def test_atomic_h5_commits_on_success_and_keeps_old_file_on_error(tmp_path):
    path = tmp_path / "out.h5"
    with atomic_h5(path, "1.0", config={"x": 1}) as f:
        f["data"] = [1, 2, 3]
    with h5py.File(path) as f:
        assert f.attrs["units"] == UNITS and list(f["data"][:]) == [1, 2, 3]
    with pytest.raises(RuntimeError):
        with atomic_h5(path, "1.0") as f:
            f["data2"] = [0]
            raise RuntimeError("killed")
    with h5py.File(path) as f:
        assert "data2" not in f
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]


def test_point_cloud_xdmf_declares_the_dataset_shapes(tmp_path):
    import re
    import xml.etree.ElementTree as ET

    import numpy as np

    from common.xdmf import Field, Frame, write_point_cloud_xdmf

    n = 5
    with h5py.File(tmp_path / "d.h5", "w") as f:
        f["f0/x"] = np.zeros((n, 2))
        f["f0/s"] = np.zeros(n)
        f["f0/phi"] = np.zeros((n, 1))
        f["f0/T"] = np.zeros((n, 2, 2))
        f["f0/v"] = np.zeros((n, 3))
    fields = (Field("s", "/f0/s"), Field("phi", "/f0/phi", (1,)), Field("T", "/f0/T", (2, 2)),
              Field("v", "/f0/v", (3,)))
    out = write_point_cloud_xdmf(tmp_path / "d.xdmf", "d.h5",
                                 [Frame("f0", 0.5, n, "/f0/x", 2, fields)])
    root = ET.parse(out).getroot()      # well-formed XML
    types = {a.get("Name"): a.get("AttributeType") for a in root.iter("Attribute")}
    assert types == {"s": "Scalar", "phi": "Scalar", "T": "Matrix", "v": "Vector"}
    assert root.find(".//Geometry").get("GeometryType") == "XY"
    with h5py.File(tmp_path / "d.h5") as f:
        for item in root.iter("DataItem"):
            path = re.sub(r"^d\.h5:", "", item.text)
            assert tuple(int(k) for k in item.get("Dimensions").split()) == f[path].shape


@pytest.mark.parametrize("cache_dir_env", [False, True])
def test_numba_cache_dropped_when_a_sibling_source_changes(tmp_path, monkeypatch,
                                                          cache_dir_env):
    """A cached kernel inlines code from sibling files; numba only checks its own file. The
    guard deletes the package's cache when a source a kernel sees changed, and only then;
    with NUMBA_CACHE_DIR (the Makefile sets it) too, where numba's own naming puts it."""
    from numba.core.caching import _CacheLocator

    from common.numba_cache import cache_dir, drop_stale_cache

    root = tmp_path / "nc"
    if cache_dir_env:
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(root))
    else:
        monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "engine.py").write_text("import numba\nfrom .law import A\n")
    (pkg / "law.py").write_text("A = 1\n")
    (pkg / "cli.py").write_text("B = 1\n")
    where = cache_dir(str(pkg / "__init__.py"))
    assert where == (root / _CacheLocator.get_suitable_cache_subpath(str(pkg / "law.py"))
                     if cache_dir_env else pkg / "__pycache__")
    where.mkdir(parents=True)
    cached = where / "engine.kernel-10.py312.nbi"
    cached.write_text("stale")
    assert drop_stale_cache(str(pkg / "__init__.py")) and not cached.exists()
    cached.write_text("fresh")
    assert not drop_stale_cache(str(pkg / "__init__.py")) and cached.exists()
    (pkg / "cli.py").write_text("B = 2\n")  # no kernel sees it: the cache stays
    assert not drop_stale_cache(str(pkg / "__init__.py")) and cached.exists()
    (pkg / "law.py").write_text("A = 2\n")  # a file a kernel imports changed
    assert drop_stale_cache(str(pkg / "__init__.py")) and not cached.exists()


@pytest.mark.skipif(not (Path(sys.executable).parent / "mpirun").exists(),
                    reason="the venv's mpirun is missing")
def test_bad_input_under_mpirun_is_reported_once(tmp_path):
    """Every rank refuses the config (exit 2); only the launcher's rank 0 says why."""
    bad = tmp_path / "bad.toml"
    bad.write_text('engine = "lammps"\ndim = 2\n[loading]\npressure = -10.0\n')
    r = subprocess.run([str(Path(sys.executable).parent / "mpirun"), "-n", "2",
                        sys.executable, "-m", "dem", "run", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "loading.pressure" in lines[0], r.stderr
    assert not (tmp_path / "o").exists()
