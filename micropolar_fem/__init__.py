"""Plane-strain micropolar (Cosserat) elasto-plastic FEM in dolfinx (docs/design.md §6).

Public API: `config.load_config` / `config.build_config`, `run.run(cfg, out_dir)`,
`problems.biaxial_setup` / `problems.mesh_setup`, `solver.CosseratSolver`,
`verification.hole_problem` / `verification.shear_layer_problem`, `plot.plot_run`;
band measures and the band-width rule: `band.band_from_h5`, `band.normal_band_width`,
`band.PlasticStrainRecorder` (`run.run(..., on_step=rec)`), `band.internal_length_for_band_width`,
`band.element_size_for_band`.
"""

# h5py must be loaded before dolfinx.fem.petsc: the other order fails inside h5py with
# "ValueError: Not a datatype" (measured here with h5py 3.16 / dolfinx 0.11 wheels).
import h5py  # noqa: F401

from common.numba_cache import drop_stale_cache

drop_stale_cache(__file__)  # cached kernels inline code from sibling files
