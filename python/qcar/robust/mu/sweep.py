"""mu over frequency: a grid refined around the peaks."""
from __future__ import annotations

import sys as _sys
from dataclasses import dataclass, field

import numpy as np

from .bounds import mussv
from .structure import MuInputError


# --------------------------------------------------------------------------------------
# frequency sweeps
# --------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    omega: np.ndarray  # rad/s, sorted
    upper: np.ndarray
    lower: np.ndarray
    peak_upper: float
    peak_lower: float
    peak_frequency: float  # where the upper bound peaks
    lower_frequency: float  # where the lower bound peaks
    delta: object  # perturbation achieving peak_lower
    results: list = field(repr=False, default_factory=list)
    certificates: list = field(repr=False, default_factory=list)  # (w, bound, (D_l, D_r, G)) per frequency
    lower_truncated: bool = False  # a lower-bound search was cut short by max_time (mussv_kw)


def frequency_response(sys, omega):
    """(N, ny, nu) complex frequency response of a python-control system or FRD."""
    import control as ct

    omega = np.asarray(omega, float)
    if isinstance(sys, ct.FrequencyResponseData):
        idx = np.searchsorted(sys.omega, omega)
        idx = np.clip(idx, 0, len(sys.omega) - 1)
        if not np.allclose(sys.omega[idx], omega, rtol=1e-12, atol=0):
            raise MuInputError("an FRD can only be evaluated on its own frequency grid")
        return np.moveaxis(np.asarray(sys.frdata)[..., idx], -1, 0)
    dt = sys.dt if sys.dt not in (None, 0, True) else 0
    x = np.exp(1j * omega * dt) if dt else 1j * omega
    resp = np.asarray(sys(x, squeeze=False))
    return np.moveaxis(resp.reshape(sys.noutputs, sys.ninputs, len(omega)), -1, 0)


