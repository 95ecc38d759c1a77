"""The friction's absolute-stability test proved over a whole payload sub-range, with the strut
band and the input uncertainty (docs/robust.md, "The cover in mass").

The multiplier is searched once, by the nominal Zames-Falb LMI at the sub-range's middle mass
(friction_absstab.friction_test); then it is held fixed and its frequency condition
Re{M (1 + k G_delta)} > 0 is proved for every delta of the uncertain loop G_delta on the whole
unit circle (qcar.robust.absstab_robust), and G_delta is proved robustly stable (robstab).

G_delta is friction_loop's loop built from the uncertain model qcar mu certifies instead of the
nominal linearisation: the trim-point LFR over the sub-range (delta_TP), the strut band
(delta_c, delta_d), the actuator's input uncertainty (Delta_act), with the strut velocity as an
output of the LFR, sampled at friction_loop's step h with the LFT's M part held (the held-Delta
ZOH of the sampled-data mu analysis) and the delays as shifts; at delta = 0 on the exact
linearisation (point_lfr) it is friction_loop's loop to rounding.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from qcar.plant.linear import delayed_lag2
from qcar.plant.params import Params, ParamsError
from qcar.robust import as_uncertain, hstack, lft, robstab, tf, ultidyn, vstack
from qcar.robust.absstab import Multiplier
from qcar.robust.absstab_robust import RobustFDI, check_fdi, robust_fdi

from .friction_absstab import STEPS, TEST_ORDER, _check_friction, _shift, _split_delay, coulomb_slope, friction_test
from .lfr import PlantLFR, plant_lfr
from .loops import input_weight_tf, zoh
from .spec import DACT, UncertaintySpec

__all__ = ["uncertain_friction_loop", "cover_spec", "CoveredTest", "covered_test", "check_covered",
           "LOOP_OUTPUTS"]

LOOP_OUTPUTS = ("z_C_dot", "strut_velocity")   # the plant LFR's outputs the friction loop needs


def cover_spec(spec: UncertaintySpec) -> UncertaintySpec:
    """The spec of the linear part around the friction: the screening's added damping and locked
    strut are what the Lur'e nonlinearity itself stands for, so they are left out."""
    return spec.replace(friction=False, friction_test="none")


def _lag(T: float, d: float, tau: float, pade_order: int):
    return tf(*delayed_lag2(tau, T, d, pade_order))


def uncertain_friction_loop(p: Params, spec: UncertaintySpec, R: float, Ts: float = 1e-3, h: float | None = None,
                            pade_order: int = 1, plant: PlantLFR | None = None):
    """The discrete uncertain loop from the friction force [N] (held over h) to the strut velocity
    [m/s] (sampled), velocity feedback u = R y closed with the digital loop as its 1.5 Ts average
    delay, as friction_loop builds it at h = Ts / M; ``plant``: a plant LFR with outputs
    LOOP_OUTPUTS and input F_act (default: the spec's LFR without the friction screening)."""
    if not (isinstance(R, (int, float)) and math.isfinite(R)):
        raise ParamsError(f"gain R = {R!r}: must be a finite number [N s/m]")
    h = Ts / STEPS if h is None else h
    M = round(Ts / h) if h > 0 else 0
    if not (M > 1 and abs(M * h - Ts) <= 1e-9 * Ts):
        raise ParamsError(f"friction step h = {h!r} s: must be Ts / M for a whole M > 1 (Ts = {Ts:g} s)")
    spec = cover_spec(spec)
    if plant is None:
        plant = plant_lfr(p, spec.check(p), outputs=LOOP_OUTPUTS, inputs=("F_act",))
    if plant.inputs != ["F_act"] or list(plant.outputs) != list(LOOP_OUTPUTS):
        raise ParamsError(f"the friction loop needs a plant LFR with input F_act and outputs {list(LOOP_OUTPUTS)}")
    a, s = p.actuator, p.sensors.velocity
    n, rest = _split_delay(a.tau + s.tau + 1.5 * Ts, h)
    act = _lag(a.T, a.d, rest, pade_order)
    if spec.input_unc > 0:
        act = act * (1 + tf(*input_weight_tf(spec.input_unc)) * ultidyn(DACT, (1, 1)))
    sens = _lag(s.T, s.d, 0.0, pade_order)
    # [f, u] -> strut force f + act u -> plant -> [l_S_dot, sensor lag on z_C_dot]
    force = hstack([as_uncertain(np.eye(1)), act])
    out = vstack([as_uncertain(np.array([[0.0, 1.0]])), sens * as_uncertain(np.array([[1.0, 0.0]]))])
    cont = out * plant.sys * force
    # u_k = R y_{k-n}: the sensor, actuator and digital-loop delays as n shifts of h
    K = _shift(max(n, 1), float(R), h)
    return lft(zoh(cont, h), K)


