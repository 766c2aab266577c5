"""The standard peer scene (docs/performance.md 'Peer scene') run by this engine and, in
the same benchmark run, by LIGGGHTS and LAMMPS through the peer harness's run_peers.sh
(a folder with SCENE.md, run_peers.sh and common/gen_scene.py, given by --peers DIR or the
environment variable DEM_PEERS_DIR; it is not part of this repository).

The project reads the same scene_*.data files (LAMMPS data format, SI) and converts them to
mm-N-s-t. It runs two contact laws (the scene's linear-spring variant; closest peer
`lammps-linear`), both with E_n = E* = 38461.5 N/mm^2 (same Hertz spring, pair and wall),
E_t = k_t = 2.0e6 N/m = 2000 N/mm, mu0 = mu = 0.5, gravity 9810 mm/s^2, dt = 1e-7 s,
skin 0.1 mm:
  paper:        the paper's law (docs/design.md §3) at matched constants;
  restitution:  ContactParams(damping="restitution", restitution=0.5), LIGGGHTS' damping.
What differs (stated in the output):
  - paper law: constant D_n = gamma_n of LIGGGHTS at the dense overlap delta0 = 2 um
    (gamma_n = 2 sqrt(5/6)|beta| sqrt(2 E* sqrt(R* delta) m*)), the peers' gamma_n grows
    with delta^(1/4); no tangential dashpot (the peers have gamma_t); normal force clamped
    >= 0 (peers not);
  - restitution law: the peers' gamma_n and gamma_t, unclamped f_n; the slip return map is
    LAMMPS' (LIGGGHTS drops the dashpot while sliding); k_t linear (lammps-linear; LIGGGHTS
    and lammps use the Mindlin k_t = 8 G* a);
  - both: xi projection keeps |xi| (like LAMMPS; LIGGGHTS projects only), lever arm
    R - delta/2 (LAMMPS; LIGGGHTS R).
End states compared: Z_pp, Z_all (same definition as the peer harness's common/count_contacts.py) and the
translational kinetic energy at the last step (the peers' thermo `ke` is translational
only), as ratios to lammps-linear; the project's rotational KE is shown too.

Threads: the engine runs a step on one thread below dem.engine.serial_below() particles even
when 2 threads are asked for (parallel start-up costs more than it saves there); the
"kernels" column says how many threads ran.

usage (one command; about 25 min for 3 repeats on the quiet 2-core machine):
  python benchmarks/dem_peers.py --peers DIR [--repeats 3] [--sizes 1000 8000 64000]
      [--laws paper restitution] [--threads 1 2] [--no-peers] [--scenes dense loose]
It writes benchmarks/results/dem_peers.{json,md} (one current result: a partial run
replaces it).
"paired (median)": the median over repeats of LIGGGHTS/this within a repeat (the two runs
are adjacent in time, so a change of the host's speed between repeats cancels).
"""


from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dem_common import PEER_DATA, sample_load, write_results  # noqa: E402
from dem.contact_laws import ContactParams  # noqa: E402
from dem.engine import Simulation  # noqa: E402
from dem.particles import Particles  # noqa: E402
from dem.walls import Walls  # noqa: E402

PEERS = os.environ.get("DEM_PEERS_DIR")  # the peer harness folder (--peers)
STEPS = {"dense": 2000, "loose": 5000}
E_STAR = 70e9 / (2 * (1 - 0.3**2)) * 1e-6  # N/mm^2
E_T = 2.0e6 * 1e-3  # N/mm
MU = 0.5
DT = 1.0e-7


def gamma_n_at(delta_mm, R=1.0, rho=2.65e-9, e=0.5):
    """LIGGGHTS' normal damping coefficient (N s/mm) of a pair at overlap delta."""
    m = rho * 4 / 3 * math.pi * R**3
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    S_n = 2 * E_STAR * math.sqrt(0.5 * R * delta_mm)
    return 2 * math.sqrt(5 / 6) * abs(beta) * math.sqrt(S_n * 0.5 * m)