def mu_sweep(sys, blk, omega=None, *, refine_rounds=10, n_peaks=3, lower="peaks", progress=None,
             solver=None, freq_rtol=1e-4, screen_maxiter=40, prescreen=False, **mussv_kw):
    """mussv over frequency with a grid that refines itself around the peaks.

    sys: python-control StateSpace/TransferFunction (its frequency response is the M
    matrix), an FRD (evaluated on its own grid only: no refinement), or a callable
    omega -> (N, n, m) stack of matrices.
    omega: initial grid (default 100 log-spaced points over the system's poles' range).
    Each refinement round inserts points around the n_peaks largest local maxima of the
    upper bound (real-parameter peaks are narrow), until the neighbours of each of these
    peaks are closer than freq_rtol (relative) or refine_rounds is reached.
    lower: "peaks" (default) computes the lower bound (and its perturbation) only at the
    n_peaks largest local maxima of the final upper bound and up to 8 grid points within 10 % of
    each peak's frequency (NaN elsewhere: the lower bound
    matters at the peak and costs more than the upper bound); True everywhere; False never.
    solver: replaces mussv (same call and result attributes), e.g. a skew-mu solver.
    screen_maxiter: with mussv, every frequency is first bounded with this few iterations
    (a valid but looser bound); then, largest first, frequencies are re-optimised with the full
    iteration count until no screened value exceeds the largest re-optimised one, so the
    peak is as tight as a full run at every point while far-below-peak points stay cheap
    (None: full iterations everywhere).
    prescreen: with screening (and lower not True), bound every frequency first by its balanced
    frame alone (maxiter 0: ~1/5 of the screening's cost), then with _QUICK_MAXITER iterations,
    then the screening's, then the full count: a frequency climbs one step only while its bound
    is above the best full one (before there is one, the four largest), as the full optimisation
    does with screened ones, so every frequency that could hold the peak is fully optimised;
    points far below the peak keep a looser (valid) bound and its scalings.  (The same peak in
    practice, not by construction: the refinement inserts points around the local maxima of
    the curve, which now mixes the steps' bounds, so its grid can differ by a few points.)"""
    # sys can be a python-control system only if python-control is imported (robstab passes a
    # callable: importing it here would cost ~1 s for nothing)
    ct = _sys.modules.get("control")
    screening = solver is None and screen_maxiter is not None
    solver = solver or mussv
    prescreen = bool(prescreen) and screening and lower is not True
    # the iteration counts a frequency's upper bound climbs, cheapest first; the last is the full one
    full_maxiter = mussv_kw.pop("maxiter", 300 if screening else None)  # (None: the solver's default)
    ladder = [full_maxiter]
    if screening:
        screen = min(screen_maxiter, full_maxiter)
        quick = [0, min(_QUICK_MAXITER, screen)] if prescreen else []  # (the frame alone, then a few iterations)
        ladder = sorted(set(quick + [screen, full_maxiter]))
    top = len(ladder) - 1

    is_lti = ct is not None and isinstance(sys, ct.LTI)
    if omega is None and is_lti and isinstance(sys, ct.FrequencyResponseData):
        omega = np.asarray(sys.omega)
    if omega is None:
        omega = _default_grid(sys) if is_lti else None
    if omega is None:
        raise MuInputError("omega is required when sys is a callable")
    omega = np.unique(np.asarray(omega, float))
    if omega.size == 0 or np.any(omega < 0) or not np.all(np.isfinite(omega)):
        raise MuInputError(f"omega must be finite, non-negative frequencies, got {omega!r}")
    store = {}
    response = (lambda ws: frequency_response(sys, ws)) if is_lti else sys

    level = {}  # frequency -> index in ladder of the iteration count its upper bound has had
    truncated = [False]  # some lower-bound search stopped at max_time
    certs = {}  # frequency -> (bound, (D_l, D_r, G)) certifying it (solvers with scalings only)

    def evaluate(ws, with_lower, lev=top):
        # (in frequency order: each matrix's frame is warm-started from its neighbour's, upper.block_frame)
        ws = np.array(sorted(w for w in ws if w not in store or (with_lower and np.isnan(store[w][1])) or level[w] < lev))
        if ws.size == 0:
            return
        kw = mussv_kw if ladder[lev] is None else {**mussv_kw, "maxiter": ladder[lev]}
        res = solver(response(ws), blk, lower=with_lower, progress=progress, **kw)
        truncated[0] |= bool(np.any(getattr(res, "lower_truncated", False)))
        for i, w in enumerate(ws):
            lo = res.lower[i] if with_lower else (store[w][1] if w in store else np.nan)
            delta = res.delta[i] if with_lower or w not in store else store[w][2]
            up = res.upper[i] if w not in store else min(store[w][0], res.upper[i])
            store[w] = (max(up, lo) if np.isfinite(lo) else up, lo, delta)  # bounds never cross
            sc = getattr(res, "scalings", None)
            if sc is not None and (w not in certs or res.upper[i] <= certs[w][0]):
                certs[w] = (float(res.upper[i]), (sc.D_l[i], sc.D_r[i], sc.G[i]))
            level[w] = max(level.get(w, 0), lev)

    def polish():
        # Climb the ladder, largest bound first, until no bound below the top level exceeds the
        # best top-level one (every frequency that could hold the peak is then fully optimised).  The
        # four largest are taken to the top together; below it, every frequency of the lowest level
        # among them that is above the best top-level bound climbs one step (one batch: its
        # neighbours' frames warm-start each other), or only those four before there is one.
        while screening:
            peak = max((store[w][0] for w in store if level[w] == top), default=-np.inf)
            todo = sorted((w for w in store if level[w] < top and store[w][0] > peak), key=lambda w: -store[w][0])
            if not todo:
                return
            lev = min(level[w] for w in todo[:4])
            if lev == top - 1:
                evaluate(todo[:4], False)
            else:
                batch = todo if np.isfinite(peak) else todo[:4]
                evaluate([w for w in batch if level[w] == lev], False, lev + 1)

    evaluate(omega, lower is True, 0)
    polish()
    fr = is_lti and isinstance(sys, ct.FrequencyResponseData)
    for _ in range(0 if fr else refine_rounds):
        ws = np.array(sorted(store))
        ub = np.array([store[w][0] for w in ws])
        new = []
        for k in _local_maxima(ub)[:n_peaks]:
            lo_w = ws[max(k - 1, 0)]
            hi_w = ws[min(k + 1, len(ws) - 1)]
            if hi_w - lo_w <= freq_rtol * max(ws[k], 1e-12):
                continue  # this peak is resolved
            new.extend(np.geomspace(lo_w, hi_w, 7)[1:-1] if lo_w > 0 else np.linspace(lo_w, hi_w, 7)[1:-1])
        # A new point equal to a known one but for rounding (the geometric midpoint of a peak's
        # neighbours is the peak itself) would become the peak's neighbour on one side and stop the
        # refinement from looking beyond it there.
        new = _unknown(new, ws)
        if not new:
            break
        evaluate(new, lower is True, 0)
        polish()
    ws = np.array(sorted(store))
    if lower == "peaks":
        # The lower bound's own peak can sit beside the upper bound's (real-mu lower bounds are not
        # smooth; on the suspension model 0.61 at the upper peak, 0.83 at 4 % higher frequency):
        # evaluate it at each peak and at up to 8 more grid points within 10 % of its frequency.
        # Peaks largest first: a point whose upper bound is already below the best verified lower
        # bound cannot hold the peak lower bound, so its (costly) lower bound is skipped (on the
        # paper LFR a secondary peak at a third of the main one took 2/3 of the lower bounds' time).
        ub = np.array([store[w][0] for w in ws])
        best = -np.inf
        for k in _local_maxima(ub)[:n_peaks]:
            band = np.flatnonzero((ws >= ws[k] / 1.1) & (ws <= ws[k] * 1.1))
            near = {k, *band[np.linspace(0, len(band) - 1, min(len(band), 8)).round().astype(int)]}
            for part in ([k], sorted(near - {k})):  # the peak itself first: it sets the floor for its band
                evaluate(ws[[i for i in part if ub[i] > best]], True)
                best = max([best] + [store[w][1] for w in ws[part] if np.isfinite(store[w][1])])
    ub = np.array([store[w][0] for w in ws])
    lb = np.array([store[w][1] for w in ws])
    ku = int(np.argmax(ub))
    kl = int(np.nanargmax(lb)) if np.any(np.isfinite(lb)) else ku
    return SweepResult(ws, ub, lb, float(ub[ku]), float(np.nan_to_num(lb[kl])), float(ws[ku]), float(ws[kl]),
                       store[ws[kl]][2], certificates=[(w, *certs[w]) for w in ws if w in certs],
                       lower_truncated=truncated[0])


