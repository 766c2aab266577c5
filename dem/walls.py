"""Boundaries: rigid infinite planes (fixed walls and displacement-controlled platens,
docs/design.md §3) and periodic box axes.

A wall is a point on the plane and the unit normal pointing into the domain. Wall w
translates by velocity[w]*dt every step; its id in contact lists is -(w+1). The contact law
is the particle-particle law with the wall's radius taken as infinite (r* = r).

friction[w] multiplies the law's mu0 and mu at wall w (default 1); 0 makes the wall smooth:
no tangential force and no tangential history there (the plane-strain walls normal to e3 of
the 3-d biaxial test).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

FIXED, PLATEN = 0, 1


class WallPlanes(NamedTuple):
    """The walls as the force kernel reads them (Walls.kernel_view)."""

    point: np.ndarray  # (W, D)
    normal: np.ndarray  # (W, D) unit, into the domain
    velocity: np.ndarray  # (W, D)
    friction: np.ndarray  # (W,) factor on mu0, mu


@dataclass
class Walls:
    point: np.ndarray  # (W, D)
    normal: np.ndarray  # (W, D) unit, into the domain
    velocity: np.ndarray  # (W, D) prescribed translation velocity
    kind: np.ndarray  # (W,) uint8: 0 fixed wall, 1 platen
    force: np.ndarray  # (W, D) force exerted BY the particles ON each wall, last step
    friction: np.ndarray | None = None  # (W,) factor on mu0 and mu (None: 1; 0: smooth)

    def __post_init__(self):
        self.point = np.ascontiguousarray(self.point, dtype=np.float64)
        self.normal = np.ascontiguousarray(self.normal, dtype=np.float64)
        nrm = np.linalg.norm(self.normal, axis=1) if len(self.normal) else np.ones(0)
        if np.any(nrm <= 0):
            raise ValueError("wall normals must be non-zero")
        self.normal = self.normal / nrm[:, None] if len(self.normal) else self.normal
        self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float64)
        self.kind = np.ascontiguousarray(self.kind, dtype=np.uint8)
        self.force = np.ascontiguousarray(self.force, dtype=np.float64)
        w = self.point.shape[0]
        fr = np.ones(w) if self.friction is None else np.asarray(self.friction, np.float64)
        if fr.shape != (w,):
            raise ValueError(f"walls.friction has shape {fr.shape}; allowed: ({w},)")
        for k, f in enumerate(fr):
            if not (math.isfinite(f) and f >= 0.0):
                raise ValueError(f"walls.friction[{k}] = {f!r}; allowed: finite >= 0")
        self.friction = np.ascontiguousarray(fr)

    @property
    def n(self) -> int:
        return self.point.shape[0]

    @property
    def dim(self) -> int:
        return self.point.shape[1]

    @property
    def kernel_view(self) -> WallPlanes:
        return WallPlanes(self.point, self.normal, self.velocity, self.friction)

    @classmethod
    def planes(cls, points, normals, kinds=None, friction=None) -> Walls:
        """Fixed planes (or platens by kind); friction: per-wall factor on mu0, mu."""
        points = np.array(points, dtype=np.float64, ndmin=2)
        normals = np.array(normals, dtype=np.float64, ndmin=2)
        w, d = points.shape
        kinds = np.zeros(w, np.uint8) if kinds is None else np.asarray(kinds, np.uint8)
        if friction is not None and np.ndim(friction) == 0:
            friction = np.full(w, friction, dtype=np.float64)
        return cls(point=points, normal=normals, velocity=np.zeros((w, d)), kind=kinds,
                   force=np.zeros((w, d)), friction=friction)

    @classmethod
    def empty(cls, dim: int) -> Walls:
        z = np.zeros((0, dim))
        return cls(point=z, normal=z.copy(), velocity=z.copy(), kind=np.zeros(0, np.uint8),
                   force=z.copy())


@dataclass
class PeriodicBox:
    """A simulation box periodic along the axes with periodic[k] (the others may have
    walls or be open). A pair interacts through its nearest image; positions are not
    wrapped (they stay continuous, like LAMMPS's unwrapped coordinates)."""

    lo: np.ndarray  # (D,) mm
    hi: np.ndarray  # (D,) mm
    periodic: np.ndarray  # (D,) bool

    def __post_init__(self):
        self.lo = np.asarray(self.lo, dtype=np.float64).reshape(-1)
        self.hi = np.asarray(self.hi, dtype=np.float64).reshape(-1)
        self.periodic = np.asarray(self.periodic, dtype=bool).reshape(-1)
        if not self.lo.shape == self.hi.shape == self.periodic.shape:
            raise ValueError(f"box lo, hi, periodic have shapes {self.lo.shape}, "
                             f"{self.hi.shape}, {self.periodic.shape}; allowed: equal")
        for k in np.nonzero(self.periodic)[0]:
            if not (math.isfinite(self.lo[k]) and math.isfinite(self.hi[k])
                    and self.hi[k] > self.lo[k]):
                raise ValueError(f"box axis {k}: lo = {self.lo[k]!r}, hi = {self.hi[k]!r}; "
                                 "allowed: finite, hi > lo")

    @property
    def period(self) -> np.ndarray:
        """(D,) box length along the periodic axes, 0 along the others."""
        return np.where(self.periodic, self.hi - self.lo, 0.0)
