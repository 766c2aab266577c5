"""A constitutive kernel (docs/file-formats.md 'Constitutive kernel') bound to the quadrature points.

`Material(kernel, params, history_size, zones)` calls the Numba kernel
`kernel(e, hist_old, params, s_out, C_out, hist_new, status_out)` once per zone: a zone is a
region (a predicate on the quadrature-point coordinates) with its own packed parameters, e.g.
the weak zone that triggers the biaxial shear band.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Material:
    kernel: Callable
    params: np.ndarray
    history_size: int
    zones: list[tuple[Callable[[np.ndarray], np.ndarray], np.ndarray]] = field(
        default_factory=list)  # (inside(x) -> bool mask, packed params)
    name: str = "material"
    time_slot: int | None = None  # index of the step's pseudo-time increment in params

    def set_time_increment(self, dtau: float) -> None:
        """Pseudo-time increment of the coming step, for a rate-dependent (viscous) kernel."""
        if self.time_slot is None:
            return
        for p in [self.params] + [p for _, p in self.zones]:
            p[self.time_slot] = dtau

    def bind(self, qpoints: np.ndarray) -> None:
        """Assign each quadrature point to a zone (later zones win)."""
        zone = np.zeros(len(qpoints), dtype=np.int64)
        for k, (inside, _) in enumerate(self.zones, start=1):
            zone[np.asarray(inside(qpoints), dtype=bool)] = k
        self.zone_of_point = zone
        self._index = [np.flatnonzero(zone == k) for k in range(len(self.zones) + 1)]

    def update(self, e, hist_old, s, C, hist_new, status) -> None:
        if len(self.zones) == 0 or len(self._index[0]) == len(e):
            self.kernel(e, hist_old, self.params, s, C, hist_new, status)
            return
        all_params = [self.params] + [p for _, p in self.zones]
        for idx, params in zip(self._index, all_params, strict=True):
            if len(idx) == 0:
                continue
            s_z, C_z = np.empty((len(idx), 6)), np.empty((len(idx), 6, 6))
            h_z, st_z = np.empty((len(idx), hist_old.shape[1])), np.empty(len(idx), np.int32)
            self.kernel(np.ascontiguousarray(e[idx]), np.ascontiguousarray(hist_old[idx]),
                        params, s_z, C_z, h_z, st_z)
            s[idx], C[idx], hist_new[idx], status[idx] = s_z, C_z, h_z, st_z
