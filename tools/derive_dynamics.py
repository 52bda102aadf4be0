"""Re-derive the closed-form PUMA 600 (joints 1-3) dynamics with sympy (provenance for dynamics.py).

Paul's formulation: D_ij = sum_{p >= max(i, j)} tr(dT_p/dq_j J_p dT_p/dq_i^T), g_i = -sum_p m_p g^T dT_p/dq_i r_p,
with J_p the 4x4 pseudo-inertia of link p about its own frame origin. Prints D and g in terms of the link
data; ``puma_plant.dynamics.ArmModel`` lumps these into constants. Needs ``pip install sympy`` (not a
project dependency). Run: ``python tools/derive_dynamics.py`` (about 15 s).
"""

import sympy as sp

q = sp.symbols("q1:4")
qd = sp.symbols("qd1:4")
d2, a2, grav = sp.symbols("d2 a2 g0", positive=True)
m = sp.symbols("m1:4")
cx = sp.symbols("cx1:4")
cy = sp.symbols("cy1:4")
cz = sp.symbols("cz1:4")
Jxx = sp.symbols("Jxx1:4")
Jyy = sp.symbols("Jyy1:4")
Jzz = sp.symbols("Jzz1:4")
dh = [(0, 0, -sp.pi / 2), (d2, a2, 0), (0, 0, sp.pi / 2)]


def A(th, d, a, al):
    return sp.Matrix(
        [
            [sp.cos(th), -sp.sin(th) * sp.cos(al), sp.sin(th) * sp.sin(al), a * sp.cos(th)],
            [sp.sin(th), sp.cos(th) * sp.cos(al), -sp.cos(th) * sp.sin(al), a * sp.sin(th)],
            [0, sp.sin(al), sp.cos(al), d],
            [0, 0, 0, 1],
        ]
    )


T = []
Tc = sp.eye(4)
for i, (d, a, al) in enumerate(dh):
    Tc = sp.simplify(Tc * A(q[i], d, a, al))
    T.append(Tc)
Jp = [
    sp.Matrix(
        [
            [Jxx[i], 0, 0, m[i] * cx[i]],
            [0, Jyy[i], 0, m[i] * cy[i]],
            [0, 0, Jzz[i], m[i] * cz[i]],
            [m[i] * cx[i], m[i] * cy[i], m[i] * cz[i], m[i]],
        ]
    )
    for i in range(3)
]
U = [[T[p].diff(q[j]) for j in range(3)] for p in range(3)]
D = sp.zeros(3, 3)
for i in range(3):
    for j in range(3):
        D[i, j] = sp.expand(sp.simplify(sum((U[p][j] * Jp[p] * U[p][i].T).trace() for p in range(max(i, j), 3))))
gv = sp.Matrix([0, 0, -grav, 0])
G = [
    sp.expand(sp.simplify(-sum(m[p] * (gv.T * U[p][i] * sp.Matrix([cx[p], cy[p], cz[p], 1]))[0] for p in range(3))))
    for i in range(3)
]
for i in range(3):
    for j in range(i, 3):
        print(f"D{i + 1}{j + 1} =", sp.trigsimp(D[i, j]))
for i in range(3):
    print(f"g{i + 1} =", sp.trigsimp(G[i]))
