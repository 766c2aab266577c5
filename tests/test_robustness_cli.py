"""Bad input to the homogenisation, micropolar_fem, comparison and workflows command lines:
exit status 2, one line naming the file or field, never a traceback, nothing written.
(The DEM's cases: tests/dem/test_dem_robustness.py.)"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "comparison"))
from cmp_helpers import write_fem_h5, write_homog_h5  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent / "workflows"))
from wf_helpers import write_dem_h5  # noqa: E402

DAMAGES = ["empty", "random", "truncated"]


def damaged(path: Path, damage: str, good: Path) -> Path:
    data = good.read_bytes()
    path.write_bytes({"empty": b"", "random": np.random.default_rng(5).bytes(len(data)),
                      "truncated": data[: len(data) // 2]}[damage])
    return path


def exit2(main, argv, capsys, *needles) -> str:
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]
    assert len(err) == 1 and err[0].startswith("error:"), err
    for n in needles:
        assert str(n) in err[0], (n, err[0])
    return err[0]


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def goods(tmp_path_factory):
    d = tmp_path_factory.mktemp("goods")
    write_dem_h5(d / "dem.h5")
    write_homog_h5(d / "homog.h5")
    write_fem_h5(d / "fem.h5")
    return d


# ------------------------------------------------------------------ homogenisation
@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("verb", ["run", "study"])
def test_homogenisation_refuses_a_damaged_dem_h5(tmp_path, capsys, goods, damage, verb):
    from homogenisation.cli import main

    bad = damaged(tmp_path / "dem.h5", damage, goods / "dem.h5")
    out = tmp_path / "o" / "homog.h5"
    argv = ([verb, str(bad), "--out", str(out)]
            + (["--frame", "0"] if verb == "study" else ["--quiet"]))
    exit2(main, argv, capsys, bad)
    assert listing(tmp_path) == ["dem.h5"]


@pytest.mark.parametrize("damage", DAMAGES)
def test_homogenisation_plot_refuses_a_damaged_homog_h5(tmp_path, capsys, goods, damage):
    from homogenisation.cli import main

    bad = damaged(tmp_path / "homog.h5", damage, goods / "homog.h5")
    exit2(main, ["plot", str(bad), "--out", str(tmp_path / "figs" / "m.png")], capsys, bad)
    assert listing(tmp_path) == ["homog.h5"]


def test_homogenisation_refuses_an_unwritable_out(tmp_path, capsys, goods):
    from homogenisation.cli import main

    (tmp_path / "f").write_text("")
    exit2(main, ["run", str(goods / "dem.h5"), "--out", str(tmp_path / "f" / "h.h5")],
          capsys, "--out", "is a file")
    assert listing(tmp_path) == ["f"]


# ------------------------------------------------------------------ comparison
@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("which", ["homog", "fem"])
def test_comparison_refuses_a_damaged_input(tmp_path, capsys, goods, damage, which):
    from comparison.cli import main

    bad = damaged(tmp_path / f"{which}.h5", damage, goods / f"{which}.h5")
    homog = bad if which == "homog" else goods / "homog.h5"
    fem = bad if which == "fem" else goods / "fem.h5"
    exit2(main, ["run", str(homog), str(fem), "--out", str(tmp_path / "cmp")], capsys, bad)
    assert listing(tmp_path) == [f"{which}.h5"]


def test_comparison_refuses_an_unwritable_out(tmp_path, capsys, goods):
    from comparison.cli import main

    (tmp_path / "f").write_text("")
    exit2(main, ["run", str(goods / "homog.h5"), str(goods / "fem.h5"), "--out",
                 str(tmp_path / "f" / "cmp")], capsys, "--out")
    assert listing(tmp_path) == ["f"]


# ------------------------------------------------------------------ micropolar_fem
@pytest.mark.parametrize("damage", DAMAGES)
def test_fem_plot_refuses_a_damaged_fem_h5_and_creates_no_folder(tmp_path, capsys, goods,
                                                                 damage):
    from micropolar_fem.__main__ import main

    bad = damaged(tmp_path / "fem.h5", damage, goods / "fem.h5")
    exit2(main, ["plot", str(bad), "--out", str(tmp_path / "figs")], capsys, bad)
    assert listing(tmp_path) == ["fem.h5"]


@pytest.mark.parametrize("damage", DAMAGES)
def test_fem_resume_refuses_a_damaged_checkpoint(tmp_path, capsys, goods, damage):
    from micropolar_fem.__main__ import main

    step = tmp_path / "run" / "checkpoint" / "step-000004"
    step.mkdir(parents=True)
    damaged(step / "state.h5", damage, goods / "fem.h5")
    before = listing(tmp_path)
    exit2(main, ["resume", str(tmp_path / "run")], capsys, step / "state.h5")
    assert listing(tmp_path) == before


def test_fem_run_refuses_an_unwritable_out(tmp_path, capsys):
    from micropolar_fem.__main__ import main

    (tmp_path / "f").write_text("")
    exit2(main, ["run", "biaxial", "--quick", "--out", str(tmp_path / "f" / "o"), "--quiet"],
          capsys, "--out", "is a file")
    assert listing(tmp_path) == ["f"]


# ------------------------------------------------------------------ workflows
@pytest.mark.parametrize("setting, field", [
    ("dem_mono2d.scene.material.E_n=-1", "dem_mono2d.scene.material.E_n"),
    ("dem_poly2d.scene.packing.d_min=0", "dem_poly2d.scene.packing.d_min"),
    ("homog_mono2d.rev_size=0.1", "homog_mono2d.rev_size"),
    ("calibrate_mono2d.calibration.fem.n_steps=0",
     "calibrate_mono2d.calibration.fem.n_steps"),
    ("calibrate_poly2d.calibration.overrides.loading.n_steps=0",
     "calibrate_poly2d.calibration.overrides.loading.n_steps"),
    ("compare_mono2d.cut='diagonal'", "compare_mono2d.cut"),
])
def test_workflow_validates_every_stage_config_before_any_stage(tmp_path, capsys, setting,
                                                                field):
    from workflows.cli import main

    exit2(main, ["run", "paper", "--size", "tiny", "--out", str(tmp_path / "wf"), "--set",
                 setting], capsys, field)
    assert listing(tmp_path) == []


def test_workflow_refuses_an_unwritable_out(tmp_path, capsys):
    from workflows.cli import main

    (tmp_path / "f").write_text("")
    exit2(main, ["run", "paper", "--size", "tiny", "--out", str(tmp_path / "f" / "wf")],
          capsys, "--out")
    assert listing(tmp_path) == ["f"]


def test_workflow_refuses_a_folder_another_workflow_runs(tmp_path):
    import subprocess

    from common.outdir import hold

    out = tmp_path / "wf"
    with hold(out):      # held here; a second workflow (another process) is refused
        p = subprocess.run([sys.executable, "-m", "workflows", "run", "paper", "--size",
                            "tiny", "--out", str(out)], capture_output=True, text=True,
                           cwd=Path(__file__).resolve().parents[1])
        assert listing(tmp_path) == ["wf", "wf/.lock"]    # the refused run wrote nothing
    assert p.returncode == 2 and "in use by another run" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert listing(tmp_path) == []     # the holder made the folder and wrote nothing: removed