@dataclass
class CoveredTest:
    """The friction test of one gain proved over a payload sub-range: the nominal multiplier at
    the middle mass, its frequency condition over the uncertain loop, and the loop's robust
    stability.  ``stable`` only when all three hold."""

    R: float
    m_range: tuple
    slope: float
    multiplier: Multiplier | None
    nominal_margin: float
    fdi: RobustFDI | None
    stability_margin: float          # robstab's proved margin of G_delta (> 1: robustly stable)
    seconds: float
    reason: str = ""
    stability: object = field(repr=False, default=None)
    covers: str = ""                 # what the set holds besides the masses (strut band, input uncertainty)

    @property
    def stable(self) -> bool:
        return bool(self.multiplier is not None and self.fdi is not None and self.fdi.proved
                    and self.stability_margin > 1)

    def summary(self) -> dict:
        from qcar.io.jsonvalues import finite_or_none as fin

        M = self.multiplier
        return {"test": f"zames-falb FIR order {TEST_ORDER}, slope F_coul/eps, step Ts/{STEPS}, "
                        "multiplier fixed at the middle mass, covered over the range",
                "stable": self.stable, "covered_kg": [float(m) for m in self.m_range],
                "multiplier": None if M is None else {"causal": [float(c) for c in M.causal],
                                                      "anticausal": [float(a) for a in M.anticausal]},
                "nominal_lmi_margin": fin(self.nominal_margin),
                "fdi_level": None if self.fdi is None else fin(self.fdi.level),
                "fdi_lower": None if self.fdi is None else fin(self.fdi.sweep_lower),
                "stability_margin": fin(self.stability_margin),
                "seconds": round(self.seconds, 2), "reason": self.reason,
                "proves": f"every mass of the range{self.covers} (the LFR's model)"}


def _stability_margin(G, h: float):
    """robstab's margin of G, or nan when it is not proved on the whole circle: a margin that a
    budget-limited proof left on the grid's points is no proof of stability."""
    omega = np.geomspace(1.0, 0.999 * math.pi / h, 200)
    res = robstab(G, omega)
    if res.coverage is None:        # (the grid's guarantee only, or no loop to prove)
        return math.nan, res
    return float(res.lower), res


def covered_test(p: Params, spec: UncertaintySpec, R: float, order: int = TEST_ORDER, Ts: float = 1e-3,
                 progress=None, multiplier: Multiplier | None = None, criterion: str = "zames-falb") -> CoveredTest:
    """The absolute-stability test of velocity feedback R over spec.m_range with the spec's strut
    band and input uncertainty: the multiplier of ``criterion`` (order ``order``) searched at the
    middle mass, or ``multiplier`` given; ``progress(text)`` is told of each step."""
    _check_friction(p)
    t0 = time.perf_counter()
    k = coulomb_slope(p)
    lo, hi = (float(m) for m in spec.m_range)
    say = progress or (lambda text: None)
    margin = math.nan
    covers = (f", strut band +-{100 * spec.eta_c:g} % / +-{100 * spec.eta_d:g} % (spring / damper)"
              if spec.eta_c or spec.eta_d else ", no strut band")
    covers += f", input uncertainty {spec.input_unc:g}" if spec.input_unc else ", no input uncertainty"
    if multiplier is None:
        v = friction_test(p, 0.5 * (lo + hi), float(R), criterion, order=order, Ts=Ts)
        say(f"friction test: multiplier at m_C = {0.5 * (lo + hi):g} kg {'found' if v.stable else 'NOT found'} "
            f"in {time.perf_counter() - t0:.1f} s")
        if not v.stable:
            return CoveredTest(float(R), (lo, hi), k, None, float(v.result.margin), None, math.nan,
                               time.perf_counter() - t0, f"no multiplier at the middle mass ({v.result.reason})",
                               covers=covers)
        multiplier, margin = v.result.multiplier, float(v.result.margin)
    G = uncertain_friction_loop(p, spec, float(R), Ts)
    t = time.perf_counter()
    sm, st = _stability_margin(G, Ts / STEPS)
    say(f"friction test: robust stability of the uncertain loop, margin {sm:.4g}, in {time.perf_counter() - t:.1f} s")
    if not sm > 1:
        why = ("the uncertain friction loop is not proved robustly stable"
               + ("" if math.isfinite(sm) else f" (robstab's proof did not close on the whole circle: "
                                                 f"{st.guarantee}, grid margin {st.lower:.4g})"))
        return CoveredTest(float(R), (lo, hi), k, multiplier, margin, None, sm, time.perf_counter() - t0,
                           why, st, covers)
    t = time.perf_counter()
    fdi = robust_fdi(G, multiplier, k)
    say(f"friction test: frequency condition over the range {'proved' if fdi.proved else 'NOT proved'} "
        f"(level {fdi.level:.4g}) in {time.perf_counter() - t:.1f} s")
    return CoveredTest(float(R), (lo, hi), k, multiplier, margin, fdi, sm, time.perf_counter() - t0,
                       fdi.reason, st, covers)


def check_covered(p: Params, spec: UncertaintySpec, R: float, multiplier: Multiplier, fdi_coverage,
                  stability, Ts: float = 1e-3) -> list[str]:
    """Re-verify a covered test without an LMI: the multiplier in its class, the frequency
    condition's cover and the robust-stability proof against the uncertain loop rebuilt from the
    rig and the spec.  [] when all hold."""
    from qcar.robust import check_certificate

    problems = []
    if not multiplier.l1() < multiplier.m0:
        problems.append(f"the multiplier's taps sum to {multiplier.l1():.9g}, not below m0 = {multiplier.m0:g}")
    G = uncertain_friction_loop(p, spec, float(R), Ts)
    chk = check_fdi(G, multiplier, coulomb_slope(p), fdi_coverage)
    if not chk.ok:
        problems += [f"frequency condition: {x}" for x in chk.problems]
    stab = check_certificate(stability, G)
    if not (stab.ok and stab.upper < 1 and stability.lower > 1):   # (the proved peak itself below 1)
        problems += [f"robust stability: {x}" for x in (stab.problems or [f"margin {stability.lower:.6g}, proved "
                                                                           f"peak {stab.upper:.6g}: not below 1"])]
    return problems