def read_scene(path: Path):
    """LAMMPS data file (atom_style sphere: id type diameter density x y z; Velocities)
    -> mm, t/mm^3, mm/s, rad/s."""
    lines = path.read_text().splitlines()
    n = int(next(l for l in lines if l.endswith("atoms")).split()[0])
    a = lines.index("Atoms") + 2
    atoms = np.array([l.split() for l in lines[a:a + n]], dtype=float)
    b = lines.index("Velocities") + 2
    vel = np.array([l.split() for l in lines[b:b + n]], dtype=float)
    atoms = atoms[np.argsort(atoms[:, 0])]
    vel = vel[np.argsort(vel[:, 0])]
    x = atoms[:, 4:7] * 1e3
    r = 0.5 * atoms[:, 2] * 1e3
    rho = atoms[:, 3] * 1e-12
    return x, r, rho, vel[:, 1:4] * 1e3, vel[:, 4:7]


def law_params(law: str) -> ContactParams:
    if law == "restitution":
        return ContactParams(E_n=E_STAR, E_t=E_T, D_n=0.0, mu0=MU, mu=MU,
                             damping="restitution", restitution=0.5)
    return ContactParams(E_n=E_STAR, E_t=E_T, D_n=gamma_n_at(2e-3), mu0=MU, mu=MU)


def box_planes(L: float):
    """The six walls of the cube [0, L]^3: points and inward normals."""
    pts, nrm = [], []
    for d in range(3):
        e = np.zeros(3)
        e[d] = 1.0
        pts += [np.zeros(3), np.full(3, L)]
        nrm += [e, -e]
    return pts, nrm


def make_sim(scene: str, N: int, data_dir: Path, law: str = "paper",
             orientation: bool = False) -> Simulation:
    """The scene as a Simulation. No orientation quaternion by default: the peers'
    nve/sphere integrates none either (omega only)."""
    base = data_dir / f"scene_{scene}_{N}"
    x, r, rho, v, w = read_scene(base.with_suffix(".data"))
    L = json.loads(base.with_suffix(".json").read_text())["L"] * 1e3
    p = Particles.spheres(x, r, rho, v=v, omega=w, orientation=orientation)
    prm = law_params(law)
    sim = Simulation(p, Walls.planes(*box_planes(L)), prm, dt=DT, gravity=[0.0, 0.0, -9810.0],
                     skin=0.1)
    sim.box_L = L
    return sim


def end_state(sim: Simulation):
    """Z_pp, Z_all as the peer harness's common/count_contacts.py (centre distance < 2R, wall distance < R),
    the translational kinetic energy (J; the peers' thermo 'ke' is translational only, from
    compute temp) and the rotational one."""
    from scipy.spatial import cKDTree

    x, R, N = sim.particles.x, float(sim.particles.radius[0]), sim.particles.n
    pairs = cKDTree(x).query_pairs(2 * R, output_type="ndarray")
    n_pp = int(np.count_nonzero(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) < 2 * R))
    n_w = int(np.count_nonzero(x < R) + np.count_nonzero(sim.box_L - x < R))
    p = sim.particles
    ke = 0.5e-3 * float(np.sum(p.mass * np.sum(p.v**2, axis=1)))  # N mm -> J
    ke_rot = 0.5e-3 * float(np.sum(p.inertia * np.sum(p.omega**2, axis=1)))
    return 2 * n_pp / N, (2 * n_pp + n_w) / N, ke, ke_rot


def run_project_once(scene, N, data_dir, threads, law):
    """One timed run of the stepping loop (compiled beforehand); returns µs per
    particle-step (wall clock, like the peers' "Loop time"), the end state and the load
    average around the run."""
    import numba

    numba.set_num_threads(threads)
    sim = make_sim(scene, N, data_dir, law)
    sim.step(1)  # set-up evaluation and first list, like LAMMPS's setup
    load0 = sample_load()
    t0 = time.perf_counter()
    sim.step(STEPS[scene] - 1)
    loop_s = time.perf_counter() - t0
    load1 = sample_load()
    zpp, zall, ke, ke_rot = end_state(sim)
    return {"us": loop_s * 1e6 / (N * (STEPS[scene] - 1)), "Z_pp": zpp, "Z_all": zall,
            "ke_J": ke, "ke_rot_J": ke_rot, "builds": sim.neighbour_builds, "load": [load0, load1],
            "kernels": f"{sim.threads()} thr"}


