"""Leaf utilities shared by every stage: config validation, file metadata, atomic HDF5
output, progress lines. `common` imports none of the pipeline packages, so the dependency
rule of docs/design.md §1 (dem and micropolar_fem import no other stage) still holds."""
