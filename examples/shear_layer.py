"""The elastic micropolar shear layer with clamped rotations: convergence to the closed form.

A layer 0 < y < H is sheared by moving its top by U; u and the micro-rotation phi vanish at
the bottom, phi also at the top. Away from the clamped faces phi follows the continuum
rotation; within a boundary layer of width l/N it is held back, which stiffens the layer:
the apparent shear modulus (closed form, docs/micropolar_fem.md)

    G_app = mu / [1 - N^2 tanh(w H/2) / (w H/2)],   w = N / l,

exceeds mu (here by 13 %). The solver (P2 displacement, P1 rotation) converges at rate 2
in the L2 errors of u1 and phi and in G_app; the set-up of the problem (a structured mesh,
Dirichlet data on three boundaries, the top reaction) is
`micropolar_fem.verification.shear_layer_problem`, a dozen lines on the solver API.

Run:  python examples/shear_layer.py
"""

import dolfinx_solver  # noqa: F401  (loads the MPI library before dolfinx)
import numpy as np

from micropolar_fem.verification import shear_layer_problem

H, L, N_COUPLING = 1.0, 0.1, np.sqrt(1 / 3)   # mm, mm, coupling number


def main(sizes=(4, 8, 16, 32)) -> dict:
    rows = [shear_layer_problem(n, H=H, l=L, N=N_COUPLING) for n in sizes]
    for r in rows:
        print(f"n = {r['n']:3d} ({r['dofs']:5d} dofs): error u1 {r['err_u1']:.2e}, "
              f"phi {r['err_phi']:.2e}, G_app {r['G_app']:.6f} (exact {r['G_exact']:.6f}, "
              f"{r['err_G']:+.1e})")
    err = np.array([[r["err_u1"], r["err_phi"], abs(r["err_G"])] for r in rows])
    rate = np.log2(err[:-1] / err[1:])
    print("rates per halving of h (u1, phi, G_app):", np.round(rate, 2).tolist())
    return {"rows": rows, "rate": rate}


if __name__ == "__main__":
    main()
