"""Interleaved A/B of two versions of the DEM engine in one process, on the peer scene.

The VMs change speed by up to 2-3x within minutes (other tenants), so two versions timed in
separate runs cannot resolve a few per cent. Here both versions are imported side by side
(their dem/ folders copied into WORK as the packages dem_ref and dem_new), each steps its
own copy of the scene, and the two advance in alternating segments of SEG steps (the order
swapped every segment): both see the same host in every pair of segments. Reported: the
min, median and quartiles of new/ref over all segment pairs (CPU time), and whether the two
trajectories ended with the same bits. Only the engine core is used (engine, contact laws,
integrator, neighbours: they import each other relatively; common/ from this tree).

usage:
  python benchmarks/dem_ab.py REF [--new DIR] [--scene loose [dense]] [--n 1000]
      [--steps 5000] [--seg 100] [--repeats 3] [--law paper [restitution]] [--work DIR]
REF is a git revision of this repository (its dem/ is extracted) or a directory holding
dem/; --new defaults to this working tree. The first run of a version compiles it (minutes);
the copies keep their Numba cache between runs.
"""

from __future__ import annotations

import argparse
import filecmp
import importlib
import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.dem_common import PEER_DATA, sample_load, write_results  # noqa: E402
from benchmarks.dem_peers import DT, STEPS, box_planes, law_params, read_scene  # noqa: E402

DATA = PEER_DATA


def sync_package(src_dem: Path, dest: Path) -> None:
    """dest/ <- the .py files of src_dem/ (unchanged files are left alone, so the copy's
    Numba cache survives; dem/__init__ drops it when a source changed)."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in src_dem.glob("*.py"):
        d = dest / f.name
        if not d.exists() or not filecmp.cmp(f, d, shallow=False):
            shutil.copyfile(f, d)
    for d in dest.glob("*.py"):
        if not (src_dem / d.name).exists():
            d.unlink()


def source_of(ref: str, work: Path, package: str = "dem") -> Path:
    """A directory holding package/: REF itself, or REF's package/ extracted from git into
    work/src-ref (replaced on every run)."""
    p = Path(ref)
    if (p / package).is_dir():
        return p
    src = work / "src-ref"
    shutil.rmtree(src, ignore_errors=True)
    src.mkdir(parents=True)
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", ref, package], check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(src, filter="data")
    return src


def make_sim(pkg: str, scene: str, n: int, law: str):
    """The peer scene (benchmarks/dem_peers.make_sim) built with package pkg's classes."""
    eng = importlib.import_module(pkg + ".engine")
    par = importlib.import_module(pkg + ".particles")
    wal = importlib.import_module(pkg + ".walls")
    cl = importlib.import_module(pkg + ".contact_laws")
    base = DATA / f"scene_{scene}_{n}"
    x, r, rho, v, w = read_scene(base.with_suffix(".data"))
    L = json.loads(base.with_suffix(".json").read_text())["L"] * 1e3
    p = par.Particles.spheres(x, r, rho, v=v, omega=w, orientation=False)
    lp = law_params(law)
    prm = cl.ContactParams(**{k: getattr(lp, k) for k in lp.__dataclass_fields__})
    sim = eng.Simulation(p, wal.Walls.planes(*box_planes(L)), prm, dt=DT,
                         gravity=[0.0, 0.0, -9810.0], skin=0.1)
    sim.step(1)
    sim.invalidate()  # a list rebuild before the timing: its kernels load or compile here
    sim.step(1)
    return sim


def ab(scene: str, law: str, a) -> list:
    """One case: repeats x (alternating segments of the two versions); the table row."""
    steps = a.steps or STEPS[scene]
    ratios, t_ref, t_new, same = [], 0.0, 0.0, True
    for _ in range(a.repeats):
        ref, new = make_sim("dem_ref", scene, a.n, law), make_sim("dem_new", scene, a.n, law)
        ref.step(a.seg)  # first segment untimed: a rebuild may load or compile kernels
        new.step(a.seg)
        sample_load()
        for k in range((steps - 1) // a.seg - 1):
            t = {}
            for name, s in (("ref", ref), ("new", new))[:: 1 if k % 2 == 0 else -1]:
                t0 = time.process_time()
                s.step(a.seg)
                t[name] = time.process_time() - t0
            ratios.append(t["new"] / t["ref"])
            t_ref += t["ref"]
            t_new += t["new"]
        same &= ref.particles.x.tobytes() == new.particles.x.tobytes()
    q = np.percentile(ratios, [25, 50, 75])
    per = a.n * a.seg * len(ratios)
    row = [scene, law, a.n, len(ratios), f"{min(ratios):.3f}", f"{q[1]:.3f}",
           f"{q[0]:.3f}-{q[2]:.3f}", f"{t_ref * 1e6 / per:.4f}", f"{t_new * 1e6 / per:.4f}",
           "yes" if same else "no"]
    print(row, flush=True)
    return row, ratios


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref")
    ap.add_argument("--new", default=str(ROOT))
    ap.add_argument("--scene", nargs="+", choices=["dense", "loose"], default=["loose"])
    ap.add_argument("--n", type=int, choices=[1000, 8000, 64000], default=1000)
    ap.add_argument("--steps", type=int, default=None,
                    help="default: the scene's (docs/performance.md)")
    ap.add_argument("--seg", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--law", nargs="+", choices=["paper", "restitution"], default=["paper"])
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "dem-ab"),
                    help="where the two versions are copied (default: the temp folder)")
    a = ap.parse_args(argv)
    for scene in a.scene:
        if not (DATA / f"scene_{scene}_{a.n}.data").exists():
            print(f"scene file {DATA}/scene_{scene}_{a.n}.data missing: run "
                  "benchmarks/dem_peers.py once (it writes the scene files)", file=sys.stderr)
            return 2
    work = Path(a.work)
    sync_package(source_of(a.ref, work) / "dem", work / "dem_ref")
    sync_package(Path(a.new) / "dem", work / "dem_new")
    sys.path.insert(0, str(work))
    import numba

    numba.set_num_threads(1)
    rows, ratios = [], {}
    for scene in a.scene:
        for law in a.law:
            row, ratios[f"{scene} {law}"] = ab(scene, law, a)
            rows.append(row)
    args = dict(vars(a), new="this working tree" if Path(a.new).resolve() == ROOT else a.new,
                work="(temporary)")
    write_results("dem_ab", {"args": args, "ratios": ratios},
                  ["scene", "law", "N", "segment pairs", "new/ref min", "new/ref median",
                   "quartiles", "ref us/p-step", "new us/p-step", "same bits"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
