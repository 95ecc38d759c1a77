"""The screening model of the strut's friction: an added strut damping and the locked strut.

Coulomb friction acts on the loop like a strut damping that depends on the amplitude, between 0
(large, fast motions) and infinity (the stuck strut): its describing function is 4 F / (pi A w)
at a slip-speed amplitude A w. The screening model therefore adds a damping d_add >= 0 [N s/m]
in parallel with the strut's viscous part, as one real parameter delta_f in [-1, 1]:

    d_add(delta_f) = k (1 + delta_f) / (1 - rho delta_f),   delta_f = -1: 0, delta_f = 1: D_max

a bilinear (Cayley-type) map: k = d_add at delta_f = 0 is the strut's configured damping and
rho = 1 - 2 k / D_max. At rho = 1 the map would reach d_add = infinity at delta_f = 1, but there
the loop is ill-posed (the strut's fast mode -d_add / m_eff escapes to -infinity, det(I - M Delta)
= 0 at infinite frequency), which no mu bound can cover. So the map stops at D_max: the
describing-function damping of the largest friction force at the slip speed of the friction
model's stick window (4 max(F_stat, F_coul) / (pi eps)), capped where the strut's fast mode
reaches the controller's sample rate (near the ill-posed end the describing function's error disc
leaves the mu upper bound loose for every gain). Beyond it the strut is taken as stuck, checked
as its own linear mode (``locked_mode``): phi held at the trim, the chassis and the wheel one body
on the tyre, and the actuator's force taken up inside the locked strut, so the controller runs
open loop.

The damping's force enters the trim-point LFR's input column of F_act (both are strut forces),
driven by the arm's rate phi_dot; the strut's speed is l_S'(m) phi_dot, so the mass-dependent
lever l_S' is folded into the parameter: the channel's range in d_add l_S' is [0, D_max max|l_S'|],
which covers d_add in [0, D_max] at every mass of the range without a delta_TP repetition.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qcar.plant.linear import INPUTS, jacobian, trim
from qcar.plant.params import Params, ParamsError
from qcar.robust import UncertainSystem, UReal, as_uncertain, lft, ultidyn

from .spec import FR, FRD, FRICTION_CLAIMS, UncertaintySpec

__all__ = ["FRICTION_MODEL", "FRICTION_CHECK_MASSES", "DF_ERROR", "FrictionMap", "friction_map", "with_friction",
           "locked_strut", "LockedMode", "locked_mode", "strut_lever"]

# the name the certificate's claims give the screening model (claims.uncertainty.friction)
FRICTION_MODEL = FRICTION_CLAIMS[True]
# The describing function's error disc: the relative RMS of a square wave's harmonics above its
# fundamental, sqrt(pi^2 / 8 - 1). The Coulomb force of a slipping strut is that square wave; the
# equivalent damping keeps only its fundamental, and what the rest (and the stick phases, the
# Stribeck excess above F_coul and its lag) does to the first harmonic of the loop is covered as a
# complex relative error of this size on the added damping (docs/uncertain-model.md, section 2.1).
DF_ERROR = math.sqrt(math.pi ** 2 / 8 - 1)
FRICTION_CHECK_MASSES = 41   # masses of the locked mode's check (the locked rig's coefficients)
CAP_TS = 1e-3   # [s] the sample time whose rate caps D_max on the continuous loop (the rig's controller)


def strut_lever(p: Params, m_C: float) -> float:
    """l_S'(m_C) = d l_S / d phi at the trim [m/rad]."""
    tr = trim(p, m_C)
    return -p.geometry.l_A * p.geometry.l_T * math.sin(tr.phi0) / tr.l_S0


@dataclass(frozen=True)
class FrictionMap:
    """d_add(delta_f) over a mass range: k, D_max [N s/m], rho, and the lever l_S' (sign and
    the largest magnitude over the range) that turns d_add into the channel's gain on phi_dot."""

    k: float
    d_max: float
    rho: float
    sign: float
    lever_max: float

    def value(self, delta, m_C=None, lever=None):
        """d_add [N s/m] at delta_f (at mass m_C: the channel's gain divided by |l_S'(m_C)|)."""
        g = self.k * self.lever_max * (1 + np.asarray(delta, float)) / (1 - self.rho * np.asarray(delta, float))
        return g / abs(lever) if lever is not None else g / self.lever_max

    def delta(self, d_add, lever):
        """delta_f of an added damping d_add [N s/m] at a mass whose lever is ``lever``."""
        g = d_add * abs(lever) / (self.k * self.lever_max)
        return (g - 1) / (g * self.rho + 1)


