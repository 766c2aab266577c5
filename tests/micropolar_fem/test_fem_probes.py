"""Probes: user-defined points and lines in the config, evaluated in the cells that hold them
(u, phi by Function.eval; quadrature-point fields by the cell's linear fit), written to
fem.h5 per output step, shown by `plot`; the stress concentration at a hole read through a
probe; and the config checks."""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from common.config import ConfigError
from micropolar_fem.config import build_config, probe_points

ROOT = Path(__file__).resolve().parents[2]


def cli(*args):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "micropolar_fem", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, env=env, timeout=600)


def block_msh(path: Path, W=10.0, H=20.0, size=2.0, order=1) -> Path:
    """W x H block: symmetry_x at x = 0, symmetry_y at y = 0, load at y = H, x = W free."""
    import gmsh

    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("b")
    gmsh.model.occ.addRectangle(0, 0, 0, W, H)
    gmsh.model.occ.synchronize()
    groups = {}
    for _, c in gmsh.model.getEntities(1):
        x, y, _ = gmsh.model.occ.getCenterOfMass(1, c)
        name = ("symmetry_x" if abs(x) < 1e-9 else "symmetry_y" if abs(y) < 1e-9
                else "load" if abs(y - H) < 1e-9 else None)
        if name:
            groups.setdefault(name, []).append(c)
    for k, (name, ids) in enumerate(groups.items(), start=1):
        gmsh.model.addPhysicalGroup(1, ids, k, name=name)
    gmsh.model.addPhysicalGroup(2, [1], 9, name="domain")
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.model.mesh.generate(2)
    if order > 1:
        gmsh.model.mesh.setOrder(order)
    gmsh.write(str(path))
    gmsh.finalize()
    return path


LAM, MU = 600.0, 400.0


