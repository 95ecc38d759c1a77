"""Scale-aware invertibility of the matrices that close algebraic loops (I - K D22, D22 of inv).

A condition-number threshold on the whole matrix rejects sound problems: a series connection
with a feed-through of 1e11 gives the unit-triangular I - K D22 = [[I, -1e11], [0, I]] (cond
1e22, determinant 1), and diag(1e-7, 1e7) is as invertible as the identity.  Instead:

1. permute to block-triangular form: the strongly connected components of the graph of the
   matrix's non-zero off-diagonal entries (scipy.sparse.csgraph).  Its determinant is the
   product of the diagonal blocks' determinants, so only loops (components of size > 1) and
   the diagonal entries can make it singular; a series or parallel connection has no loop,
   every component is one entry and that entry is 1.
2. decide each diagonal block on a row/column-equilibrated copy (Ruiz scaling, which makes the
   test invariant to the units of the channels): singular where its smallest singular value is
   below RTOL times the size of what was subtracted to form it (for I - K D: |I| + |K D|, so
   1 - 1e6 * 1e-6 counts as zero; for inv(D): |D|, so only an exactly singular block does).
The inverse itself is computed on the equilibrated matrix."""
from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components

RTOL = 1e-12  # a block whose equilibrated smallest singular value is below RTOL * its scale is singular


def _ruiz(X, sweeps=30):
    """Row and column scalings r, c (positive) such that r[:, None] * |X| * c[None, :] has
    rows and columns of max-norm ~1 (Ruiz 2001); zero rows/columns keep scale 1."""
    A = np.abs(X)
    r, c = np.ones(X.shape[0]), np.ones(X.shape[1])
    for _ in range(sweeps):
        S = r[:, None] * A * c[None, :]
        rm, cm = S.max(axis=1, initial=0.0), S.max(axis=0, initial=0.0)
        rm, cm = np.where(rm > 0, rm, 1.0), np.where(cm > 0, cm, 1.0)
        if np.all(np.abs(rm - 1) < 1e-3) and np.all(np.abs(cm - 1) < 1e-3):
            break
        r, c = r / np.sqrt(rm), c / np.sqrt(cm)
    return r, c


def singular_blocks(X, scale):
    """Indices of the diagonal blocks (strongly connected components) of the square X that are
    singular relative to the entrywise magnitude matrix ``scale`` (same shape)."""
    n = X.shape[0]
    off = (X != 0) & ~np.eye(n, dtype=bool)
    ncomp, labels = connected_components(off, directed=True, connection="strong")
    bad = []
    for k in range(ncomp):
        idx = np.flatnonzero(labels == k)
        B, S = X[np.ix_(idx, idx)], np.abs(scale[np.ix_(idx, idx)])
        if len(idx) == 1:
            if abs(B[0, 0]) <= RTOL * S[0, 0] or B[0, 0] == 0:
                bad.append(idx)
            continue
        r, c = _ruiz(B)
        Be, Se = r[:, None] * B * c[None, :], r[:, None] * S * c[None, :]
        if np.linalg.svd(Be, compute_uv=False)[-1] <= RTOL * max(np.linalg.norm(Se, 2), 1e-300):
            bad.append(idx)
    return bad


def checked_inverse(X, scale):
    """X^-1, or None if X is singular in the sense of singular_blocks."""
    X = np.asarray(X)
    if X.shape[0] == 0:
        return X.copy()
    if singular_blocks(X, scale):
        return None
    r, c = _ruiz(X)
    # X = R^-1 Xe C^-1  =>  X^-1 = C Xe^-1 R
    return c[:, None] * np.linalg.inv(r[:, None] * X * c[None, :]) * r[None, :]
