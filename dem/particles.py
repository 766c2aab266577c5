"""Rigid spherical particles as a struct of arrays (docs/design.md §3).

2-d scenes are spheres whose centres move in the x1-x2 plane and rotate about e3 only:
positions have D = 2 columns and angular quantities R = 1 column; mass and inertia are those
of the sphere in both cases. `group` is 0 for interior grains and 1 for membrane grains (set
by the biaxial module). The 3-d orientation quaternion is integrated only where a scene asks
for it (`quat` not None, `Particles.spheres(..., orientation=True)`): no output reads it, and
it was a quarter of a loose packing's step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Particles:
    x: np.ndarray  # (N, D) centres
    v: np.ndarray  # (N, D) velocities
    omega: np.ndarray  # (N, R) angular velocities, R = 1 (2-d, about e3) or 3
    phi: np.ndarray  # (N, R) accumulated rotation, sum of omega*dt (homogenisation input)
    radius: np.ndarray  # (N,)
    mass: np.ndarray  # (N,)
    inertia: np.ndarray  # (N,) 2/5 m r^2, also in 2-d (the grains are spheres)
    group: np.ndarray  # (N,) uint8: 0 interior, 1 membrane
    quat: np.ndarray | None  # (N, 4) orientation (w, x, y, z), 3-d, if tracked (else None)
    x0: np.ndarray  # (N, D) reference positions (u = x - x0)

    def __post_init__(self):
        for name in ("x", "v", "omega", "phi", "radius", "mass", "inertia", "x0"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float64))
        self.group = np.ascontiguousarray(self.group, dtype=np.uint8)
        if self.quat is not None:
            self.quat = np.ascontiguousarray(self.quat, dtype=np.float64)
        n, d = self.x.shape
        if d not in (2, 3):
            raise ValueError(f"particles.x has {d} columns; allowed: 2 or 3")
        r = 1 if d == 2 else 3
        for name, shape in (("v", (n, d)), ("omega", (n, r)), ("phi", (n, r)),
                            ("radius", (n,)), ("mass", (n,)), ("inertia", (n,)),
                            ("group", (n,)), ("x0", (n, d))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"particles.{name} has shape {getattr(self, name).shape}; "
                                 f"allowed: {shape}")
        if self.quat is not None and (d == 2 or self.quat.shape != (n, 4)):
            raise ValueError(f"particles.quat has shape {self.quat.shape}; allowed: None or "
                             f"(N, 4) = {(n, 4)} in 3-d, None in 2-d")
        if np.any(self.radius <= 0) or np.any(self.mass <= 0):
            raise ValueError("particle radii and masses must be > 0")

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @classmethod
    def spheres(cls, x, radius, density, v=None, omega=None,
                orientation: bool = False) -> Particles:
        """Spheres of the given radii and density (t/mm^3), at rest unless v/omega given;
        orientation: also track the 3-d orientation quaternion (from the identity)."""
        x = np.array(x, dtype=np.float64, ndmin=2)
        n, d = x.shape
        rdim = 1 if d == 2 else 3
        radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)).copy()
        density = np.broadcast_to(np.asarray(density, dtype=np.float64), (n,))
        mass = density * (4.0 / 3.0) * np.pi * radius**3
        inertia = 0.4 * mass * radius**2
        v = np.zeros((n, d)) if v is None else np.array(v, dtype=np.float64).reshape(n, d)
        omega = (np.zeros((n, rdim)) if omega is None
                 else np.array(omega, dtype=np.float64).reshape(n, rdim))
        quat = None
        if d == 3 and orientation:
            quat = np.zeros((n, 4))
            quat[:, 0] = 1.0
        return cls(x=x, v=v, omega=omega, phi=np.zeros((n, rdim)), radius=radius, mass=mass,
                   inertia=inertia, group=np.zeros(n, np.uint8), quat=quat, x0=x.copy())