def friction_map(p: Params, spec: UncertaintySpec, Ts: float | None = None) -> FrictionMap:
    """The map of the spec's mass range: k the configured strut damping (damper + viscous
    friction), D_max from the friction model's largest force and stick window. ``Ts``: the map of
    the sampled-data loop, whose ZOH model of the LFR (qcar.uncertainty.loops) holds only while
    the strut's fast mode under the added damping (rate d_add |dphi_ddot/dphi_dot per N s/m|)
    is slower than 1/Ts: D_max is capped there."""
    fr = p.friction
    if fr.model == "none":
        raise ParamsError(f"{p.source}: friction.model = 'none': the friction screening model needs the "
                          "rig's friction (use --friction off for a rig without)")
    force = max(float(fr.F_stat), float(fr.F_coul))
    if not (force > 0 and fr.eps > 0):
        raise ParamsError(f"{p.source}: friction F_stat/F_coul = {force!r} N, eps = {fr.eps!r} m/s: the screening "
                          "model needs a positive friction force and stick window")
    lo, hi = (float(m) for m in spec.m_range)
    k = float(jacobian(p, 0.5 * (lo + hi)).d_C0)
    d_max = 4 * force / (math.pi * float(fr.eps))
    # The map ends where the strut's fast mode reaches the sample rate, on the continuous loop too
    # (at the rig's CAP_TS): next to the map's ill-posed end (rho -> 1) the describing function's
    # error disc leaves the mu upper bound loose by a few per cent for every gain; the stuck strut
    # beyond is the locked mode (docs/uncertain-model.md, section 2.1).
    rate = max(abs(float(jacobian(p, m).Ad[3, 3])) for m in np.linspace(lo, hi, FRICTION_CHECK_MASSES))
    d_max = min(d_max, 1.0 / (float(CAP_TS if Ts is None else Ts) * rate))
    if not d_max > 4 * k:
        raise ParamsError(f"{p.source}: friction D_max = {d_max:g} N s/m is not above 4 x the strut's damping "
                          f"{k:g} N s/m: the screening model's map needs a wider range")
    levers = [strut_lever(p, m) for m in np.linspace(lo, hi, FRICTION_CHECK_MASSES)]
    if min(levers) * max(levers) <= 0:
        raise ParamsError(f"{p.source}: the strut's lever l_S' changes sign over {lo:g}:{hi:g} kg")
    return FrictionMap(k, d_max, 1 - 2 * k / d_max, float(np.sign(levers[0])), max(abs(v) for v in levers))


def with_friction(p: Params, spec: UncertaintySpec, sys: UncertainSystem, inputs,
                  Ts: float | None = None) -> tuple[UncertainSystem, FrictionMap]:
    """The plant LFR ``sys`` (states STATES, inputs ``inputs`` with F_act among them) with the added
    strut damping closed around it: F_act += -d_add l_S' phi_dot, as the real atom delta_f; and
    the map it used (``Ts``: the sampled-data loop's, see friction_map)."""
    if "F_act" not in inputs:
        raise ParamsError("the friction screening model needs a plant LFR with the input F_act")
    if not set(inputs) <= set(INPUTS):
        raise ParamsError(f"inputs {inputs!r}: allowed names are {', '.join(INPUTS)}")
    fm = friction_map(p, spec, Ts)
    j = list(inputs).index("F_act")
    n_in = len(inputs)
    # the plant with phi_dot as an extra (last) output and the damping's force as an extra input
    C = np.vstack([sys.C, np.eye(sys.nstates)[3:4]])
    D = np.vstack([sys.D, np.zeros((1, sys.D.shape[1]))])
    widen = np.hstack([np.eye(n_in), np.eye(n_in)[:, j:j + 1]])     # [u; F_f] -> u with F_act += F_f
    P = UncertainSystem(sys.A, sys.B, C, D, sys.occ, sys.dt) * as_uncertain(widen)
    g0 = fm.k * fm.lever_max
    r = math.sqrt(g0 * (1 + fm.rho))
    # F_f = -sign(l_S') g phi_dot with g = g0 (1 + delta) / (1 - rho delta) = g0 + r^2 delta / (1 - rho delta)
    K = UncertainSystem(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)),
                        np.array([[fm.rho, r], [-fm.sign * r, -fm.sign * g0]]), [(UReal(FR, 0.0, -1.0, 1.0), 1, 1)])
    # the describing function's error: F_f (1 + DF_ERROR Delta_f), ||Delta_f||_inf <= 1
    K = (1 + DF_ERROR * ultidyn(FRD, (1, 1))) * K
    return lft(P, K), fm


def locked_strut(p: Params, m_C: float) -> np.ndarray:
    """The stuck strut's 2x2 state matrix on [z_C, z_C_dot] at m_C [kg]: phi held at its trim by
    whatever strut force that takes (the strut force is a generalised force on phi alone), the
    chassis and the wheel then one body on the tyre. The strut's rates do not enter (they act
    through phi and phi_dot only), nor does F_act (it is part of the strut force)."""
    J = jacobian(p, m_C)
    A, bF = J.A, J.B[:, INPUTS.index("F_act")]
    row = A[1] - bF[1] / bF[3] * A[3]
    return np.array([[0.0, 1.0], row[:2]])


@dataclass
class LockedMode:
    """The locked strut's check: the locked rig's eigenvalues over the masses, the controller's
    own poles (it runs open loop while the strut sticks), and the verdict."""

    stable: bool
    masses: np.ndarray
    rig_max_real: float          # largest real part of the locked rig's eigenvalues [1/s]
    controller_radius: float     # the discrete controller's spectral radius (0: static gain)

    def summary(self) -> dict:
        return {"stable": self.stable, "masses_checked": int(len(self.masses)),
                "rig_max_real_part": float(self.rig_max_real), "controller_spectral_radius": float(self.controller_radius)}


def locked_mode(p: Params, spec: UncertaintySpec, ctrl=None) -> LockedMode:
    """The stuck strut as its own linear mode over spec.m_range: the loop is open there (the
    actuator's force is taken up inside the locked strut), so its poles are the locked rig's, the
    actuator's and sensors' (stable lags by their parameters) and the controller's. ``ctrl``: a
    number (a static gain), a qcar.controllers controller or None (static)."""
    lo, hi = (float(m) for m in spec.m_range)
    masses = np.linspace(lo, hi, FRICTION_CHECK_MASSES)
    rig = max(float(np.linalg.eigvals(locked_strut(p, m)).real.max()) for m in masses)
    A = getattr(ctrl, "A", None)
    radius = float(np.abs(np.linalg.eigvals(np.asarray(A, float))).max()) if A is not None and np.size(A) else 0.0
    return LockedMode(bool(rig < 0 and radius < 1), masses, rig, radius)
