"""Plane-strain micropolar (Cosserat) elasto-plastic FEM in dolfinx (DESIGN.md §6).

Public API: `config.load_config` / `config.build_config`, `run.run(cfg, out_dir)`,
`problems.biaxial_setup` / `problems.mesh_setup`, `solver.CosseratSolver`,
`verification.hole_problem` / `verification.shear_layer_problem`, `plot.plot_run`.
"""

# h5py must be loaded before dolfinx.fem.petsc: the other order fails inside h5py with
# "ValueError: Not a datatype" (measured here with h5py 3.16 / dolfinx 0.11 wheels).
import h5py  # noqa: F401