def run_peers_once(scene, N, rep, data_dir, work, peers_dir):
    """The harness for one scene, size and repetition (interleaved with the project runs
    so that both see the same load on the shared machine)."""
    csv_path = work / "raw.csv"
    env = dict(os.environ, PY=sys.executable, PEERS_DATA=str(data_dir), PEERS_WORK=str(work),
               PEERS_CSV=str(csv_path))
    sample_load()
    subprocess.run(["bash", str(peers_dir / "run_peers.sh"), "-r", "1", "-f", str(rep), "-n",
                    str(N), "-s", scene], env=env, check=False)
    sample_load()


def collect_peers(work):
    csv_path = work / "raw.csv"
    out = {}
    if not csv_path.exists():
        return {}
    for row in csv.DictReader(csv_path.open()):
        key = (row["peer"], row["scene"], int(row["N"]))
        out.setdefault(key, []).append(row)
    res = {}
    for key, rows in out.items():
        us = [float(r["us_per_particle_step"]) for r in rows]
        log = work / "logs" / f"{key[0]}_{key[1]}_{key[2]}_r{rows[-1]['rep']}.log"
        res[key] = {"us_all": us, "us_min": min(us), "us_median": float(np.median(us)),
                    "Z_pp": float(rows[-1]["Z_pp"]), "Z_all": float(rows[-1]["Z_all"]),
                    "ke_J": peer_ke(log, STEPS[key[1]])}
    return res


def peer_ke(log: Path, steps: int):
    """Kinetic energy at the last timed step from the thermo table of a peer log."""
    if not log.exists():
        return math.nan
    for line in log.read_text().splitlines():
        w = line.split()
        if len(w) >= 3 and w[0] == str(steps) and re.fullmatch(r"[-+.eE0-9]+", w[2]):
            return float(w[2])
    return math.nan


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000, 64000])
    ap.add_argument("--scenes", nargs="+", default=["dense", "loose"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--laws", nargs="+", default=["paper", "restitution"],
                    choices=["paper", "restitution"])
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--peers", default=PEERS,
                    help="the peer harness folder (default: $DEM_PEERS_DIR)")
    ap.add_argument("--data", default=str(PEER_DATA), help="scene files (written once)")
    args = ap.parse_args(argv)
    peers_dir = Path(args.peers) if args.peers else None
    data_dir = Path(args.data)
    work = data_dir.parent / (data_dir.name + "-run")
    data_dir.mkdir(parents=True, exist_ok=True)
    n_for = {1000: 10, 8000: 20, 64000: 40}
    missing = [(scene, N) for scene in args.scenes for N in set(args.sizes) | {1000}
               if not (data_dir / f"scene_{scene}_{N}.data").exists()]
    if (missing or not args.no_peers) and (
            peers_dir is None or not (peers_dir / "common/gen_scene.py").is_file()):
        ap.error("--peers DIR (or DEM_PEERS_DIR) must name the peer harness folder holding "
                 "SCENE.md, run_peers.sh and common/gen_scene.py")
    for scene, N in missing:
        subprocess.run([sys.executable, str(peers_dir / "common/gen_scene.py"), scene,
                        str(n_for[N]), str(data_dir)], check=True, stdout=subprocess.DEVNULL)
    csv_path = work / "raw.csv"
    if csv_path.exists():
        csv_path.unlink()
    for law in args.laws:  # compile outside the timing (the peers' start-up is excluded too)
        sim = make_sim(args.scenes[0], 1000, data_dir, law)
        sim.step(10)
        sim.invalidate()  # the list rebuild and its history transfer too
        sim.step(10)
    proj = {}
    for rep in range(1, args.repeats + 1):
        for scene in args.scenes:
            for N in args.sizes:
                if not args.no_peers:
                    run_peers_once(scene, N, rep, data_dir, work, peers_dir)
                for law in args.laws:
                    for th in args.threads:
                        r = run_project_once(scene, N, data_dir, th, law)
                        proj.setdefault((scene, N, law, th), []).append(r)
                        print(f"project {law} ({th} thr, {r['kernels']}) {scene} {N} rep {rep}:"
                              f" {r['us']:.4f} µs/p-step, load {r['load'][1]:.1f}", flush=True)
    peers = {} if args.no_peers else collect_peers(work)
    results = []
    for scene in args.scenes:
        for N in args.sizes:
            for law in args.laws:
                for th in args.threads:
                    runs = proj[(scene, N, law, th)]
                    us = [r["us"] for r in runs]
                    results.append(dict(runs[-1], code=f"project {law} ({th} thr)", law=law,
                                        scene=scene, N=N, threads=th, us_all=us,
                                        us_min=min(us), us_median=float(np.median(us))))
            for peer in ("liggghts", "lammps", "lammps-linear"):
                if (peer, scene, N) in peers:
                    results.append(dict(peers[(peer, scene, N)], code=peer, scene=scene, N=N,
                                        threads=1, kernels="-"))
    write_tables(results, "dem_peers")


