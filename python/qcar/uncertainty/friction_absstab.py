"""The strut friction as a Lur'e nonlinearity around the rig's sampled-data loop, and the
absolute-stability test of that loop (docs/robust.md, "Absolute stability with strut friction").

Eq. (8) splits into  F_fric = -F_coul sat(v / eps) - d_visc v + r,  v = l_S_dot:  the viscous
part is linear and stays in the linear loop; the Coulomb part, regularised over the stick window
eps, is odd, monotone and slope-restricted in [0, F_coul / eps]; the rest r (the Stribeck level
above F_coul, its lag, the stick force) is bounded: |r| <= F_stat - F_coul while the strut slides
outside the window, |r| <= F_stat + F_coul + d_visc eps always.

The linear loop seen by the friction force is the rig linearised at the payload's trim (with the
viscous friction), from a strut force to the strut velocity, closed by the sampled velocity
feedback exactly as the C++ loop runs it: the velocity sensor's lag, its transport delay, sampling
at t_k, u_k = R y_k applied from t_{k+1} and held (ZOH), the actuator's delay and lag.  Delays
that are whole samples are exact shifts; others are Pade approximants in continuous time.  The
one modelling step: the friction force is taken as held over a sample and the strut velocity as
sampled at t_k (a discrete-time Lur'e system at the controller's rate).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from qcar.plant.linear import delayed_lag2, jacobian
from qcar.plant.params import Params, ParamsError
from qcar.robust.absstab import AbsStabResult, absolute_stability, fir_matrices, l2_gain, linear_gain_limit

__all__ = ["STEPS", "TEST_MASSES", "TEST_ORDER", "GriddedTest", "gridded_test", "friction_loop", "coulomb_slope", "friction_test", "FrictionVerdict", "certified_limit",
           "linear_limit", "added_damping_limit"]


def _split_delay(tau: float, Ts: float) -> tuple[int, float]:
    """tau = n Ts + rest: n whole samples (an exact shift) and the rest (a Pade approximant)."""
    n = round(tau / Ts)
    if abs(tau - n * Ts) <= 1e-9 * Ts:
        return n, 0.0
    n = math.floor(tau / Ts)
    return n, tau - n * Ts


def _lag_ss(T: float, d: float, tau: float, pade_order: int):
    import control as ct

    return ct.ss(ct.tf(*delayed_lag2(tau, T, d, pade_order)))


def friction_loop(p: Params, m_C: float, R: float, Ts: float = 1e-3, pade_order: int = 1, h: float | None = None):
    """The discrete-time loop from the friction force [N] (held over a step) to the strut velocity
    l_S_dot [m/s] (sampled), with velocity feedback u = R y [N s/m] closed.

    h = None (or h = Ts): one step is the controller's sample, the loop exactly as the C++ loop
    samples it (dt = Ts).  h = Ts / M (M > 1 whole): the friction at the finer step h and the
    digital loop as its average delay 1.5 Ts (one sample of compute, half a sample of ZOH), as
    the continuous analysis of velocity feedback takes it (dt = h)."""
    import control as ct

    if not (isinstance(R, (int, float)) and math.isfinite(R)):
        raise ParamsError(f"gain R = {R!r}: must be a finite number [N s/m]")
    if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
        raise ParamsError(f"Ts = {Ts!r} s: the controller sample time must be positive")
    if h is not None and h != Ts:
        M = round(Ts / h) if h > 0 else 0
        if not (M > 1 and abs(M * h - Ts) <= 1e-9 * Ts):
            raise ParamsError(f"friction step h = {h!r} s: must be Ts / M for a whole M > 1 (Ts = {Ts:g} s)")
        return _fast_loop(p, m_C, R, Ts, h, pade_order)
    plant = _strut_plant(p, m_C)
    a, s = p.actuator, p.sensors.velocity
    n_a, r_a = _split_delay(a.tau, Ts)
    n_s, r_s = _split_delay(s.tau, Ts)
    act = _lag_ss(a.T, a.d, r_a, pade_order)
    sens = _lag_ss(s.T, s.d, r_s, pade_order)
    # [u, f] -> strut force act u + f -> [sensor lag on z_C_dot, l_S_dot]
    force = ct.ss([], [], [], [[1.0, 1.0]]) * ct.append(act, ct.ss([], [], [], [[1.0]]))
    cont = ct.append(sens, ct.ss([], [], [], [[1.0]])) * plant * force
    # u enters n = 1 (compute) + n_a (actuator) + n_s (sensor) samples after y is sensed
    return _close(ct.c2d(cont, Ts, method="zoh"), 1 + n_a + n_s, R, Ts)


def _strut_plant(p: Params, m_C: float):
    """The rig at the trim: strut force [N] -> [z_C_dot, l_S_dot] (continuous)."""
    import control as ct

    J = jacobian(p, m_C, friction=True)
    l1 = -J.rows["deflection"][0][2]                 # deflection = -l_S' phi, so l_S' = -row
    C = np.vstack([J.C("z_C_dot"), l1 * np.eye(4)[3]])
    return ct.ss(J.A, J.B[:, 2:3], C, np.zeros((2, 1)))


def _shift(n: int, gain: float, dt: float):
    """y_k = gain u_{k-n} as a state-space system of n states (n >= 1)."""
    import control as ct

    return ct.ss(*fir_matrices([0.0] * n + [gain]), dt)


def _close(disc, n: int, R: float, dt: float):
    """Close u = R y delayed by n steps around disc ([u, f] -> [y, l_S_dot]); return f -> l_S_dot."""
    import control as ct

    k = _shift(n, float(R), dt)
    K = ct.ss(k.A, np.hstack([k.B, np.zeros((n, 1))]), np.vstack([k.C, np.zeros((1, n))]), np.zeros((2, 2)), dt)
    loop = ct.feedback(disc, K, sign=+1)
    return ct.ss(loop.A, loop.B[:, 1:2], loop.C[1:2, :], loop.D[1:2, 1:2], dt)


def _fast_loop(p: Params, m_C: float, R: float, Ts: float, h: float, pade_order: int):
    import control as ct

    a, s = p.actuator, p.sensors.velocity
    n, rest = _split_delay(a.tau + s.tau + 1.5 * Ts, h)
    act = _lag_ss(a.T, a.d, rest, pade_order)
    sens = _lag_ss(s.T, s.d, 0.0, pade_order)
    force = ct.ss([], [], [], [[1.0, 1.0]]) * ct.append(act, ct.ss([], [], [], [[1.0]]))
    cont = ct.append(sens, ct.ss([], [], [], [[1.0]])) * _strut_plant(p, m_C) * force
    return _close(ct.c2d(cont, h, method="zoh"), max(n, 1), R, h) if n else \
        _close(ct.c2d(cont, h, method="zoh"), 1, R, h)


def coulomb_slope(p: Params) -> float:
    """F_coul / eps [N s/m]: the slope of the Coulomb force regularised over the stick window."""
    _check_friction(p)
    return p.friction.F_coul / p.friction.eps


def _check_friction(p: Params) -> None:
    f = p.friction
    if f.model not in ("stribeck", "coulomb_viscous"):
        raise ParamsError(f"{p.source}: friction.model = {f.model!r}: the absolute-stability test covers the "
                          "static models stribeck and coulomb_viscous (none has no friction to certify; lugre "
                          "is dynamic)")
    if not (f.F_coul > 0 and f.eps > 0):
        raise ParamsError(f"{p.source}: friction.F_coul = {f.F_coul!r} N and friction.eps = {f.eps!r} m/s "
                          "must be > 0 for the Coulomb part's slope")


@dataclass(frozen=True)
class FrictionVerdict:
    """The test's verdict on one payload and gain, with the Stribeck remainder's effect."""

    m_C: float
    R: float
    result: AbsStabResult
    gain: float | None = None     # l2 gain remainder -> strut velocity [(m/s)/N] (None: not computed)
    slip_bound: float | None = None   # gain * (F_stat - F_coul): RMS l_S_dot bound while sliding [m/s]
    bound: float | None = None    # gain * (F_stat + F_coul + d_visc eps): RMS l_S_dot bound [m/s]

    @property
    def stable(self) -> bool:
        return self.result.stable


STEPS = 4   # the friction's step h = Ts / STEPS by default: the held friction's own sampled-feedback
#             limit on the added damping (~170 N s/m per us of step) stays above F_coul / eps


def friction_test(p: Params, m_C: float, R: float, criterion: str = "zames-falb", order: int = 10,
                  slope: float | None = None, Ts: float = 1e-3, remainder: bool = False,
                  h: float | None = None) -> FrictionVerdict:
    """The absolute-stability verdict of velocity feedback R at payload m_C with the strut's
    Coulomb friction (odd, slope [0, slope], default coulomb_slope(p)); with ``remainder`` also
    the l2 gain from the bounded remainder r to the strut velocity and the RMS bounds it gives."""
    _check_friction(p)
    k = coulomb_slope(p) if slope is None else slope
    G = friction_loop(p, m_C, R, Ts, h=Ts / STEPS if h is None else h)
    res = absolute_stability(G, criterion, order=order, slope=k, odd=True)
    if not (remainder and res.stable):
        return FrictionVerdict(m_C, R, res)
    f = p.friction
    gam = l2_gain(G, res)
    return FrictionVerdict(m_C, R, res, gam, gam * (f.F_stat - f.F_coul), gam * (f.F_stat + f.F_coul + f.d_visc * f.eps))


def _bisect(passes, lo: float, hi: float, tol: float) -> float:
    """The most negative R in [lo, hi] with passes(R), assuming passes(hi) and a single switch."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if passes(mid) else (mid, hi)
    return hi


