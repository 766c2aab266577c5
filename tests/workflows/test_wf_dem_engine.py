"""A DEM stage on the LAMMPS engine: the scene's `engine` and `lammps.ranks` choose the
launch (`mpirun -n ranks`), everything downstream reads the same dem.h5."""

import sys
from pathlib import Path

import pytest

from workflows.paper import dem_scene, run_tool
from workflows.stages import StageContext

MPIRUN = Path(sys.executable).parent / "mpirun"


def test_scene_carries_the_engine_keys():
    scene = dem_scene("biaxial-2d-mono", "tiny", {"engine": "lammps",
                                                  "lammps": {"ranks": 2, "single_mu": True}})
    assert scene["engine"] == "lammps" and scene["lammps"]["ranks"] == 2


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_run_tool_launches_ranks_under_mpirun(tmp_path):
    ctx = StageContext("dem_mono2d", tmp_path, {}, {}, tmp_path, log=lambda s: None)
    code = ("import sys; from mpi4py import MPI; c = MPI.COMM_WORLD; "   # one write a line
            "sys.stdout.write(f'rank {c.rank} of {c.size}\\n')")
    run_tool(ctx, ["mpi4py.run", "-c", code], ranks=2)
    log = (tmp_path / "log.txt").read_text()
    assert "mpirun -n 2" in log and "rank 1 of 2" in log
