"""Per-REV frictional-dissipation density (homogenisation/dissipation.py): the particle split
conserves the work, the REV density equals a brute-force sum over its contacts, the
reference frame gives contact-by-contact increments, and `run` writes it to homog.h5."""

import h5py
import numpy as np
import pytest
from homog_helpers import (
    contact_points,
    frame_dict,
    hex_lattice,
    near_contacts,
    wall_rows,
    write_dem_h5,
)

from homogenisation import homogenise, homogenise_frame, run
from homogenisation.dissipation import contact_work_increment, particle_dissipation


def lattice_rows():
    x, r = hex_lattice(12, 12)
    pp = near_contacts(x, r)
    wp, wpt = wall_rows(x, r)
    pair = np.vstack([pp, wp])
    point = np.vstack([contact_points(x, r, pp), wpt])
    kind = np.r_[np.zeros(len(pp)), np.ones(len(wp))].astype(np.uint8)
    return x, r, pair, point, kind


def test_particle_split_conserves_the_work():
    x, r, pair, _, kind = lattice_rows()
    work = np.random.default_rng(1).uniform(0, 2, len(pair))
    d = particle_dissipation(len(x), pair, kind, work)
    assert d.sum() == pytest.approx(work.sum(), rel=1e-13)
    assert np.all(d >= 0)


def test_rev_density_is_the_sum_over_its_contacts_per_volume():
    """Brute force: a contact counts (members among its particles)/2, a wall row fully if
    its particle is a member; divided by the REV's stress volume."""
    x, r, pair, point, kind = lattice_rows()
    rng = np.random.default_rng(2)
    work = rng.uniform(0, 1, len(pair))
    force = np.zeros((len(pair), 2))
    centres = np.array([0, 40, 66, 77, 143])
    out = homogenise(x, r, np.zeros(len(x)), pair, kind, force, point, u=np.zeros_like(x),
                     d=1.0, centres=centres, thickness=1.0, dissipation=work)
    mem = out["_members"]
    for k in range(len(centres)):
        ids = set(mem["idx"][mem["start"][k]: mem["start"][k] + mem["count"][k]].tolist())
        tot = 0.0
        for (a, b), kd, w in zip(pair, kind, work, strict=True):
            if kd == 1:
                tot += w * (a in ids)
            else:
                tot += 0.5 * w * ((a in ids) + (b in ids))
        if out["valid"][k]:
            assert out["dissipation"][k] == pytest.approx(tot / out["volume"][k], rel=1e-12)
        else:
            assert np.isnan(out["dissipation"][k])


def test_increment_is_contact_by_contact_since_the_reference():
    pair = np.array([[0, 1], [1, 2], [2, -1], [3, 4]])
    kind = np.array([0, 0, 1, 0], np.uint8)
    now = np.array([5.0, 2.0, 7.0, 1.5])
    # reference: (1, 0) is the same contact stored the other way round; (3, 4) formed later;
    # (5, 6) opened in between; (2, -1) as a membrane link (kind 2) is a different row
    pair_ref = np.array([[1, 0], [2, 1], [5, 6], [2, -1]])
    kind_ref = np.array([0, 0, 0, 2], np.uint8)
    ref = np.array([3.0, 2.0, 9.0, 4.0])
    inc = contact_work_increment(pair, kind, now, pair_ref, kind_ref, ref)
    np.testing.assert_allclose(inc, [2.0, 0.0, 7.0, 1.5])
    np.testing.assert_allclose(contact_work_increment(pair, kind, now), now)


def test_run_writes_the_incremental_density_and_x0_gives_the_total(tmp_path):
    """Two frames: the reference carries work w0 on every contact, the later one w0 + dw
    inside a horizontal strip: the density (reference frame 0) is zero outside the strip and
    the x0 reference (no frame) gives the total."""
    x, r, pair, point, kind = lattice_rows()
    w0 = np.full(len(pair), 0.3)
    strip = np.abs(point[:, 1]) < 1.5
    dw = np.where(strip, 1.0, 0.0)
    fr = [frame_dict(x, np.zeros(len(x)), pair, np.zeros((len(pair), 2)), point, kind,
                     t=float(k), dissipation=w0 + k * dw) for k in (0, 1)]
    src = write_dem_h5(tmp_path / "dem.h5", r, fr, 2, thickness=1.0)
    out = run(src, tmp_path / "homog.h5", frames="last", reference="0", progress=False)
    with h5py.File(out) as f:
        g = f["frames/000001"]
        D, y, ok = g["dissipation"][()], g["x"][()][:, 1], g["valid"][()]
    assert np.all(D[ok & (np.abs(y) > 3.5)] == 0.0)      # REVs (d = 1) away from the strip
    assert np.all(D[ok & (np.abs(y) < 0.5)] > 0.0)
    tot = homogenise_frame(src, 1, reference="x0")
    inc = homogenise_frame(src, 1, reference=0)
    far = tot["valid"] & (np.abs(tot["x"][:, 1]) > 3.5)
    # away from the strip the total is the reference's uniform work: 0.3 × (work per
    # particle / V), the increment zero
    assert np.all(tot["dissipation"][far] > 0) and np.all(inc["dissipation"][far] == 0)
    np.testing.assert_allclose(inc["dissipation"][tot["valid"]],
                               homogenise_frame(src, 1, reference="previous")["dissipation"][
                                   tot["valid"]], rtol=1e-12)