def test_uniaxial_patch_probes_exact_through_cli(tmp_path):
    """Plane-strain uniaxial stress on a quarter block (mirror planes x = 0 and y = 0, top
    displaced): u1 = e11 x, u2 = e22 y, T22 = const, everything else zero. A point probe at
    an arbitrary point, one on the corner vertex and a line across the mesh read the closed
    form to the solver tolerance at every output step; `plot` draws them."""
    msh = block_msh(tmp_path / "block.msh")
    d = 0.1
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[material]\nmodel = "elastic"\nlam = {LAM}\nmu = {MU}\np0 = 0.0\n'
                   '[bc]\nload_u = ["free", -0.1]\n[loading]\nn_steps = 2\n'
                   '[output]\nfields = false\n'
                   '[probes.inner]\npoint = [3.3, 7.7]\n'
                   '[probes.corner]\npoint = [0.0, 0.0]\n'
                   '[probes.diagonal]\nline = [[0.0, 0.0], [10.0, 20.0]]\nn = 17\n')
    out = tmp_path / "o"
    r = cli("run", "--mesh", msh, "--config", cfg, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    e22 = -d / 20.0
    e11 = -LAM * e22 / (LAM + 2 * MU)
    T22 = LAM * e11 + (LAM + 2 * MU) * e22
    with h5py.File(out / "fem.h5") as f:
        assert f.attrs["format_version"] == "1.1"
        assert list(f["probes/diagonal/step"]) == [0, 1, 2]
        for name in ("inner", "corner", "diagonal"):
            g = f["probes"][name]
            pts, t = g["points"][:], g["load_factor"][:]
            assert g.attrs["kind"] == ("line" if name == "diagonal" else "point")
            assert g["T"].shape == (3, len(pts), 2, 2)
            for k in range(3):
                u_ex = t[k] * np.column_stack([e11 * pts[:, 0], e22 * pts[:, 1]])
                assert np.allclose(g["u"][k], u_ex, rtol=0, atol=1e-9 * d)
                T_ex = np.zeros((len(pts), 2, 2))
                T_ex[:, 1, 1] = t[k] * T22
                assert np.allclose(g["T"][k], T_ex, rtol=0, atol=1e-8 * abs(T22))
                assert np.allclose(g["eps"][k][:, 1, 1], t[k] * e22, rtol=1e-8)
                assert np.allclose(g["phi"][k], 0.0, atol=1e-12)
                assert np.all(g["dissipation"][k] == 0.0)
        assert f["probes/diagonal/points"].shape == (17, 2)
    r = cli("plot", out)
    assert r.returncode == 0, r.stderr
    assert (out / "fem_probes.png").stat().st_size > 10_000


def test_linear_rule_is_exact_for_a_linear_stress_field():
    """Pure bending, u1 = c x y, u2 = -c (x^2 + nu/(1 - nu) y^2) / 2 with phi = -c x (the
    macro-rotation): an exact micropolar solution (no skew stress, constant couple stress
    m1 = -B c) with T11 = 4 mu (lam + mu) / (lam + 2 mu) c y, linear across each cell. With
    the exact displacement and rotation on the boundary the P2 / P1 solution is exact, and
    the probes' linear rule reads T11 at any point; the cell mean (the fem.h5 grid) cannot."""
    import ufl  # noqa: F401  (dolfinx set-up order: tests/conftest.py)
    from dolfinx import fem
    from dolfinx import mesh as dmesh
    from mpi4py import MPI

    from micropolar_fem import elastic
    from micropolar_fem.material import Material
    from micropolar_fem.output import PointSampler
    from micropolar_fem.solver import CosseratSolver

    c, l = 1e-3, 0.5
    msh = dmesh.create_rectangle(MPI.COMM_WORLD, [[0.0, -2.0], [6.0, 2.0]], [9, 7],
                                 dmesh.CellType.triangle)
    s = CosseratSolver(msh, Material(elastic.constitutive_update,
                                     elastic.pack_params(LAM, MU, 100.0, l),
                                     elastic.HISTORY_SIZE, name="elastic"))
    nu = LAM / (2 * (LAM + MU))
    V, _ = s.W.sub(0).collapse()
    S, _ = s.W.sub(1).collapse()
    u_ex, phi_ex = fem.Function(V), fem.Function(S)
    u_ex.interpolate(lambda x: np.vstack([c * x[0] * x[1],
                                          -c * (x[0]**2 + nu / (1 - nu) * x[1]**2) / 2]))
    phi_ex.interpolate(lambda x: -c * x[0])
    msh.topology.create_connectivity(1, 2)
    facets = dmesh.exterior_facet_indices(msh.topology)
    for i, f in ((0, u_ex), (1, phi_ex)):
        dofs = fem.locate_dofs_topological((s.W.sub(i), f.function_space), 1, facets)
        s.bcs.append(fem.dirichletbc(f, dofs, s.W.sub(i)))
    s.finalize()
    assert s.newton().converged
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(0, 6, 40), rng.uniform(-2, 2, 40)])
    pts[:3] = [[0.0, -2.0], [3.0, 0.0], [6.0, 2.0]]  # corners and a vertex inside
    E_ps = 4 * MU * (LAM + MU) / (LAM + 2 * MU)
    lin = PointSampler(s, pts, rule="linear").sample()
    mean = PointSampler(s, pts, rule="cell_mean").sample()
    scale = E_ps * c * 2
    assert np.allclose(lin["T"][:, 0, 0], E_ps * c * pts[:, 1], rtol=0, atol=1e-8 * scale)
    assert np.allclose(lin["T"][:, 1, 1], 0.0, atol=1e-8 * scale)
    assert np.allclose(lin["M"][:, 0], -4 * MU * l**2 * c, rtol=1e-8)
    assert np.allclose(lin["phi"], -c * pts[:, 0], rtol=0, atol=1e-12)
    assert np.allclose(lin["u"][:, 0], c * pts[:, 0] * pts[:, 1], rtol=0, atol=1e-12)
    assert np.abs(mean["T"][:, 0, 0] - E_ps * c * pts[:, 1]).max() > 0.05 * scale


