"""The biaxial test's consolidation and measures (paper §2.2, docs/design.md §3)."""

import numpy as np
import pytest
from dem_helpers import small_biaxial_cfg

from dem.biaxial import BiaxialTest, all_rows, inertia_number, love_weber_stress


@pytest.fixture(scope="module")
def consolidated(tmp_path_factory):
    test = BiaxialTest(small_biaxial_cfg(), tmp_path_factory.mktemp("cons"), progress=False)
    test.setup()
    test.open_writer()
    test.record()
    test.consolidate()
    yield test
    test.writer.abandon()


def test_consolidated_lateral_stress_from_contacts_equals_p(consolidated):
    """The stop criterion is the axial (platen) stress only; that the contact forces carry
    the membrane pressure p laterally follows from equilibrium (virial theorem)."""
    t = consolidated
    sim, spec = t.sim, t.spec
    rows = all_rows(sim, spec)
    sig = love_weber_stress(rows, sim.particles.x, spec.volume(sim))
    assert abs(sig[0, 0] - 20.0) / 20.0 < 0.02
    assert abs(t.history["axial_stress"][-1] - 20.0) / 20.0 < 0.005
    # an independent measure: the normal force transmitted across a vertical cut through the
    # middle, over the specimen height (per thickness h)
    x = sim.particles.x
    pair = rows["pair"]
    inner = (rows["kind"] == 0) & (pair[:, 1] >= 0)
    i, j = pair[inner, 0], pair[inner, 1]
    xc = 0.5 * (x[:, 0].min() + x[:, 0].max())
    cross_l = (x[i, 0] < xc) & (x[j, 0] >= xc)    # force on the left grain i, from the right
    cross_r = (x[i, 0] >= xc) & (x[j, 0] < xc)
    f = rows["force"][inner]
    fx = -f[cross_l, 0].sum() + f[cross_r, 0].sum()
    sigma_cut = fx / (spec.height(sim) * spec.h)
    assert abs(sigma_cut - 20.0) / 20.0 < 0.02


def test_consolidated_specimen_is_static(consolidated):
    t = consolidated
    assert t.unbalanced() < 0.02
    assert t.spec.membrane.events == []          # no membrane gap opened
    assert np.all(t.sim.particles.group[t.spec.membrane.members()] == 1)


def test_inertia_number_definition():
    # I = eps_rate d sqrt(rho/p): docs/design.md §3's example, dt 1e-5 s, m = 2e-3 t (d = 1 mm)
    rho = 2e-3 / (np.pi / 6)
    assert inertia_number(1e-7 / 1e-5, 1.0, rho, 20.0) == pytest.approx(1.0e-2 * np.sqrt(
        rho / 20.0))


def test_shearing_keeps_inertia_number_below_limit_and_loads_the_specimen(tmp_path):
    cfg = small_biaxial_cfg(loading={"final_strain": 0.01})
    test = BiaxialTest(cfg, tmp_path, progress=False)
    test.setup()
    test.open_writer()
    test.record()
    test.frame()
    test.run()
    h = test.history
    shear = np.array(h["stage"]) == 1
    assert np.max(np.array(h["inertia_number"])[shear]) < 1e-3
    assert np.max(np.array(h["inertia_number"])[shear]) == pytest.approx(
        cfg["loading"]["inertia_number"], rel=0.05)
    eps = np.array(h["axial_strain"])[shear]
    assert eps[-1] == pytest.approx(0.01, rel=0.02)
    sa = np.array(h["axial_stress"])[shear]
    assert sa[-1] > 25.0                          # the deviator builds up
    lat = np.array(h["lateral_stress"])[shear]
    assert np.all(np.abs(lat - 20.0) < 0.1 * 20.0)   # the membrane keeps the confinement


@pytest.mark.parametrize("nz", [3, 5])
def test_3d_plane_strain_consolidation_lateral_stress_equals_p(tmp_path, nz):
    """3-d FCC specimen between e3 walls: consolidation ends by its criteria (platen stress
    and unbalanced-force ratio), the membrane net's pressure (with its strips to the platens
    and walls) gives a lateral contact stress p, and the net is never re-identified. Five
    layers is the case that did not settle before: its net has layer-spanning diagonals that
    the old gap test (surface gap, not opening beyond the rest length) flagged at every
    check, re-identifying the net every 50 steps."""
    cfg = small_biaxial_cfg(dim=3, packing={"kind": "fcc", "nx": 6, "ny": 10, "nz": nz})
    test = BiaxialTest(cfg, tmp_path, progress=False)
    test.setup()
    test.open_writer()
    test.record()
    test.consolidate()
    sim, spec = test.sim, test.spec
    sig = love_weber_stress(all_rows(sim, spec), sim.particles.x, spec.volume(sim))
    test.writer.abandon()
    assert test.consolidation["unbalanced"] < cfg["loading"]["balance_tol"]
    assert abs(sig[0, 0] - 20.0) / 20.0 < 0.02
    assert abs(test.history["axial_stress"][-1] - 20.0) / 20.0 < 0.005
    assert spec.membrane.events == []
    # plane strain: the e3 walls carry the out-of-plane stress, and (smooth by default) no
    # in-plane force, which would otherwise carry part of the lateral load
    assert abs(sim.walls.force[2, 2]) > 0 and abs(sim.walls.force[3, 2]) > 0
    assert np.all(sim.walls.force[2:, :2] == 0.0)
    assert np.any(sim.walls.force[:2, 0] != 0.0)      # the platens stay rough


def test_divergence_keeps_last_good_frames_and_gives_a_diagnosis(tmp_path):
    import h5py

    from dem.engine import DivergenceError

    test = BiaxialTest(small_biaxial_cfg(), tmp_path, progress=False)
    test.setup()

    def poison(sim):             # a NaN appears in grain 7 at step 450
        if sim.step_count == 450:
            sim.particles.v[7, 0] = np.nan

    test.sim.hooks.append(poison)
    test.open_writer()
    test.record()
    test.frame()
    with pytest.raises(DivergenceError) as err:
        test.run()
    # stopped at the first check after the NaN (history_every = 100 steps), naming a grain
    assert err.value.step == 500 and err.value.particle >= 0 and "non-finite" in str(err.value)
    with h5py.File(tmp_path / "dem.h5") as f:
        assert f.attrs["status"].startswith("diverged") and "particle" in f.attrs["status"]
        assert len(f["frames"]) >= 1
        assert np.all(np.isfinite(f["frames/000000/x"][()]))
        assert np.all(np.isfinite(f["history/axial_stress"][()]))


@pytest.mark.parametrize("dim", [2, 3])
def test_grain_escaping_through_the_membrane_stops_the_run(tmp_path, dim):
    import h5py

    from dem.membrane import MembraneError

    over = {} if dim == 2 else {"dim": 3, "packing": {"kind": "fcc", "nx": 6, "ny": 10,
                                                       "nz": 3}}
    test = BiaxialTest(small_biaxial_cfg(**over), tmp_path, progress=False)
    test.setup()
    inner = int(np.flatnonzero(test.sim.particles.group == 0)[5])

    def leak(sim):               # grain `inner` appears 6 mm outside the left membrane
        if sim.step_count == 250:
            sim.particles.x[inner, 0] = sim.particles.x[:, 0].min() - 6.0

    test.sim.hooks.append(leak)
    test.open_writer()
    test.record()
    test.frame()
    with pytest.raises(MembraneError) as err:
        test.run()
    assert err.value.particle == inner and err.value.step == 300
    with h5py.File(tmp_path / "dem.h5") as f:
        assert "left the specimen" in f.attrs["status"]
