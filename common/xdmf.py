"""XDMF 3 sidecars for point clouds stored in HDF5, so ParaView opens dem.h5 and homog.h5
(open the .xdmf; the particles or REV centroids are Polyvertex points with their fields).

Each frame is one uniform grid of a temporal collection; a field's DataItem Dimensions are
the dataset's shape, which ParaView checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.h5meta import atomic_write_text


@dataclass(frozen=True)
class Field:
    name: str                   # the attribute's name in ParaView
    path: str                   # dataset path inside the HDF5 file
    shape: tuple[int, ...] = () # per-point shape: () or (1,) scalar, (k,) vector, (a, b) tensor
    number_type: str = "Float"
    precision: int = 8


@dataclass(frozen=True)
class Frame:
    label: str
    time: float
    n_points: int
    geometry: str               # dataset path of the (n, gdim) coordinates
    gdim: int
    fields: tuple[Field, ...]


def attribute_type(shape: tuple[int, ...]) -> str:
    if len(shape) == 0 or shape == (1,):
        return "Scalar"
    if len(shape) == 1:
        return "Vector"
    return "Tensor" if shape == (3, 3) else "Matrix"


def _item(h5_name: str, path: str, dims: tuple[int, ...], number_type="Float",
          precision=8) -> str:
    d = " ".join(str(k) for k in dims)
    return (f'<DataItem Dimensions="{d}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{h5_name}:{path}</DataItem>')


def write_point_cloud_xdmf(xdmf_path: str | Path, h5_name: str, frames: list[Frame],
                           grid_name: str = "points") -> Path:
    """Write (atomically) the temporal point-cloud XDMF of `frames` stored in `h5_name`
    (the HDF5 file's name, relative to the .xdmf's folder)."""
    lines = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "  <Domain>",
             f'    <Grid Name="{grid_name}" GridType="Collection" CollectionType="Temporal">']
    for fr in frames:
        n = fr.n_points
        lines += [f'      <Grid Name="{fr.label}" GridType="Uniform">',
                  f'        <Time Value="{fr.time:.10g}"/>',
                  f'        <Topology TopologyType="Polyvertex" NumberOfElements="{n}" '
                  'NodesPerElement="1"/>',
                  f'        <Geometry GeometryType="{"XY" if fr.gdim == 2 else "XYZ"}">',
                  "          " + _item(h5_name, fr.geometry, (n, fr.gdim)),
                  "        </Geometry>"]
        for fd in fr.fields:
            lines += [f'        <Attribute Name="{fd.name}" '
                      f'AttributeType="{attribute_type(fd.shape)}" Center="Node">',
                      "          " + _item(h5_name, fd.path, (n, *fd.shape), fd.number_type,
                                           fd.precision),
                      "        </Attribute>"]
        lines.append("      </Grid>")
    lines += ["    </Grid>", "  </Domain>", "</Xdmf>"]
    out = Path(xdmf_path)
    atomic_write_text(out, "\n".join(lines) + "\n")
    return out
