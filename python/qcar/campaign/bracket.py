"""Bisection on a gain R for the most negative stable value, from a wide bracket or a seeded one.

Every search here assumes what the stability map measures: the loop is stable for R in
[limit, 0] and unstable beyond (R < limit). A seed (the limit at the neighbouring mass, or a
prediction from two of them) gives a narrow bracket [seed - step, seed + step]; both ends are
checked, and an end on the wrong side is moved outward by doubling steps until it holds, at
worst to the wide bracket [R_far, 0]. So a wrong seed costs a few evaluations, never a wrong
answer, and the result is the same bracket of width <= tol the wide search would give.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Bisection", "bisect_wide", "bisect_seeded", "predict"]


@dataclass
class Bisection:
    """The search's result: the most negative stable gain found, the least negative unstable one
    (None: stable down to R_far), how many evaluations it took, and how the seed fared
    ("wide": no seed; "held": both seed ends on their side; "widened": an end had to move)."""

    R_stable: float
    R_unstable: float | None
    evaluations: int
    seed: str = "wide"
    trace: list = field(default_factory=list)   # (R, stable) in the order evaluated

    def as_dict(self) -> dict:
        return {"R_stable": self.R_stable, "R_unstable": self.R_unstable, "evaluations": self.evaluations,
                "seed": self.seed}


class _Probe:
    """is_stable with a record of every evaluation (each is a simulation or an analysis)."""

    def __init__(self, is_stable):
        self.is_stable = is_stable
        self.trace: list = []

    def __call__(self, R: float) -> bool:
        ok = bool(self.is_stable(float(R)))
        self.trace.append((float(R), ok))
        return ok


def _check(R_far: float, tol: float) -> None:
    if not (math.isfinite(R_far) and R_far < 0):
        raise ValueError(f"R_far = {R_far!r}: the bracket's far end must be a negative gain")
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol = {tol!r}: the bisection tolerance must be positive")


def _narrow(probe: _Probe, stable: float, unstable: float, tol: float) -> tuple[float, float]:
    while stable - unstable > tol:
        mid = 0.5 * (stable + unstable)
        if probe(mid):
            stable = mid
        else:
            unstable = mid
    return stable, unstable


def bisect_wide(is_stable, R_far: float, tol: float) -> Bisection:
    """Bisection on [R_far, 0] (R = 0, the passive rig, is taken as stable)."""
    _check(R_far, tol)
    probe = _Probe(is_stable)
    if probe(R_far):
        return Bisection(R_far, None, 1, "wide", probe.trace)
    s, u = _narrow(probe, 0.0, R_far, tol)
    return Bisection(s, u, len(probe.trace), "wide", probe.trace)


def bisect_seeded(is_stable, seed: float | None, step: float, R_far: float, tol: float) -> Bisection:
    """Bisection from the bracket [seed - step, seed + step] (clipped to [R_far, 0]), each end
    checked and widened by doubling until it is on its side; ``seed`` None: bisect_wide."""
    _check(R_far, tol)
    if seed is None or not math.isfinite(seed):
        return bisect_wide(is_stable, R_far, tol)
    seed = min(max(float(seed), R_far), 0.0)
    step = max(float(step), 0.5 * tol)
    probe = _Probe(is_stable)
    moved, lo = False, None
    # the stable end: from seed + step towards 0 (0 itself is taken as stable, never run); a
    # failed try is an unstable end already
    hi, d = min(seed + step, 0.0), step
    while hi < 0.0 and not probe(hi):
        moved, lo, d = True, hi, 2 * d
        hi = min(hi + d, 0.0)
    if lo is None:
        # the unstable end: from seed - step towards R_far; a passed try is a stable end
        lo, d = max(min(seed - step, hi - 0.5 * tol), R_far), step
        while probe(lo):
            moved, hi = True, lo
            if lo <= R_far:
                return Bisection(R_far, None, len(probe.trace), "widened", probe.trace)
            d = 2 * d
            lo = max(lo - d, R_far)
    s, u = _narrow(probe, hi, lo, tol)
    return Bisection(s, u, len(probe.trace), "widened" if moved else "held", probe.trace)


def predict(previous: list[tuple[float, float]], m: float, prior=None) -> float | None:
    """The seed for mass ``m`` from the limits already found, as (mass, R_stable) pairs: the
    nearest one, moved along the slope of the nearest two (limits change smoothly with mass);
    None when there is none. ``prior``: a cheap estimate of the limit's trend (a function of
    the mass, e.g. the friction-free linear limit); then the ratio limit / prior is extrapolated
    instead, so that one neighbour already gives the trend."""
    scale = (lambda mm: 1.0) if prior is None else prior
    known = sorted(((abs(mm - m), mm, R / scale(mm)) for mm, R in previous if R is not None and math.isfinite(R)))
    if not known:
        return None
    _, m1, R1 = known[0]
    if len(known) == 1 or known[1][1] == m1:
        return R1 * scale(m)
    _, m2, R2 = known[1]
    return (R1 + (R1 - R2) / (m1 - m2) * (m - m1)) * scale(m)
