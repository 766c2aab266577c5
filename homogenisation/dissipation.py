"""Frictional-dissipation density of an REV (the `dissipation` band indicator of comparison).

dem.h5 stores per contact row the frictional work accumulated since the contact formed
(docs/design.md §4, `dissipation`). Per particle, a particle-particle contact (kind 0) gives half
of its work to each of its two particles and a wall/platen contact (kind 1) all of it to its
particle (membrane links and pressure rows carry no friction). The REV density is

    D_R = Σ_{p ∈ REV members} d_p / V_R        [N mm / mm³ = N/mm²]

with V_R the REV's stress volume, so a contact inside the REV counts once, one on its boundary
half. With a reference frame the work is the increment since that frame, contact by contact
(a contact alive in both frames: its difference; one formed after the reference: all of its
work), like u and φ. Work of contacts that opened between the two frames is not in either
frame's rows: D_R is a lower bound of the dissipation in the interval.
"""

from __future__ import annotations

import numpy as np

from .demfile import KIND_PARTICLE, KIND_WALL


def _contact_keys(pair: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """One int per contact (unordered pair + kind), comparable across frames."""
    a = np.minimum(pair[:, 0], pair[:, 1])
    b = np.maximum(pair[:, 0], pair[:, 1])
    off = 1 << 31   # wall ids are small negative numbers
    return ((a + off) << 33) ^ ((b + off) << 2) ^ kind.astype(np.int64)


def contact_work_increment(pair, kind, work, pair_ref=None, kind_ref=None, work_ref=None):
    """Frictional work of each contact row since the reference frame (rows of `pair`)."""
    work = np.asarray(work, float)
    if pair_ref is None or len(pair_ref) == 0:
        return work.copy()
    k_now = _contact_keys(np.asarray(pair, np.int64), np.asarray(kind))
    k_ref = _contact_keys(np.asarray(pair_ref, np.int64), np.asarray(kind_ref))
    order = np.argsort(k_ref)
    k_sorted, w_sorted = k_ref[order], np.asarray(work_ref, float)[order]
    pos = np.minimum(np.searchsorted(k_sorted, k_now), len(k_sorted) - 1)
    found = k_sorted[pos] == k_now
    return work - np.where(found, w_sorted[pos], 0.0)


def particle_dissipation(n_particles: int, pair, kind, work) -> np.ndarray:
    """Frictional work per particle (half of each particle contact, all of a wall contact)."""
    pair = np.asarray(pair, np.int64)
    kind = np.asarray(kind)
    work = np.asarray(work, float)
    d = np.zeros(n_particles)
    pp = (kind == KIND_PARTICLE) & (pair[:, 1] >= 0)
    np.add.at(d, pair[pp, 0], 0.5 * work[pp])
    np.add.at(d, pair[pp, 1], 0.5 * work[pp])
    wall = kind == KIND_WALL
    np.add.at(d, pair[wall, 0], work[wall])
    return d


def rev_dissipation(d_particle: np.ndarray, members: dict, volume) -> np.ndarray:
    """D_R = Σ members d_p / V_R, members as the CSR of rev.build_revs (slot r holds
    idx[start[r]:start[r] + count[r]]); NaN where V_R is not a positive number."""
    start, count, idx = members["start"], members["count"], members["idx"]
    R = len(count)
    slot = np.repeat(np.arange(R), np.diff(start))
    used = np.arange(len(idx)) - start[slot] < count[slot]
    sums = np.bincount(slot[used], weights=d_particle[idx[used]], minlength=R)
    V = np.asarray(volume, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isfinite(V) & (V > 0), sums / V, np.nan)