def certified_limit(p: Params, m_C: float, criterion: str = "zames-falb", order: int = 10,
                    slope: float | None = None, lo: float = -20000.0, hi: float = 0.0, tol: float = 25.0,
                    Ts: float = 1e-3, h: float | None = None) -> float:
    """The most negative gain R [N s/m] in [lo, hi] that the test certifies, by bisection (the
    verdict is taken as monotone in R below the first passing gain, which is looked for from
    ``hi`` down in steps of 1000 N s/m).  math.nan when none passes."""
    ok = lambda R: friction_test(p, m_C, R, criterion, order, slope, Ts, h=h).stable
    while not ok(hi):
        hi -= 1000.0
        if hi <= lo:
            return math.nan
    if ok(lo):
        return lo
    return _bisect(ok, lo, hi, tol)


def _loop_stable(p, m_C, R, Ts, h=None) -> bool:
    G = friction_loop(p, m_C, R, Ts, h=h)
    return bool(np.max(np.abs(np.linalg.eigvals(np.asarray(G.A)))) < 1.0)


def linear_limit(p: Params, m_C: float, lo: float = -30000.0, tol: float = 5.0, Ts: float = 1e-3) -> float:
    """The friction-free linear limit: the most negative R whose loop (viscous friction only) is stable."""
    return _bisect(lambda R: _loop_stable(p, m_C, R, Ts), lo, 0.0, tol)


