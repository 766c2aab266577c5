"""Rigid infinite planes: fixed walls and displacement-controlled platens (DESIGN.md §3).

A wall is a point on the plane and the unit normal pointing into the domain. Wall w
translates by velocity[w]*dt every step; its id in contact lists is -(w+1). The contact law
is the particle-particle law with the wall's radius taken as infinite (r* = r).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIXED, PLATEN = 0, 1


@dataclass
class Walls:
    point: np.ndarray  # (W, D)
    normal: np.ndarray  # (W, D) unit, into the domain
    velocity: np.ndarray  # (W, D) prescribed translation velocity
    kind: np.ndarray  # (W,) uint8: 0 fixed wall, 1 platen
    force: np.ndarray  # (W, D) force exerted BY the particles ON each wall, last step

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

    @property
    def n(self) -> int:
        return self.point.shape[0]

    @property
    def dim(self) -> int:
        return self.point.shape[1]

    @staticmethod
    def wall_id(w: int) -> int:
        return -(w + 1)

    @classmethod
    def planes(cls, points, normals, kinds=None) -> Walls:
        points = np.array(points, dtype=np.float64, ndmin=2)
        normals = np.array(normals, dtype=np.float64, ndmin=2)
        w, d = points.shape
        kinds = np.zeros(w, np.uint8) if kinds is None else np.asarray(kinds, np.uint8)
        return cls(point=points, normal=normals, velocity=np.zeros((w, d)), kind=kinds,
                   force=np.zeros((w, d)))

    @classmethod
    def empty(cls, dim: int) -> Walls:
        z = np.zeros((0, dim))
        return cls(point=z, normal=z.copy(), velocity=z.copy(), kind=np.zeros(0, np.uint8),
                   force=z.copy())