# prescreen's step between the balanced frame (0 iterations) and the screening: on the paper LFR's
# 21x21, 5 iterations per stage (3.7 ms a frequency, against 22 ms for the screening's 40) leave 29
# of the 232 frequencies they are run on above the best full bound; 2, 3 or 10 were no faster
_QUICK_MAXITER = 5


def _unknown(new, known, rtol=1e-9):
    """The points of ``new`` farther than rtol (relative) from every point of ``known`` (sorted)."""
    new = np.asarray(new, dtype=float)
    i = np.clip(np.searchsorted(known, new), 1, len(known) - 1) if len(known) > 1 else np.zeros(len(new), int)
    near = np.minimum(np.abs(known[i] - new), np.abs(known[i - 1] - new)) if len(known) > 1 else np.abs(known[0] - new)
    return list(new[near > rtol * np.maximum(np.abs(new), 1e-300)])


def _local_maxima(y):
    """Indices of local maxima of y, largest first."""
    idx = [k for k in range(len(y))
           if (k == 0 or y[k] >= y[k - 1]) and (k == len(y) - 1 or y[k] >= y[k + 1])]
    return sorted(idx, key=lambda k: -y[k])


def _default_grid(sys, n=100):
    import control as ct

    p = np.abs(ct.poles(sys)) if not isinstance(sys, ct.FrequencyResponseData) else np.array([])
    p = p[p > 0]
    lo, hi = (p.min() / 100, p.max() * 100) if p.size else (1e-2, 1e2)
    return np.concatenate([[0.0], np.geomspace(lo, hi, n)])
