"""The stability limits the map of the paper's Section 7 compares, each one bisection on the gain R
of the velocity feedback F_act = R z_C_dot (qcar.campaign.bracket; seeded or wide):

- nonlinear limit: per mass, road and friction setting, the most negative R at which the nonlinear
  rig (friction, saturation, lift-off) rides over the test road and, on the quiet road after it,
  the run verdict is "settled" or "decaying" (SimResult.stable; a limit cycle, a growing
  oscillation or a divergence is unstable). The C++ run stops once the rig is at rest;
- μ boundary: per mass sub-range, the most negative R that qcar.uncertainty.analyse_gain (what
  `qcar mu --gain` runs) certifies robustly stable, with the friction-free model or the friction
  screening model;
- Zames–Falb limit: per mass, the most negative R that the absolute-stability test of the strut's
  Coulomb friction (qcar.uncertainty.friction_absstab) certifies; nothing beyond the Aizerman
  bound of its slope class can pass, so that bound is the bracket's far end.

Each function is one Dask task of the map (qcar.campaign.stabmap) and returns a plain dict.
"""
from __future__ import annotations

import time

from qcar.campaign.bracket import bisect_seeded, bisect_wide

__all__ = ["nonlinear_limit", "mu_limit", "zf_limit", "rig_with_friction", "FRICTION_SETTINGS"]

FRICTION_SETTINGS = ("on", "off")


def rig_with_friction(p, friction: str):
    """The rig with its strut friction ("on": as configured) or without any ("off")."""
    if friction not in FRICTION_SETTINGS:
        raise ValueError(f"friction {friction!r}: allowed are {', '.join(FRICTION_SETTINGS)}")
    return p if friction == "on" else p.replace(**{"friction.model": "none"})


def nonlinear_limit(p, m_C: float, road, t_end: float, R_far: float = -20000.0, tol: float = 100.0,
                    settle: float | None = None, seed: float | None = None, step: float = 0.0) -> dict:
    """The nonlinear rig's stability limit in R at mass m_C [kg] (bisection to ``tol`` N s/m; from
    [seed - step, seed + step] when ``seed`` is given), with the run verdict at the first unstable
    gain found (``at_unstable``: verdict, decay rate, limit cycle amplitude [m/s], force [N] and
    frequency [Hz]). ``settle``: the quiet road [s] (default qcar.plant.simulation.QUIET_ROAD)."""
    from qcar.plant.controllers import VelocityFeedback
    from qcar.plant.simulation import QUIET_ROAD, simulate

    quiet = QUIET_ROAD if settle is None else settle
    verdicts = {}

    def stable(R):
        res = simulate(p, m_C, road=road, controller=VelocityFeedback(R), t_end=t_end, settle=quiet)
        verdicts[R] = {k: res.summary[k] for k in ("verdict", "decay_rate", "cycle_amplitude", "cycle_force",
                                                     "cycle_frequency")}
        return res.stable

    t0 = time.perf_counter()
    b = bisect_seeded(stable, seed, step, R_far, tol) if seed is not None else bisect_wide(stable, R_far, tol)
    return {"m_C": float(m_C), "R_stable": b.R_stable, "R_unstable": b.R_unstable, "simulations": b.evaluations,
            "seed": b.seed, "seconds": time.perf_counter() - t0,
            "at_stable": verdicts.get(b.R_stable), "at_unstable": verdicts.get(b.R_unstable)}


def mu_limit(p, m_range, param_unc: float, input_unc: float, R_far: float = -20000.0, tol: float = 100.0,
             freqs: int = 220, lfr: str = "reduced", friction: bool = False, seed: float | None = None,
             step: float = 0.0) -> dict:
    """The most negative R that μ certifies robustly stable over the sub-range ``m_range`` (as
    `qcar mu --gain R --mass lo:hi --freqs N`, ``friction``: the screening model), by bisection."""
    from qcar import uncertainty as U

    spec = U.UncertaintySpec(m_range=tuple(m_range), eta_c=param_unc, eta_d=param_unc, input_unc=input_unc,
                             lfr=lfr, friction=bool(friction))
    plant = U.plant_lfr(p, spec)
    peaks = {}

    def stable(R):
        a = U.analyse_gain(p, spec, R, freqs, plant=plant)
        peaks[R] = float(a.mu_upper_peak)
        return bool(a.robustly_stable)

    t0 = time.perf_counter()
    b = bisect_seeded(stable, seed, step, R_far, tol) if seed is not None else bisect_wide(stable, R_far, tol)
    return {"m_range": [float(v) for v in m_range], "R_stable": b.R_stable, "R_unstable": b.R_unstable,
            "analyses": b.evaluations, "seed": b.seed, "seconds": time.perf_counter() - t0,
            "mu_upper": {f"{R:g}": v for R, v in sorted(peaks.items())}}


def zf_limit(p, m_C: float, order: int = 4, tol: float = 100.0, seed: float | None = None,
             step: float = 0.0) -> dict:
    """The most negative R that the Zames–Falb test (an odd FIR multiplier of ``order`` taps each
    way) certifies at payload m_C, by bisection between 0 and the Aizerman bound. One order per
    gain: a lower order can pass where the solver loses accuracy at a higher one (docs/robust.md),
    which this does not look for, so the limit is one the test proves, not the best over orders."""
    from qcar.uncertainty.friction_absstab import added_damping_limit, friction_test

    aizerman = added_damping_limit(p, m_C)

    def stable(R):
        return friction_test(p, m_C, R, "zames-falb", order).stable

    t0 = time.perf_counter()
    b = bisect_seeded(stable, seed, step, aizerman, tol) if seed is not None else bisect_wide(stable, aizerman, tol)
    return {"m_C": float(m_C), "R_stable": b.R_stable, "R_unstable": b.R_unstable, "tests": b.evaluations,
            "seed": b.seed, "aizerman": float(aizerman), "order": int(order), "seconds": time.perf_counter() - t0}