@pytest.mark.parametrize("order", [1, 2])
def test_hole_stress_concentration_through_a_probe(tmp_path, order):
    """The quarter plate with a hole (a = 1, l = 1, N = 0.9), meshed by gmsh at order 1 or 2
    and run through the CLI: T11 at (0, a) read by a probe is the Kaloni-Ariman SCF within
    the discretisation error (0.5 % at h = 0.1 a, benchmarks/results/fem_hole_scf.md), on
    the second-order mesh too (curved cells on the hole, P2 geometry in the field files)."""
    from mpi4py import MPI

    from micropolar_fem.closed_forms import hole_scf
    from micropolar_fem.mesh import plate_with_hole_mesh

    a, l, N, nu, mu = 1.0, 1.0, 0.9, 0.3, 1000.0
    path = tmp_path / f"hole{order}.msh"
    plate_with_hole_mesh(a, 60.0, 0.1, 6.0, 0.5, MPI.COMM_SELF, order=order, msh_file=path)
    lam, mu_c = 2 * mu * nu / (1 - 2 * nu), mu * N**2 / (1 - N**2)
    cfg = tmp_path / "hole.toml"
    cfg.write_text(f'[material]\nmodel = "elastic"\nlam = {lam}\nmu = {mu}\nmu_c = {mu_c}\n'
                   f'l = {l}\np0 = 0.0\n[bc]\ntraction = [1.0, 0.0]\n[loading]\nn_steps = 1\n'
                   f'[output]\ngrid_spacing = 2.0\n[probes.edge]\npoint = [0.0, {a}]\n'
                   f'[probes.ligament]\nline = [[0.0, {a}], [0.0, 5.0]]\nn = 9\n')
    out = tmp_path / "o"
    r = cli("run", "--mesh", path, "--config", cfg, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(out / "fem.h5") as f:
        assert f.attrs["complete"]
        scf = f["probes/edge/T"][-1, 0, 0, 0]
        ligament = f["probes/ligament/T"][-1][:, 0, 0]
    assert abs(scf / hole_scf(a, l, N, nu) - 1) < 5e-3
    assert np.all(np.diff(ligament) < 0) and ligament[-1] > 1.0  # decays towards S = 1
    assert (out / "fields.xdmf").is_file() and (out / "fields.h5").is_file()
    with h5py.File(out / "fields.h5") as f:  # geometry of the mesh's order: 3 or 6 nodes
        assert f["Mesh/mesh/topology"].shape[1] == (3 if order == 1 else 6)


def test_probe_outside_a_user_mesh_refused_before_any_output(tmp_path):
    msh = block_msh(tmp_path / "block.msh", size=5.0)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[material]\nmodel = "elastic"\n[bc]\nload_u = ["free", -0.1]\n'
                   '[probes.far]\npoint = [30.0, 5.0]\n')
    out = tmp_path / "o"
    r = cli("run", "--mesh", msh, "--config", cfg, "--out", out)
    assert r.returncode == 2
    assert "probes.far.point" in r.stderr and "inside the mesh" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


@pytest.mark.parametrize("probes,field", [
    ({"a": {"point": [1.0]}}, "probes.a.point"),
    ({"a": {"point": [1.0, "x"]}}, "probes.a.point"),
    ({"a": {"point": [1.0, 2.0], "line": [[0, 0], [1, 1]]}}, "probes.a"),
    ({"a": {}}, "probes.a"),
    ({"a": {"point": [1.0, 2.0], "n": 3}}, "probes.a.n"),
    ({"a": {"line": [[0, 0], [1, 1]], "n": 1}}, "probes.a.n"),
    ({"a": {"line": [[0, 0]]}}, "probes.a.line"),
    ({"a": {"pont": [1.0, 2.0]}}, "probes.a.pont"),
    ({"a b": {"point": [1.0, 2.0]}}, "probes.a b"),
    ({"a": [1.0, 2.0]}, "probes.a"),
    ({"a": {"point": [50.0, 2.0]}}, "probes.a.point"),   # off the 40.5 mm wide specimen
    ({"a": {"line": [[0, 0], [1, 1]], "n": 200_000}}, "probes.a.n"),
])
def test_bad_probe_config_names_the_field(probes, field):
    with pytest.raises(ConfigError) as err:
        build_config({"probes": probes})
    assert err.value.field == field


def test_probe_points_of_a_line():
    cfg = build_config({"probes": {"cut": {"line": [[0.0, 10.0], [40.0, 10.0]], "n": 5},
                                   "p": {"point": [1.0, 2.0]}}})
    pp = probe_points(cfg)
    assert pp["cut"]["kind"] == "line" and pp["p"]["kind"] == "point"
    assert np.allclose(pp["cut"]["points"], [[0, 10], [10, 10], [20, 10], [30, 10], [40, 10]])
    assert pp["p"]["points"].shape == (1, 2)
    default = build_config({"probes": {"cut": {"line": [[0.0, 0.0], [1.0, 1.0]]}}})
    assert len(probe_points(default)["cut"]["points"]) == 51