def added_damping_limit(p: Params, m_C: float, slope: float | None = None, lo: float = -30000.0,
                        tol: float = 5.0, Ts: float = 1e-3, h: float | None = None) -> float:
    """The most negative R for which every added strut damping in [0, slope] N s/m (and none) keeps
    the loop stable: the Aizerman bound, beyond which no criterion of the test can certify."""
    k = coulomb_slope(p) if slope is None else slope

    h = Ts / STEPS if h is None else h

    def ok(R):
        G = friction_loop(p, m_C, R, Ts, h=h)
        return bool(np.max(np.abs(np.linalg.eigvals(np.asarray(G.A)))) < 1.0) and linear_gain_limit(G, k) is None

    return _bisect(ok, lo, 0.0, tol)


TEST_MASSES = 3   # the gridded test's masses: the ends and the middle of the range
TEST_ORDER = 4    # its FIR Zames-Falb order (one LMI of about 40 states per mass)


@dataclass(frozen=True)
class GriddedTest:
    """The Zames-Falb test of one gain at the grid masses of a range, in order; it stops at the
    first mass that fails (``verdicts`` then ends there)."""

    R: float
    masses: tuple
    verdicts: tuple          # FrictionVerdict per mass tested
    seconds: float

    @property
    def stable(self) -> bool:
        return len(self.verdicts) == len(self.masses) and all(v.stable for v in self.verdicts)

    def summary(self) -> dict:
        per = [{"m_C": v.m_C, "stable": v.stable, "lmi_margin": float(v.result.margin),
                "lmi_max_eig": float(v.result.lmi_max_eig), "reason": v.result.reason} for v in self.verdicts]
        return {"test": f"zames-falb FIR order {TEST_ORDER}, slope F_coul/eps, step Ts/{STEPS}",
                "stable": self.stable, "gridded_at_kg": [float(m) for m in self.masses], "masses": per,
                "seconds": round(self.seconds, 2), "proves": "gridded at these masses only (no cover in mass)"}


def gridded_test(p: Params, m_range, R: float, order: int = TEST_ORDER, n: int = TEST_MASSES,
                 progress=None, Ts: float = 1e-3) -> GriddedTest:
    """The absolute-stability test of velocity feedback R at ``n`` masses spread over ``m_range``
    (the ends first: the limits of velocity feedback move monotonically with the payload, so a
    failing end is found with the fewest LMIs); ``progress(text)`` is told of each mass."""
    lo, hi = (float(m) for m in m_range)
    grid = np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])
    order_of_test = sorted(range(len(grid)), key=lambda i: (i not in (0, len(grid) - 1), i))
    t0, done = time.perf_counter(), []
    for i in order_of_test:
        t = time.perf_counter()
        v = friction_test(p, float(grid[i]), R, "zames-falb", order=order, Ts=Ts)
        done.append(v)
        if progress is not None:
            progress(f"friction test (Zames-Falb, order {order}) at m_C = {grid[i]:g} kg: "
                     f"{'passed' if v.stable else 'FAILED'} in {time.perf_counter() - t:.1f} s")
        if not v.stable:
            break
    done.sort(key=lambda v: v.m_C)
    return GriddedTest(float(R), tuple(float(m) for m in grid), tuple(done), time.perf_counter() - t0)
