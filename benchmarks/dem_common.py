"""Shared helpers of the dem_* benchmarks: timing statistics, JSON + markdown output.
Importing it sets the engine's threading-layer order, as `python -m dem` does."""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import dem

dem.prefer_openmp()

RESULTS = Path(__file__).resolve().parent / "results"
# the peer scene's initial-state files (written by benchmarks/dem_peers.py, read by the others)
PEER_DATA = Path(tempfile.gettempdir()) / "dem-peers-data"


LOADS: list[float] = []  # 1-min load averages sampled during the run (sample_load)


def sample_load() -> float:
    """Record the 1-minute load average now (call it around every timed run)."""
    LOADS.append(os.getloadavg()[0])
    return LOADS[-1]


def machine_note() -> str:
    """The machine and how busy it was during the benchmark (the VMs are noisy)."""
    loads = LOADS or [os.getloadavg()[0]]
    return (f"{platform.node()} {os.cpu_count()} cores, 1-min load average "
            f"{min(loads):.1f}-{max(loads):.1f} (median {statistics.median(loads):.1f}) "
            f"over {len(loads)} samples during the run (min and median of repeats reported)")


def timed(fn, repeats: int):
    """Run fn() `repeats` times; returns (min, median, all) wall times in s."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), times


def write_results(name: str, payload: dict, table_header: list[str], rows: list[list]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = dict(payload, machine=machine_note(), load_samples=list(LOADS),
                   created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    (RESULTS / f"{name}.json").write_text(json.dumps(payload, indent=1, default=float))
    lines = ["| " + " | ".join(table_header) + " |",
             "|" + "---|" * len(table_header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    md = f"# {name}\n\n{machine_note()}\n\n" + "\n".join(lines) + "\n"
    (RESULTS / f"{name}.md").write_text(md)
    print(md)
    return RESULTS / f"{name}.md"
