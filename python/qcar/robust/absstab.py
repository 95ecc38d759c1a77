"""Absolute stability of a discrete-time Lur'e system: circle, Tsypkin and Zames-Falb criteria.

The loop is  x = G u,  u = d - w,  w_k = phi(x_k)  (negative feedback), G a stable discrete-time
SISO LTI system and phi a static nonlinearity of one of these classes:

- sector [0, k]:        0 <= phi(x) x <= k x^2                (circle criterion, M = 1)
- slope [0, k]:         0 <= (phi(a) - phi(b)) / (a - b) <= k, phi(0) = 0
                        (Tsypkin: M = 1 + q (1 - z^-1), q >= 0; Zames-Falb: FIR M of order N)
- odd and slope [0, k]: as above with phi(-x) = -phi(x) (Zames-Falb with coefficients of any sign)

A Zames-Falb multiplier is the FIR filter  M(z) = 1 - sum_j c_j z^-j - sum_j a_j z^+j  (j = 1..N),
with sum |c_j| + |a_j| <= 1 - delta for odd phi and, besides, c_j, a_j >= 0 for phi that is not
odd (Willems & Brockett 1968; Carrasco, Heath et al. 2019, the FIR search). For y = x - w / k
and any such phi (by Fenchel-Young for the convex
primitive of the loop-transformed, monotone y -> w) the sum over time of w_k (M y)_k is >= 0.
The criterion asks the LTI side for the opposite, strictly: Re{ M(e^jw) (G(e^jw) + 1/k) } > 0. That frequency inequality
is decided exactly by the KYP lemma as one LMI in (P, c, a) over a realisation of G with a
shift register of the last N values of y and w; P need not be positive (the IQC theorem of
Megretski & Rantzer: stability of G, the class a cone, the multiplier's IQC and the strict FDI).

The LMI is solved with cvxpy (Clarabel); the verdict never rests on the solver: numpy checks
that the LMI matrix at the returned (P, c, a) is negative definite with a margin that covers its
rounding, and that G is stable.  A positive verdict proves: for every phi of the class the loop
with d = 0 has the origin globally asymptotically stable, and d -> x has finite l2 gain.

``l2_gain`` bounds that gain for a bounded disturbance entering with u (what a bounded, non-
monotone remainder of phi does to the loop).  ``linear_gain_limit`` finds the first linear gain in
[0, k] that destabilises the loop: phi = gain * x belongs to every class above, so beyond it no
criterion of this module can succeed (the Aizerman bound).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Multiplier", "AbsStabResult", "AbsStabError", "fir_matrices", "circle", "tsypkin", "zames_falb",
           "absolute_stability", "l2_gain", "linear_gain_limit", "fdi_minimum", "CRITERIA"]

CRITERIA = ("circle", "tsypkin", "zames-falb")
# the interior-point method to high accuracy: near a limit the margin t is ~1e-6 of the LMI's size
_CLARABEL = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=400)
_DELTA = 1e-6     # the multiplier's l1 norm stays below 1 - delta: Re M(e^jw) >= delta > 0


class AbsStabError(ValueError):
    """Bad input to an absolute-stability test (names the argument and the allowed values)."""


@dataclass(frozen=True)
class Multiplier:
    """M(z) = m0 - sum_j causal[j-1] z^-j - sum_j anticausal[j-1] z^+j."""

    m0: float
    causal: np.ndarray
    anticausal: np.ndarray

    @property
    def order(self) -> int:
        return len(self.causal)

    def l1(self) -> float:
        """sum |c_j| + |a_j| (the Zames-Falb condition asks it to be at most m0)."""
        return float(np.abs(self.causal).sum() + np.abs(self.anticausal).sum())

    def response(self, omega) -> np.ndarray:
        """M(e^{j omega}) at normalised frequencies omega [rad/sample]."""
        w = np.atleast_1d(np.asarray(omega, float))
        j = np.arange(1, self.order + 1)
        E = np.exp(-1j * np.outer(w, j))
        return self.m0 - E @ self.causal - np.conj(E) @ self.anticausal


def fir_matrices(taps) -> tuple:
    """(A, B, C, D) of the causal FIR sum_j taps[j] z^-j (j = 0..N): a shift register of N states
    (taps [0, ..., 0, g] is the delay g z^-N)."""
    taps = np.asarray(taps, float)
    N = len(taps) - 1
    A = np.eye(N, k=-1)
    B = np.zeros((N, 1))
    if N:
        B[0, 0] = 1.0
    return A, B, taps[1:].reshape(1, N), np.array([[taps[0]]])


@dataclass(frozen=True)
class AbsStabResult:
    """The verdict of one criterion.  ``stable`` is True only with a verified certificate."""

    stable: bool
    criterion: str
    order: int
    slope: float
    odd: bool
    multiplier: Multiplier | None = None
    margin: float = float("nan")        # the solver's LMI margin t (L <= -t I), normalised G
    lmi_max_eig: float = float("nan")   # numpy: lambda_max of the LMI at the returned solution
    reason: str = ""
    P: np.ndarray | None = field(default=None, repr=False)


def _solved(prob, var) -> bool:
    """Solves ``prob`` with Clarabel; True when it ends optimal (also "inaccurate": that is judged by
    the numpy check of the LMI afterwards, not by cvxpy) with a value for ``var``."""
    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL, **_CLARABEL)
    except cp.error.SolverError:
        return False
    return prob.status in ("optimal", "optimal_inaccurate") and var.value is not None


def _check_system(G):
    import control as ct

    if not isinstance(G, ct.StateSpace):
        G = ct.ss(G)
    if G.ninputs != 1 or G.noutputs != 1:
        raise AbsStabError(f"G has {G.ninputs} inputs and {G.noutputs} outputs: the Lur'e loop needs a SISO system")
    if not G.isdtime(strict=True):
        raise AbsStabError("G must be a discrete-time system (dt > 0 or True): discretise it first")
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    if not np.all(np.isfinite(np.concatenate([A.ravel(), B.ravel(), C.ravel(), D.ravel()]))):
        raise AbsStabError("G has non-finite entries")
    return A, B, C, D


def _check_slope(slope) -> float:
    if not (isinstance(slope, (int, float)) and math.isfinite(slope) and slope > 0):
        raise AbsStabError(f"slope {slope!r}: must be a finite number > 0 (an infinite slope is the limit of "
                           "finite ones; certify a large finite k)")
    return float(slope)


def _spectral_radius(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _balanced(A, B, C):
    """A balanced realisation (for conditioning only: the LMI is invariant under similarity)."""
    import scipy.linalg as sla

    n = A.shape[0]
    if n == 0:
        return A, B, C
    Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
    Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    # regularise so that uncontrollable / unobservable directions keep a finite transform
    s = max(np.trace(Wc), np.trace(Wo), 1e-300)
    Lc = np.linalg.cholesky(Wc + 1e-12 * s * np.eye(n))
    Lo = np.linalg.cholesky(Wo + 1e-12 * s * np.eye(n))
    U, sig, Vt = np.linalg.svd(Lo.T @ Lc)
    Si = np.diag(sig ** -0.5)
    T = Lc @ Vt.T @ Si           # x = T xb
    Ti = Si @ U.T @ Lo.T
    return Ti @ A @ T, Ti @ B, C @ T


@dataclass(frozen=True)
class _Augmented:
    """G with a shift register of the last N values of y = x - w/k and of w; input w (and d)."""

    A: np.ndarray
    Bw: np.ndarray
    Bd: np.ndarray
    n: int          # states of G
    N: int
    Cy: np.ndarray  # y_k = Cy xi + Dyw w + Dyd d
    Dyw: float
    Dyd: float
    Cx: np.ndarray  # x_k likewise
    Dxw: float
    Dxd: float


def _augment(A, B, C, D, N, slope) -> _Augmented:
    n = A.shape[0]
    b, c, d = B[:, 0], C[0], float(D[0, 0])
    nx = n + 2 * N
    Aa = np.zeros((nx, nx))
    Bw = np.zeros(nx)
    Bd = np.zeros(nx)
    Aa[:n, :n] = A
    Bw[:n] = -b
    Bd[:n] = b
    # x = c xg + d (d_in - w);  y = x - w / k
    Cx = np.zeros(nx)
    Cx[:n] = c
    Dxw, Dxd = -d, d
    Cy, Dyw, Dyd = Cx.copy(), Dxw - 1.0 / slope, Dxd
    if N:
        # y register: new first entry y_k, the rest shifted
        Aa[n, :] += Cy
        Bw[n] += Dyw
        Bd[n] += Dyd
        for i in range(1, N):
            Aa[n + i, n + i - 1] = 1.0
            Aa[n + N + i, n + N + i - 1] = 1.0
        Bw[n + N] = 1.0
    return _Augmented(Aa, Bw, Bd, n, N, Cy, Dyw, Dyd, Cx, Dxw, Dxd)


def _iqc_rows(aug: _Augmented):
    """Rows over v = [xi; w] of y_k, w_k, y_{k-j}, w_{k-j} (j = 1..N)."""
    nx = aug.A.shape[0]
    yk = np.append(aug.Cy, aug.Dyw)
    wk = np.zeros(nx + 1)
    wk[-1] = 1.0
    past_y = np.zeros((aug.N, nx + 1))
    past_w = np.zeros((aug.N, nx + 1))
    for j in range(aug.N):
        past_y[j, aug.n + j] = 1.0
        past_w[j, aug.n + aug.N + j] = 1.0
    return yk, wk, past_y, past_w


def _sym(u, v):
    """The symmetric matrix of the bilinear form (u.v)(v.z): (u v^T + v u^T) / 2."""
    return 0.5 * (np.outer(u, v) + np.outer(v, u))


def _lmi_parts(aug: _Augmented):
    """The constant and the c_j-, a_j-coefficient matrices of the IQC term
    w_k (M y)_k = w_k (y_k - sum c_j y_{k-j}) - sum a_j w_{k-j} y_k  over v = [xi; w]
    (its sum over time is (1/2 pi) int conj(W) M Y dw: the FDI is Re{M (G + 1/k)} > 0)."""
    yk, wk, py, pw = _iqc_rows(aug)
    Q0 = _sym(yk, wk)
    Qc = [-_sym(py[j], wk) for j in range(aug.N)]
    Qa = [-_sym(yk, pw[j]) for j in range(aug.N)]
    return Q0, Qc, Qa


def _kyp_blocks(aug: _Augmented):
    """[A B]^T P [A B] - [I 0]^T P [I 0] as a function of P (for cvxpy and numpy)."""
    AB = np.hstack([aug.A, aug.Bw[:, None]])
    nx = aug.A.shape[0]
    I0 = np.hstack([np.eye(nx), np.zeros((nx, 1))])
    return AB, I0


def _lmi_value(aug, P, c, a):
    """The LMI matrix at given (P, c, a), in numpy: it must be negative definite."""
    AB, I0 = _kyp_blocks(aug)
    Q0, Qc, Qa = _lmi_parts(aug)
    L = AB.T @ P @ AB - I0.T @ P @ I0 + Q0
    for j in range(aug.N):
        L = L + c[j] * Qc[j] + a[j] * Qa[j]
    return 0.5 * (L + L.T)


def _tsypkin_part(aug: _Augmented, slope: float) -> np.ndarray:
    """Tsypkin's term w_k (x_k - x_{k-1}) (its sum from rest is >= 0 for monotone phi), with
    x_{k-1} = y_{k-1} + w_{k-1} / k from the registers."""
    yk, wk, py, pw = _iqc_rows(aug)
    xk = np.append(aug.Cx, aug.Dxw)
    return _sym(xk, wk) - _sym(py[0] + pw[0] / slope, wk)


def _rounding_bound(aug: _Augmented, P: np.ndarray, L: np.ndarray) -> float:
    """A bound, with a factor of 100 to spare, on the rounding error of forming L in floating point
    and of its largest eigenvalue (eigvalsh is backward stable: error ~ n eps ||L||)."""
    AB, _ = _kyp_blocks(aug)
    n = L.shape[0]
    size = np.linalg.norm(AB, 2) ** 2 * np.linalg.norm(P, 2) + np.linalg.norm(P, 2) + np.linalg.norm(L, 2) + 1.0
    return 100.0 * n * np.finfo(float).eps * size


def _solve_p(aug: _Augmented, Q: np.ndarray):
    """max t with [A B]' P [A B] - [I 0]' P [I 0] + Q <= -t I over P alone (the multiplier fixed)."""
    import cvxpy as cp

    nx = aug.A.shape[0]
    AB, I0 = _kyp_blocks(aug)
    P = cp.Variable((nx, nx), symmetric=True)
    t = cp.Variable()
    expr = AB.T @ P @ AB - I0.T @ P @ I0 + Q
    cons = [0.5 * (expr + expr.T) << -t * np.eye(nx + 1), t <= 1.0, P << 1e6 * np.eye(nx), P >> -1e6 * np.eye(nx)]
    prob = cp.Problem(cp.Maximize(t), cons)
    if not _solved(prob, P):
        return None
    return np.asarray(P.value, float), float(t.value)


def _solve(aug: _Augmented, odd: bool, fixed_zero: bool, popov: np.ndarray | None = None):
    import cvxpy as cp

    nx = aug.A.shape[0]
    AB, I0 = _kyp_blocks(aug)
    Q0, Qc, Qa = _lmi_parts(aug)
    P = cp.Variable((nx, nx), symmetric=True)
    t = cp.Variable()
    N = aug.N
    cons = []
    expr = AB.T @ P @ AB - I0.T @ P @ I0 + Q0
    c = cp.Variable(N) if N else None
    a = cp.Variable(N) if N else None
    if popov is not None:
        q = cp.Variable(nonneg=True)
        expr = expr + q * popov
        N = 0
    if N:
        for j in range(N):
            expr = expr + c[j] * Qc[j] + a[j] * Qa[j]
        cons.append(cp.norm1(c) + cp.norm1(a) <= 1.0 - 2 * _DELTA)   # room for the solver's rounding
        if not odd:
            cons += [c >= 0, a >= 0]
        if fixed_zero:
            cons += [c == 0, a == 0]
    S = 0.5 * (expr + expr.T)
    # the largest uniform margin t, with P bounded (the margin is then meaningful: the LMI is not
    # homogeneous in P with m0 fixed to 1)
    cons += [S << -t * np.eye(nx + 1), t <= 1.0, P << 1e6 * np.eye(nx), P >> -1e6 * np.eye(nx)]
    prob = cp.Problem(cp.Maximize(t), cons)
    if not _solved(prob, P):
        return None
    if popov is not None:   # M = 1 + q (1 - z^-1), reported as the FIR 1 - c z^-1 over m0 = 1 + q
        return np.asarray(P.value, float), np.array([float(q.value)]), np.zeros(1), float(t.value)
    cv = np.asarray(c.value, float) if N else np.zeros(0)
    av = np.asarray(a.value, float) if N else np.zeros(0)
    return np.asarray(P.value, float), cv, av, float(t.value)


def _freqresp(A, B, C, D, omega) -> np.ndarray:
    """G(e^{j omega}) of a SISO realisation at normalised frequencies omega [rad/sample]."""
    n = A.shape[0]
    z = np.exp(1j * np.asarray(omega, float))
    if not n:
        return np.full(len(z), D[0, 0], complex)
    # batched solves (an eigendecomposition fails on defective A, e.g. a delay line's Jordan block)
    out = np.empty(len(z), complex)
    eye = np.eye(n)
    for i in range(0, len(z), 256):
        zi = z[i:i + 256]
        X = np.linalg.solve(zi[:, None, None] * eye - A, np.broadcast_to(B.astype(complex), (len(zi), n, 1)))
        out[i:i + 256] = (C[0] @ X[..., 0].T) + D[0, 0]
    return out


def _minimal(A, B, C, D):
    """The controllable and observable part (hidden modes do not enter the frequency inequality,
    and the KYP lemma's equivalence needs a controllable pair)."""
    import control as ct

    if A.shape[0] == 0:
        return A, B, C, D
    # a tight tolerance: only modes that are hidden to rounding go (e.g. a disconnected delay line),
    # so the reduced G has the frequency response of the given one
    m = ct.minreal(ct.ss(A, B, C, D, True), tol=1e-12 * max(1.0, float(np.abs(A).max())), verbose=False)
    return tuple(np.atleast_2d(np.asarray(M, float)) for M in (m.A, m.B, m.C, m.D))


def _normalised(G, slope):
    A, B, C, D = _check_system(G)
    k = _check_slope(slope)
    if _spectral_radius(A) >= 1.0:      # hidden unstable modes count: checked before reduction
        return None, k, A, B, C, D
    A, B, C, D = _minimal(A, B, C, D)
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))
    # scale G to unit peak gain on a grid (the criterion is invariant under G -> g G, k -> k / g)
    g = float(np.max(np.abs(_freqresp(A, B, C, D, np.linspace(0.0, math.pi, 2049)))))
    g = g if g > 0 else 1.0
    Ab, Bb, Cb = _balanced(A, B, C)
    return g, k, Ab, Bb / math.sqrt(g), Cb / math.sqrt(g), D / g


