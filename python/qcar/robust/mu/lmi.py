"""The D-G upper bound as an LMI (cvxpy, optional): refinement and benchmark baseline."""
from __future__ import annotations

import warnings

import numpy as np

from .structure import BlockStructure, MuInputError, Scalings
from .upper import _certified


def _try_lmi(M, st, lo, hi):
    """LMI refinement if cvxpy is installed; returns (beta, scalings) only when it tightens
    the bound and its certificate checks out."""
    try:
        beta, sc = _lmi_bisect(M, st, lo, hi, rtol=2e-4)
    except ImportError:
        return None
    if sc is None or beta >= hi:
        return None
    return (beta, sc) if _certified(M, st, beta, *(np.asarray(a, complex) for a in sc), rtol=1e-7) else None


# --------------------------------------------------------------------------------------
# LMI formulation (cvxpy, optional): refinement and benchmark baseline
# --------------------------------------------------------------------------------------
def lmi_upper_bound(M, blk, rtol=1e-3, solver=None, bracket=None):
    """D-G upper bound by bisection on beta with an LMI feasibility problem (cvxpy).

    The straightforward formulation: slow, used as a refinement and as the benchmark
    baseline.  bracket=(lo, hi) starts the bisection there instead of [0, sigma_max(M)]
    (e.g. mussv's own bounds: fewer LMI solves).  Returns (beta, Scalings)."""
    st = BlockStructure(blk)
    M = st.check_matrix(M)[0]
    lo, hi = (0.0, np.linalg.norm(M, 2) * 1.0001 + 1e-12) if bracket is None else map(float, bracket)
    if not (0 <= lo < hi and np.isfinite(hi)):
        raise MuInputError(f"bracket must be (lo, hi) with 0 <= lo < hi < inf, got {bracket!r}")
    beta, sc = _lmi_bisect(M, st, lo, hi, rtol=rtol, solver=solver)
    return beta, (Scalings(*sc) if sc is not None else None)


def _lmi_bisect(M, st, lo, hi, rtol, solver=None):
    import cvxpy as cp  # optional dependency, imported only on this path

    q = st.cols
    Dvars, Gvars = [], []
    blocksL, blocksR, blocksG = [], [], []
    for b in st.blocks:
        if b.kind == "full":
            d = cp.Variable(nonneg=True)
            Dvars.append(d)
            blocksL.append(d * np.eye(b.c))
            blocksR.append(d * np.eye(b.r))
            blocksG.append(np.zeros((b.r, b.c)))
        else:
            D = cp.Variable((b.r, b.r), hermitian=True)
            Dvars.append(D)
            blocksL.append(D)
            blocksR.append(D)
            if b.kind == "real":
                G = cp.Variable((b.r, b.r), hermitian=True)
                Gvars.append(G)
                blocksG.append(G)
            else:
                blocksG.append(np.zeros((b.r, b.r)))
    DL, DR, GG = cp.bmat(_diag_layout(blocksL)), cp.bmat(_diag_layout(blocksR)), cp.bmat(_diag_layout(blocksG))
    b2 = cp.Parameter(nonneg=True)
    # homogeneous in (D, G): normalise with D_r >= I instead of a strict inequality
    L = M.conj().T @ DL @ M - b2 * DR + 1j * (GG @ M - M.conj().T @ GG.H)
    cons = [0.5 * (L + L.H) << 0, DR >> np.eye(q)]
    prob = cp.Problem(cp.Minimize(0), cons)
    best = None
    hi_ok = None
    lo = max(lo * (1 - 1e-6), 0.0)
    while hi - lo > rtol * max(hi, 1e-12):
        mid = 0.5 * (lo + hi)
        b2.value = mid**2
        try:
            with warnings.catch_warnings():  # "inaccurate" is judged by the certificate check
                warnings.simplefilter("ignore")
                prob.solve(solver=solver or "CLARABEL")
            feas = prob.status in ("optimal", "optimal_inaccurate")
        except cp.error.SolverError:
            feas = False
        if feas:
            hi, hi_ok = mid, mid
            best = (np.array(DL.value), np.array(DR.value), np.array(GG.value))
        else:
            lo = mid
    return (hi_ok if hi_ok is not None else hi), best


def _diag_layout(blocks):
    """Block-diagonal layout for cp.bmat (zeros off the diagonal)."""
    rows = []
    for i, bi in enumerate(blocks):
        row = []
        for j, bj in enumerate(blocks):
            if i == j:
                row.append(bi)
            else:
                row.append(np.zeros((bi.shape[0], bj.shape[1])))
        rows.append(row)
    return rows
