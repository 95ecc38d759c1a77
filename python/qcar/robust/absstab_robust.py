"""The Zames-Falb frequency condition of a fixed multiplier, proved for every value of an uncertain
discrete-time system on the whole unit circle.

For a stable G and a multiplier M of the class of an absolute-stability criterion
(qcar.robust.absstab), the loop x = G(-phi(x)) is absolutely stable when

    Re{ M(e^jw) (1 + k G(e^jw)) } > 0   for all w in [0, pi]

(the condition Re{M (G + 1/k)} > 0 times k > 0).  With G = G_delta an uncertain system and M
fixed, the condition for all delta is, with H = M (1 + k G_delta) and S = (H - 1) / (H + 1)
(Re H > 0 iff |H - 1| < |H + 1|), the bound |S_delta(e^jw)| < 1 for all w and delta: skew mu of
the LFT of S with the uncertainty blocks fixed and a 1x1 performance block below 1 at every
frequency.  That is proved on the whole circle by the frequency-interval cover of
qcar.robust.proof (cover_skew) and re-checked by ``check_fdi``.

M has anticausal taps (z^+j), so S is no causal system of z.  The proof runs in the bilinear
variable s = (z - 1)/(z + 1), z = e^jw <-> s = j tan(w/2), where every piece is a proper
rational function of s: the causal part of the discrete LFT maps to a stable one
(mu.intervals.bilinear) and z^+j to z^-j with s -> -s (poles at s = +1).  The cover's intervals
need the response and its derivative in s on the imaginary axis only, not a stable realisation:
skew mu at each frequency bounds |S| over the uncertainty at that frequency pointwise (and its
well-posedness), which is all the frequency condition asks.  G_delta's own stability, which the
theorem also needs, is a separate robust-stability proof (robstab).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .absstab import Multiplier, fir_matrices
from .frequency import freq_resp, lft_matrices, one_blas_thread
from .mu import mu_sweep
from .mu.intervals import CoverageBudgetError, CoverageCheck, LFTData, bilinear, check_coverage
from .proof import DEFAULT_BUDGET, cover_skew
from .skew import skew_columns, skew_solver
from .uncertain import UncertainError, UncertainSystem, as_uncertain, feedback

__all__ = ["RobustFDI", "fdi_system", "robust_fdi", "check_fdi", "multiplier_system", "NU_GRID"]

NU_GRID = np.tan(0.5 * np.concatenate([[0.0], np.geomspace(1e-4, 0.9999 * np.pi, 160)]))


def multiplier_system(M: Multiplier) -> UncertainSystem:
    """M(z) = m0 - sum c_j z^-j - sum a_j z^+j as a continuous system in s = (z - 1)/(z + 1): its
    response at s = j tan(w/2) is M(e^jw) (the anticausal part: z^-j's image with s -> -s)."""
    Ac, Bc, Cc, Dc = bilinear(*fir_matrices(np.concatenate([[M.m0], -np.asarray(M.causal, float)])))
    Aa, Ba, Ca, Da = bilinear(*fir_matrices(np.concatenate([[0.0], -np.asarray(M.anticausal, float)])))
    n1, n2 = Ac.shape[0], Aa.shape[0]
    A = np.block([[Ac, np.zeros((n1, n2))], [np.zeros((n2, n1)), -Aa]])
    B = np.vstack([Bc, Ba])
    C = np.hstack([Cc, -Ca])
    return UncertainSystem(A, B, C, Dc + Da, [], 0)


def fdi_system(G, multiplier: Multiplier, slope: float) -> UncertainSystem:
    """S = (H - 1)/(H + 1), H = M (1 + slope G), as an uncertain continuous system in the bilinear
    variable of G's unit circle (G: a discrete SISO UncertainSystem)."""
    G = as_uncertain(G)
    if G.shape != (1, 1):
        raise UncertainError(f"the Lur'e loop needs a SISO system, G is {G.shape[0]}x{G.shape[1]}")
    if not G.dt:
        raise UncertainError("G must be a discrete-time uncertain system (dt > 0)")
    if not (np.isfinite(slope) and slope > 0):
        raise UncertainError(f"slope {slope!r}: must be a finite number > 0")
    X = 1.0 + float(slope) * G
    Xs = UncertainSystem(*bilinear(X.A, X.B, X.C, X.D), X.occ, 0)
    H = multiplier_system(multiplier) * Xs
    return 1.0 - 2.0 * feedback(as_uncertain(np.eye(1)), H)


@dataclass
class RobustFDI:
    """The proof of Re{M (1 + k G_delta)} > 0 for all delta on the whole circle: ``proved`` when
    the cover's skew-mu level g (the worst |S| over the uncertainty, all frequencies) is below 1."""

    proved: bool
    level: float                 # g: sup over w and delta of |S| is at most g
    sweep_peak: float            # the grid's skew-mu upper peak (before the cover)
    sweep_lower: float = float("nan")   # the grid's skew-mu lower peak: some uncertainty value has
    #                                     |S| at least this (>= 1: the condition fails there)
    coverage: object = field(repr=False, default=None)
    reason: str = ""
    seconds: float = 0.0


def _blk_aug(S):
    A, B, C, D, blk, names, nw, nz, dt, atoms = lft_matrices(S)
    blk_aug = np.vstack([blk, [[1, 1]]])
    fixed = [True] * len(blk) + [False]
    return A, B, C, D, blk_aug, fixed


@one_blas_thread
def robust_fdi(G, multiplier: Multiplier, slope: float, *, budget: int = DEFAULT_BUDGET, rtol: float = 2e-3,
               progress=None) -> RobustFDI:
    """Prove the Zames-Falb frequency condition of the fixed ``multiplier`` for every value of the
    discrete uncertain system G (static real atoms in their ranges, ultidyn blocks of norm <= 1)
    at every frequency of the unit circle.  The verdict rests on the interval cover, which
    ``check_fdi`` re-verifies without optimisation."""
    import time

    t0 = time.perf_counter()
    S = fdi_system(G, multiplier, slope)
    A, B, C, D, blk, fixed = _blk_aug(S)
    resp = lambda w: freq_resp(A, B, C, D, w, 0)
    sw = mu_sweep(resp, blk, NU_GRID, refine_rounds=4, progress=progress, solver=skew_solver(fixed, rtol))
    peak, low = float(sw.peak_upper), float(sw.peak_lower)
    if not peak < 1:
        why = ("fails for some uncertainty value" if low >= 1 else "is not provable on the grid")
        return RobustFDI(False, peak, peak, low, None, f"the grid's worst |S| bound is {peak:.6g} >= 1 (lower bound "
                         f"{low:.6g}): the frequency condition {why}", time.perf_counter() - t0)
    try:
        g, cov = cover_skew(A, B, C, D, blk, fixed, peak, 0, sw.omega, sw.upper, budget)
    except CoverageBudgetError as err:
        return RobustFDI(False, float("inf"), peak, low, None, f"the whole-circle cover did not close within its "
                         f"budget ({err.work.points} mussv evaluations)", time.perf_counter() - t0)
    ok = bool(g < 1)
    return RobustFDI(ok, float(g), peak, low, cov, "" if ok else f"the proved level {g:.6g} is not below 1",
                     time.perf_counter() - t0)


def check_fdi(G, multiplier: Multiplier, slope: float, coverage) -> CoverageCheck:
    """Re-verify a RobustFDI's cover against G and the multiplier (no optimisation): the intervals'
    D-G scalings prove skew mu <= the stored level g on [0, inf] of the bilinear variable, and g < 1."""
    fail = lambda why: CoverageCheck(False, float("inf"), 0, [why])
    if coverage is None:
        return fail("no cover to check")
    g = getattr(coverage, "skew", None)
    if not (isinstance(g, float) and np.isfinite(g) and 0 < g < 1):
        return fail(f"the cover's level {g!r} is not a number in (0, 1)")
    S = fdi_system(G, multiplier, slope)
    A, B, C, D, blk, fixed = _blk_aug(S)
    if tuple(getattr(coverage, "fixed", ())) != tuple(fixed):
        return fail("the cover's fixed blocks do not match the block structure")
    if getattr(coverage, "dt", 0):
        return fail("the cover is not one of the bilinear variable (dt must be 0)")
    scale = skew_columns(blk, fixed, g)
    chk = check_coverage(LFTData(A, B * scale[None, :], C, D * scale[None, :]), blk, coverage)
    if not chk.ok:
        return chk
    if chk.upper > 1.0:
        return CoverageCheck(False, chk.upper, chk.n_intervals, [f"the scaled problem is proved only below "
                                                                 f"{chk.upper:.6g} (> 1)"])
    return CoverageCheck(True, float(g), chk.n_intervals, [])
