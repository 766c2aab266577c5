"""Plane-strain micropolar (Cosserat) elasto-plastic FEM in dolfinx (DESIGN.md §6)."""
