"""Robust stability margin of an uncertain system (MATLAB's robstab).

With M11(s) the transfer function seen by the normalised uncertainty (``lftdata``), the system
stays stable for all ||Delta|| < 1/sup_w mu(M11(jw)) (main-loop theorem; nominal stability is
required).  The margin is reported in units of the normalised uncertainty: margin 1 means
exactly the specified ranges.  A lower bound on mu comes with a Delta making I - M11(jw) Delta
singular, i.e. a closed-loop pole at jw: the destabilising values in engineering units, which
are checked by evaluating the system there.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frequency import default_grid, freq_resp, is_stable, lft_matrices, max_growth, one_blas_thread
from .mu import BlockStructure, mu_sweep, mussv
from .mu.intervals import CoverageBudgetError
from .perturbations import engineering_values, public_values, verify_destabilising
from .proof import DEFAULT_BUDGET, TwoBounds, check_budget, cover_m11, cover_skew, missed_peaks, skew_missed_peaks
from .skew import skew_solver
from .uncertain import UncertainError

__all__ = ["robstab", "RobStabResult", "NO_LOOP"]

# robstab's guarantee when the uncertainty enters no feedback loop: the margin is infinite, exactly
NO_LOOP = "exact: the uncertainty is in no loop (M11 = 0)"


@dataclass
class RobStabResult(TwoBounds):
    lower: float  # stable for all normalised uncertainty of size < lower
    upper: float  # a destabilising perturbation of this size exists
    critical_frequency: float  # rad/s of the destabilising perturbation
    destabilizing: dict  # {name: value in engineering units}
    verified: bool  # the system evaluated at `destabilizing` has a pole on/right of the axis
    max_real_pole: float  # largest real part of the poles at `destabilizing`
    nominally_stable: bool
    sweep: object = field(repr=False, default=None)
    guarantee: str = "grid points only"  # or "whole frequency axis" (lower is proved on [0, inf]), or NO_LOOP
    coverage: object = field(repr=False, default=None)  # the intervals and scalings (check_certificate)
    work: object = field(repr=False, default=None)  # the proof's CoverWork: budget, points, levels, time


@one_blas_thread
def robstab(sys, omega=None, *, fixed=(), tol=1e-6, progress=None, guarantee=True, dynamic_values=True,
            budget=DEFAULT_BUDGET, **mussv_kw):
    """Robust stability margin of an uncertain system (see module docstring).

    omega: frequency grid (rad/s; default from the poles, refined around peaks).
    fixed: names of uncertain atoms held within their ranges (skew mu) while the others
        scale; the margin then refers to the other atoms only.
    tol: how far left of the imaginary axis a pole may lie and still count as verified
        (relative to 1 + critical frequency).
    guarantee: prove the upper bound on mu (the margin's lower bound) on the whole frequency
        axis (the unit circle for a discrete system) with frequency intervals (see
        mu.intervals; with fixed atoms on the column-scaled skew-mu problem).  The proof aims at
        the sweep's peak and settles at the lowest level it can close within its budget; the
        result's guarantee field says which guarantee it carries, work what the proof spent.
    budget: mussv evaluations the whole-axis proof may spend; if no level closes within it, the
        result carries the grid's guarantee only (work says what was tried).
    dynamic_values: False leaves the ultidyn atoms out of ``destabilizing`` (each would be a
        python-control StateSpace: ~1 s to import python-control for a caller that needs only
        the parameters' values); ``verified`` is checked with them all the same."""
    A, B, C, D, blk, names, nw, nz, dt, atoms = lft_matrices(sys)
    fixed = {fixed} if isinstance(fixed, str) else set(fixed)  # one name or several
    _check_robstab_options(omega, tol, guarantee, dynamic_values)
    budget = check_budget(budget)
    if fixed - set(names):
        raise UncertainError(f"fixed names {sorted(fixed - set(names))} are not atoms of this system ({sorted(set(names))})")
    if not is_stable(A, dt):
        return RobStabResult(0.0, 0.0, float("nan"), {}, True, max_growth(A, dt), False)
    B1, C1, D11 = B[:, :nw], C[:nz], D[:nz, :nw]
    if _in_no_loop(A, B1, C1, D11):  # M11 = 0: no size of uncertainty moves a pole
        return RobStabResult(float("inf"), float("inf"), float("nan"), {}, False, float("nan"), True,
                             guarantee=NO_LOOP)
    resp = lambda w: freq_resp(A, B1, C1, D11, w, dt)
    grid = default_grid(A, dt) if omega is None else np.asarray(omega, float)
    fixed_mask = [n in fixed for n in names]
    # a few real parameters: the box search finds the destabilising point itself, exactly, so the
    # sweep's per-frequency lower bounds (most of its cost) and its refinement around peaks (the
    # interval proof raises its level at any peak the grid missed) are not needed
    box = not any(fixed_mask) and BlockStructure(blk).few_real(6)
    if any(fixed_mask):
        sw = mu_sweep(resp, blk, grid, progress=progress, solver=skew_solver(fixed_mask), **mussv_kw)
    else:
        sw = mu_sweep(resp, blk, grid, progress=progress, **{**({"lower": False, "refine_rounds": 0} if box else {}),
                                                           **mussv_kw})
    peak_u, best, limit_l = _peaks(sw, resp, D11, blk, grid, dt)
    if box:  # before the proof: its verified point is the floor the proof aims at
        best = _higher(best, _real_box_search(A, B1, C1, D11, blk, dt, 4 * peak_u, max(best[0], limit_l)))
    coverage, kind, work = None, "grid points only", None
    if guarantee:
        try:
            if any(fixed_mask):
                peak_u, coverage = cover_skew(A, B1, C1, D11, blk, fixed_mask, peak_u, dt, sw.omega, sw.upper, budget)
                best = _higher(best, skew_missed_peaks(coverage, resp, blk, fixed_mask, dt, sw))
            else:
                coverage = cover_m11(A, B1, C1, D11, blk, sw, max(peak_u, best[0]), dt, budget)
                if not box:
                    best = _higher(best, missed_peaks(coverage, resp, blk, peak_u, dt))
                peak_u = coverage.upper
            kind, work = coverage.guarantee, coverage.work
        except CoverageBudgetError as err:
            coverage, work = None, err.work
    peak_l, wl, Delta = best
    peak_u = max(peak_u, peak_l, limit_l)
    lower = 1 / peak_u if peak_u > 0 else float("inf")
    upper = 1 / max(peak_l, limit_l) if max(peak_l, limit_l) > 0 else float("inf")
    destab, verified, growth = {}, False, float("nan")
    if peak_l > 0 and np.isfinite(wl):
        destab = engineering_values(Delta, blk, names, atoms, wl, dt)
        destab.update({n: atoms[n].value(0.0) for n in fixed if n not in destab})
        verified, growth = verify_destabilising(sys, destab, dt, tol * (1 + wl))
        destab = public_values(destab, atoms, dynamic_values)
    return RobStabResult(lower, upper, wl, destab, verified, growth, True, sw, kind, coverage, work)


def _in_no_loop(A, B1, C1, D11) -> bool:
    """M11(s) = D11 + C1 (sI - A)^-1 B1 is identically zero: D11 = 0 and every Markov parameter
    C1 A^k B1 (k < n, enough by Cayley-Hamilton) is exactly zero, as when the uncertainty only
    scales an output (``ureal * tf``). Exact zeros only: a tiny but nonzero M11 is analysed."""
    if D11.any():
        return False
    X = B1
    for _ in range(A.shape[0]):
        if (C1 @ X).any():
            return False
        X = A @ X
    return True


def _peaks(sw, resp, D11, blk, grid, dt):
    """(peak upper bound, (peak lower bound, its frequency, its Delta), limit_l) of the sweep and
    the high-frequency limit mu(D11) (well-posedness), which can exceed the finite-frequency peak;
    limit_l is the limit's lower bound where it exceeds the sweep's (it bounds the margin
    whatever else is found), else 0."""
    peak_u, best, limit_l = sw.peak_upper, (sw.peak_lower, sw.lower_frequency, sw.delta), 0.0
    if D11.size and np.abs(D11).max() > 0 and not dt:
        inf = mussv(D11, blk)
        if inf.lower > best[0]:
            limit_l = inf.lower
            if inf.upper >= peak_u * (1 - 1e-6):
                # The peak is the limit: a pole escaping to infinity.  For values that can be
                # checked (a pole on the axis), realise it at a high finite frequency, where
                # M11(jw) ~ D11.  (When the finite-frequency upper peak is higher, the peak is
                # there and its own lower bound and values are reported.)
                w_hi = 1e3 * max(float(np.max(grid)), 1.0)
                hi = mussv(resp([w_hi]), blk)
                best = _higher(best, (float(hi.lower[0]), w_hi, hi.delta[0]))
        peak_u = max(peak_u, inf.upper)
    return peak_u, best, limit_l


def _higher(best, cand):
    """The better of two (lower bound, frequency, Delta) candidates (cand may be None)."""
    return cand if cand is not None and cand[0] > best[0] else best


def _real_box_search(A, B1, C1, D11, blk, dt, peak_u, peak_l):
    """(lower, w, Delta) from the destabilising point on the real-parameter box (few real
    parameters only; mu.lower.real_box_lower), searched between the margin's bounds 1 / peak_u
    and 1 / peak_l (up to 100 / peak_u when nothing destabilises yet), or None.  robstab passes
    four times the grid's peak for peak_u: the grid can miss a real-parameter peak, and a
    crossing below the scan's start is only bracketed from 0 (where several roots may lie)."""
    from .mu.lower import real_box_lower

    if not peak_u > 0 or not np.isfinite(peak_u):
        return None
    t_lo = 1.0 / peak_u / (1 + 1e-3)
    t_hi = 1.0 / peak_l * (1 + 1e-9) if peak_l > 0 else 100.0 * t_lo
    found = real_box_lower(A, B1, C1, D11, BlockStructure(blk), dt, t_lo, max(t_hi, 1.01 * t_lo))
    if found is None:
        return None
    t, w, Delta = found
    return 1.0 / t, w, Delta


def _check_robstab_options(omega, tol, guarantee, dynamic_values=True):
    """One clear UncertainError per bad keyword argument of robstab."""
    if omega is not None:
        w = np.asarray(omega)
        if (w.ndim != 1 or w.size == 0 or not np.issubdtype(w.dtype, np.number) or np.iscomplexobj(w)
                or not np.all(np.isfinite(w)) or np.any(w < 0)):
            raise UncertainError(f"omega must be a non-empty 1-D array of finite frequencies >= 0 (rad/s), got {omega!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.integer, np.floating)) or not np.isfinite(tol) or tol < 0:
        raise UncertainError(f"tol must be a finite number >= 0, got {tol!r}")
    for name, v in (("guarantee", guarantee), ("dynamic_values", dynamic_values)):
        if not isinstance(v, (bool, np.bool_)):
            raise UncertainError(f"{name} must be True or False, got {v!r}")