def absolute_stability(G, criterion: str = "zames-falb", *, order: int = 1, slope: float = 1.0,
                       odd: bool = True) -> AbsStabResult:
    """One criterion's verdict for  x = G(-phi(x)):  ``criterion`` one of CRITERIA, ``order`` N of
    the FIR Zames-Falb multiplier (1..60), ``slope`` the k of the class (sector [0, k] for the
    circle criterion), ``odd`` whether phi is known to be odd (Zames-Falb only)."""
    if criterion not in CRITERIA:
        raise AbsStabError(f"criterion {criterion!r}: allowed are {', '.join(CRITERIA)}")
    if criterion == "zames-falb" and not (isinstance(order, int) and 1 <= order <= 60):
        raise AbsStabError(f"order {order!r}: the FIR multiplier's order must be an integer in 1..60")
    N = {"circle": 0, "tsypkin": 1}.get(criterion, order)
    is_odd = bool(odd) and criterion == "zames-falb"
    g, k, A, B, C, D = _normalised(G, slope)
    base = dict(criterion=criterion, order=N, slope=k, odd=is_odd)
    if g is None:
        return AbsStabResult(False, reason="G is not stable (spectral radius >= 1): the loop with phi = 0 "
                             "is already unstable", **base)
    aug = _augment(A, B, C, D, N, k * g)
    popov = _tsypkin_part(aug, k * g) if criterion == "tsypkin" else None
    sol = _solve(aug, odd=is_odd, fixed_zero=(N == 0), popov=popov)
    if sol is None:
        return AbsStabResult(False, reason="the LMI solver found no solution", **base)
    P, c, a, t = sol
    if popov is not None:
        q = max(float(c[0]), 0.0)
        L = _lmi_value(aug, P, np.zeros(1), np.zeros(1)) + q * popov
        M = Multiplier(1.0 + q, np.array([q]), np.zeros(1))
    else:
        # project onto the multiplier class exactly (solver rounding), then check the LMI in numpy
        if not is_odd:
            c, a = np.maximum(c, 0.0), np.maximum(a, 0.0)
        s = np.abs(c).sum() + np.abs(a).sum()
        if s > 1.0 - _DELTA:
            c, a = c * (1.0 - _DELTA) / s, a * (1.0 - _DELTA) / s
        L = _lmi_value(aug, P, c, a)
        if not float(np.linalg.eigvalsh(L)[-1]) < -_rounding_bound(aug, P, L):
            # the projection moved the multiplier: find P again for the multiplier as it is
            again = _solve_p(aug, _lmi_value(aug, np.zeros_like(P), c, a))
            if again is not None:
                P, t = again
                L = _lmi_value(aug, P, c, a)
        M = Multiplier(1.0, c, a)
    lam = float(np.linalg.eigvalsh(L)[-1])
    ok = t > 0 and lam < -_rounding_bound(aug, P, L)
    return AbsStabResult(ok, multiplier=M, margin=t, lmi_max_eig=lam, P=P,
                         reason="" if ok else "no multiplier of this class satisfies the strict KYP LMI", **base)


