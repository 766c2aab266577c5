"""The shared config validation and atomic output behave as the conventions promise."""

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