def write_tables(results, name="dem_peers"):
    """Speed-up vs LIGGGHTS and end-state ratios vs lammps-linear, JSON + markdown."""
    lig = {(r["scene"], r["N"]): r for r in results if r["code"] == "liggghts"}
    lin = {(r["scene"], r["N"]): r for r in results if r["code"] == "lammps-linear"}
    rows = []
    for r in results:
        ref = lig.get((r["scene"], r["N"]))
        r["speedup_vs_liggghts"] = ref["us_min"] / r["us_min"] if ref else math.nan
        # each repeat's peer run and project run are adjacent in time: their ratio, median
        # over the repeats, is less exposed to the host's speed changing between repeats
        same_reps = ref is not None and len(ref["us_all"]) == len(r["us_all"])
        pairs = ([a / b for a, b in zip(ref["us_all"], r["us_all"], strict=True)]
                 if same_reps else [])
        r["paired_vs_liggghts"] = float(np.median(pairs)) if pairs else math.nan
        e = lin.get((r["scene"], r["N"]))
        for k in ("Z_pp", "Z_all", "ke_J"):
            r[f"{k}_ratio"] = r[k] / e[k] if e and e[k] else math.nan
        rows.append([r["scene"], r["N"], r["code"], r["kernels"], f"{r['us_min']:.4f}",
                     f"{r['us_median']:.4f}", f"{r['speedup_vs_liggghts']:.2f}",
                     f"{r['paired_vs_liggghts']:.2f}",
                     f"{r['Z_pp']:.3f}", f"{r['Z_all']:.3f}", f"{r['ke_J']:.4g}",
                     f"{r['ke_rot_J']:.3g}" if "ke_rot_J" in r else "-",
                     f"{r['Z_pp_ratio']:.3f} / {r['Z_all_ratio']:.3f} / {r['ke_J_ratio']:.3g}"])
    write_results(name, {"results": results, "steps": STEPS, "dt": DT,
                                "project_constants": {"E_n": E_STAR, "E_t": E_T,
                                                      "D_n_paper": gamma_n_at(2e-3),
                                                      "mu": MU, "restitution": 0.5},
                                "differences": __doc__.split("What differs")[1]
                                .split("End states")[0].strip()},
                  ["scene", "N", "code", "kernels", "µs/particle-step min", "median",
                   "LIGGGHTS/this (min)", "paired (median)", "Z_pp", "Z_all", "KE transl. end (J)",
                   "KE rot. (J)", "Z_pp / Z_all / KE transl. vs lammps-linear"], rows)


if __name__ == "__main__":
    main()
