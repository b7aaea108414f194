"""Block-tridiagonal normal equations of MMG-O (Ahmad et al., T-RO 2017, Section VI-A; ref. [5]).

Every MMG-O factor couples the variables of one node or of two consecutive nodes (odometry and
the object's random walk from node k-1 to k; landmark, object and prior factors at one node).
With the variables ordered by node, ``J^T J`` is therefore block tridiagonal with blocks of size
``b = 3N + 3``: diagonal blocks ``D`` (K, b, b) and super-diagonal blocks ``U`` (K-1, b, b),
``U[k]`` coupling node k to node k+1. Assembling it from per-factor Jacobian blocks and solving
it costs O(K b^3), where a general sparse LU on the poses-then-objects order fills in the whole
object block (K 3 x K 3; see docs/pfuclt.md for the measured difference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Piece:
    """Whitened residuals of F factors of one kind and their Jacobian blocks.

    ``r`` (F, m); node ``ka`` (F,) with local variable indices ``ia`` (F, pa) into that node's
    block and Jacobian ``Ja`` (F, m, pa); for factors between nodes ``ka`` and ``ka + 1`` also
    ``ib`` (F, pb) and ``Jb`` (F, m, pb) of the second node.
    """

    r: np.ndarray
    ka: np.ndarray | None = None
    ia: np.ndarray | None = None
    Ja: np.ndarray | None = None
    ib: np.ndarray | None = None
    Jb: np.ndarray | None = None


def _block_index(k: np.ndarray, i: np.ndarray, j: np.ndarray, b: int) -> np.ndarray:
    """Flat index of entry (i, j) of block k in a (K, b, b) array: (F, p, q) from (F,), (F, p), (F, q)."""
    return (k[:, None, None] * b + i[:, :, None]) * b + j[:, None, :]


def accumulate(pieces: list[Piece], K: int, b: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Cost ``|r|^2`` and the node-ordered ``J^T J`` (D, U) and ``J^T r`` (K, b) of all pieces.

    One ``np.bincount`` per output over all factors: duplicate indices (many landmarks seen by
    one robot at one node) are summed, which a fancy-indexed ``+=`` would not do.
    """
    cost = 0.0
    d_idx, d_val, u_idx, u_val, g_idx, g_val = [], [], [], [], [], []
    for p in pieces:
        cost += float(np.sum(p.r**2))
        sides = [(p.ka, p.ia, p.Ja)] + ([(p.ka + 1, p.ib, p.Jb)] if p.Jb is not None else [])
        for k, i, J in sides:
            d_idx.append(_block_index(k, i, i, b).ravel())
            d_val.append((J.transpose(0, 2, 1) @ J).ravel())
            g_idx.append((k[:, None] * b + i).ravel())
            g_val.append((J.transpose(0, 2, 1) @ p.r[:, :, None]).ravel())
        if p.Jb is not None:
            u_idx.append(_block_index(p.ka, p.ia, p.ib, b).ravel())
            u_val.append((p.Ja.transpose(0, 2, 1) @ p.Jb).ravel())

    def total(idx, val, size):
        if not idx:
            return np.zeros(size)
        return np.bincount(np.concatenate(idx), np.concatenate(val), minlength=size)

    D = total(d_idx, d_val, K * b * b).reshape(K, b, b)
    U = total(u_idx, u_val, max(K - 1, 0) * b * b).reshape(max(K - 1, 0), b, b)
    g = total(g_idx, g_val, K * b).reshape(K, b)
    return cost, D, U, g


def solve_block_tridiagonal(D: np.ndarray, U: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solve ``A x = g`` for symmetric block-tridiagonal A: diagonal D (K, b, b), upper U (K-1, b, b).

    Block cyclic reduction, vectorised over blocks: the odd nodes are eliminated all at once
    (each couples only to its two even neighbours), which leaves a block-tridiagonal Schur
    complement on the even nodes, solved recursively; the odd nodes are then recovered by back
    substitution. log2(K) levels of batched ``np.linalg.solve`` and matmuls, O(K b^3) in all,
    instead of K Python iterations of the block Thomas algorithm. For SPD A (the damped
    normal equations) this is Gaussian elimination in a different order, hence stable.
    """
    K, b = D.shape[0], D.shape[1]
    if K == 1:
        return np.linalg.solve(D[0], g[0])[None]
    # Odd node o = 2i + 1 couples to even nodes 2i (block U[2i]) and 2i + 2 (U[2i + 1], if any).
    left, right = U[0::2], U[1::2]
    nO, nR = len(left), len(right)  # odd nodes; those with a right neighbour
    rhs = np.zeros((nO, b, 2 * b + 1))
    rhs[:, :, :b] = left.transpose(0, 2, 1)
    rhs[:nR, :, b : 2 * b] = right
    rhs[:, :, 2 * b] = g[1::2]
    sol = np.linalg.solve(D[1::2], rhs)  # D_o^-1 [U_{o-1}^T, U_o, g_o]
    XL, XR, Xg = sol[:, :, :b], sol[:nR, :, b : 2 * b], sol[:, :, 2 * b]
    D2, g2 = D[0::2].copy(), g[0::2].copy()  # Schur complement on the even nodes
    D2[:nO] -= left @ XL
    g2[:nO] -= np.einsum("fij,fj->fi", left, Xg)
    rt = right.transpose(0, 2, 1)
    D2[1 : nR + 1] -= rt @ XR
    g2[1 : nR + 1] -= np.einsum("fij,fj->fi", rt, Xg[:nR])
    x = np.empty_like(g)
    xe = x[0::2] = solve_block_tridiagonal(D2, -(left[:nR] @ XR), g2)  # new coupling (o-1, o+1)
    xo = Xg - np.einsum("fij,fj->fi", XL, xe[:nO])
    xo[:nR] -= np.einsum("fij,fj->fi", XR, xe[1 : nR + 1])
    x[1::2] = xo
    return x


def block_tridiagonal_dense(D: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The dense (K b, K b) matrix of blocks D and U (for tests and small problems)."""
    K, b = D.shape[0], D.shape[1]
    A = np.zeros((K * b, K * b))
    for k in range(K):
        A[k * b : (k + 1) * b, k * b : (k + 1) * b] = D[k]
        if k + 1 < K:
            A[k * b : (k + 1) * b, (k + 1) * b : (k + 2) * b] = U[k]
            A[(k + 1) * b : (k + 2) * b, k * b : (k + 1) * b] = U[k].T
    return A