def circle(G, slope: float = 1.0) -> AbsStabResult:
    """Circle criterion for sector [0, slope]: Re G(e^jw) > -1/slope on the whole circle."""
    return absolute_stability(G, "circle", slope=slope)


def tsypkin(G, slope: float = 1.0) -> AbsStabResult:
    """Tsypkin's discrete Popov criterion (monotone phi, slope [0, slope]):
    Re{(1 + q (1 - e^-jw)) G} + 1/slope > 0 for some q >= 0 (the result's multiplier: m0 = 1 + q, c_1 = q)."""
    return absolute_stability(G, "tsypkin", slope=slope)


def zames_falb(G, order: int = 1, slope: float = 1.0, odd: bool = True) -> AbsStabResult:
    """The FIR Zames-Falb search of order N (causal and anticausal taps)."""
    return absolute_stability(G, "zames-falb", order=order, slope=slope, odd=odd)


def fdi_minimum(G, result: AbsStabResult, n: int = 20001) -> float:
    """min over a dense grid of w of Re{M(e^jw) (G(e^jw) + 1/k)} / |G + 1/k|^2: an independent
    frequency-domain check of a certificate (positive where the LMI said so)."""
    if result.multiplier is None:
        raise AbsStabError("the result carries no multiplier")
    A, B, C, D = _check_system(G)
    w = np.linspace(0.0, math.pi, n)
    Y = _freqresp(A, B, C, D, w) + 1.0 / result.slope
    return float(np.min(np.real(result.multiplier.response(w) * Y) / np.abs(Y) ** 2))


def linear_gain_limit(G, slope: float, n: int = 400) -> float | None:
    """The smallest gain in (0, slope] for which x = G(-gain x) is unstable (spectral radius of
    A - gain B (1 + gain D)^-1 C at least 1), searched on a log grid and refined by bisection;
    None when every gain of the grid is stable.  A returned gain is an exact counterexample for
    every class of this module; None is evidence, not proof."""
    A, B, C, D = _check_system(G)
    k = _check_slope(slope)
    d = float(D[0, 0])

    def unstable(gain):
        if 1.0 + gain * d == 0:
            return True
        Acl = A - gain / (1.0 + gain * d) * (B @ C)
        return _spectral_radius(Acl) >= 1.0

    if unstable(0.0):
        return 0.0
    grid = np.concatenate([np.geomspace(k * 1e-9, k, n)])
    prev = 0.0
    for gain in grid:
        if unstable(gain):
            lo, hi = prev, gain
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
            return hi
        prev = gain
    return None


def l2_gain(G, result: AbsStabResult) -> float:
    """An upper bound gamma on the l2 gain d -> x of  x = G(d - phi(x))  over the slope class of
    ``result`` (its slope and oddness; the Zames-Falb multipliers of its order, Tsypkin's as the
    causal ones of order 1, searched again jointly with the gain; the circle's: sector):  sum_k x_k^2 <= gamma^2 sum_k d_k^2 from rest, and (the loop being causal) on
    every finite horizon.  math.inf when the LMI has no solution.  Units: those of x per d."""
    import cvxpy as cp

    g, k, A, B, C, D = _normalised(G, result.slope)
    if g is None:
        return math.inf
    aug = _augment(A, B, C, D, result.order, k * g)
    nx = aug.A.shape[0]
    N = aug.N
    # v = [xi; w; d]
    ABd = np.hstack([aug.A, aug.Bw[:, None], aug.Bd[:, None]])
    I0 = np.hstack([np.eye(nx), np.zeros((nx, 2))])
    yk = np.concatenate([aug.Cy, [aug.Dyw, aug.Dyd]])
    xk = np.concatenate([aug.Cx, [aug.Dxw, aug.Dxd]])
    wk = np.zeros(nx + 2)
    wk[nx] = 1.0
    dk = np.zeros(nx + 2)
    dk[nx + 1] = 1.0
    P = cp.Variable((nx, nx), symmetric=True)
    m0 = cp.Variable(nonneg=True)
    g2 = cp.Variable(nonneg=True)
    expr = ABd.T @ P @ ABd - I0.T @ P @ I0 + m0 * _sym(yk, wk) + np.outer(xk, xk) - g2 * np.outer(dk, dk)
    cons = []
    if N:
        c, a = cp.Variable(N), cp.Variable(N)
        for j in range(N):
            pw = np.zeros(nx + 2)
            pw[aug.n + N + j] = 1.0
            py = np.zeros(nx + 2)
            py[aug.n + j] = 1.0
            expr = expr - c[j] * _sym(py, wk) - a[j] * _sym(yk, pw)
        cons.append(cp.norm1(c) + cp.norm1(a) <= (1.0 - _DELTA) * m0)
        if not result.odd:
            cons += [c >= 0, a >= 0]
        if result.criterion == "tsypkin":
            cons.append(a == 0)
    S = 0.5 * (expr + expr.T)
    cons.append(S << 0)
    prob = cp.Problem(cp.Minimize(g2), cons)
    if not _solved(prob, g2):
        return math.inf
    # the normalised loop has G/g: x = g x_n, so the gain scales by g
    return float(math.sqrt(max(g2.value, 0.0)) * 1.0000001) * g
