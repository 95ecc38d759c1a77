"""Trim (static equilibrium vs payload) and the linearised LTI models (python-control)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qcar import _plant
from qcar.plant.params import Params, ParamsError

__all__ = ["trim", "Trim", "trim_table", "linearize", "jacobian", "Jacobian", "actuator_model",
           "sensor_model", "loop_delay_model", "STATES", "INPUTS", "OUTPUTS", "check_names", "check_outputs",
           "actuator_tf", "sensor_tf", "loop_delay_tf", "pade_coefficients", "delayed_lag2"]


@dataclass(frozen=True)
class Trim:
    """Static equilibrium of the rig at chassis mass m_C (at rest, road at 0, no actuator force)."""

    m_C: float     # [kg]
    phi0: float    # arm angle [rad]
    z_C0: float    # chassis (pivot) height [m]; 0 = pivot at the unloaded wheel centre's height
    F_S0: float    # static strut force [N]
    l_S0: float    # strut length [m]
    F_R0: float    # static tyre load [N]
    z_W0: float    # wheel height [m] (negative: tyre compressed)

    @property
    def phi0_deg(self) -> float:
        return math.degrees(self.phi0)


def trim(p: Params, m_C: float) -> Trim:
    """The static equilibrium from the model's own balance (docs/model.md, erratum 2)."""
    if not (isinstance(m_C, (int, float)) and math.isfinite(m_C) and m_C > 0):
        raise ParamsError(f"m_C = {m_C!r} kg must be a positive, finite chassis mass")
    try:
        t = _plant.equilibrium(p.to_core(), float(m_C))
    except ValueError as e:
        raise ParamsError(str(e)) from None
    values = (t.m_C, t.phi0, t.z_C0, t.F_S0, t.l_S0, t.F_R0, t.z_W0)
    if not all(math.isfinite(v) for v in values):  # overflow in the balance: never a trim to print
        raise ParamsError(f"{p.source}: no finite equilibrium at m_C = {m_C:g} kg (the balance overflows: "
                          "check the magnitudes of masses, spring and tyre)")
    return Trim(*values)


def trim_table(p: Params, masses) -> list[Trim]:
    return [trim(p, m) for m in masses]


# ==========================================================================================
# Linearisation at the trim (analytic Jacobian) and the actuator/sensor/loop LTI models
# ==========================================================================================
STATES = ["z_C", "z_C_dot", "phi", "phi_dot"]
INPUTS = ["z_R", "z_R_dot", "F_act"]
OUTPUTS = {
    "z_C_ddot": "chassis acceleration [m/s^2]",
    "phi": "arm angle deviation from the trim [rad]",
    "z_C_dot": "chassis velocity [m/s]",
    "z_C": "chassis height deviation from the trim [m]",
    "deflection": "strut compression l_S0 - l_S [m] (positive: the strut shortens)",
    "tyre_load": "dynamic tyre load F_R - F_R0 [N] (positive: more load)",
    "strut_velocity": "strut extension rate l_S_dot = l_S' phi_dot [m/s] (the friction's slip speed)",
}
DEFAULT_OUTPUTS = ("z_C_ddot", "phi")  # eq. (14)


@dataclass(frozen=True)
class Jacobian:
    """The rigid-body model linearised at one trim: xdot = A x + B u, plus the output rows.

    ``A`` is split as A = A0 + c_C0 * Ac + d_C0 * Ad (and B, C, D likewise only through A0):
    the strut rates enter the linear model only via dF_S/dphi = -c l_S' and
    dF_S/dphi_dot = -d l_S', which is what eq. (15) and the trim-point LFR build on."""

    m_C: float
    c_C0: float    # strut spring rate used [N/m]
    d_C0: float    # strut damping rate used (incl. the linearised friction) [N s/m]
    A0: np.ndarray  # 4x4, the part without strut rates
    Ac: np.ndarray  # 4x4, per N/m of spring rate
    Ad: np.ndarray  # 4x4, per N s/m of damping rate
    B: np.ndarray   # 4x3
    rows: dict      # output name -> (C0, Cc, Cd, D) row vectors (C = C0 + c Cc + d Cd)

    @property
    def A(self) -> np.ndarray:
        return self.A0 + self.c_C0 * self.Ac + self.d_C0 * self.Ad

    def C(self, name: str) -> np.ndarray:
        C0, Cc, Cd, _ = self.rows[name]
        return C0 + self.c_C0 * Cc + self.d_C0 * Cd

    def D(self, name: str) -> np.ndarray:
        return self.rows[name][3]


def _strut_rates(p: Params, m_C: float, tr: Trim) -> tuple[float, float]:
    """Local spring and damper rates at the trim [N/m], [N s/m].

    Linear characteristics give p.spring.c, p.damper.d exactly; a tabulated one is
    differentiated by a central difference of the C++ characteristic (the same cubic the
    simulator uses) over +-1e-6 rad of arm angle / +-1e-6 m/s of strut speed."""
    c = float(p.spring.c)
    d = float(p.damper.d)
    if len(p.spring.table_compression) or len(p.damper.table_velocity):
        model = _plant.Model(p.replace(**{"friction.model": "none"}).to_core(), float(m_C))
        x0 = np.asarray(model.trim_state(), float)
        ls1 = -p.geometry.l_A * p.geometry.l_T * math.sin(tr.phi0) / tr.l_S0
        h = 1e-6
        if len(p.spring.table_compression):
            xp, xm = x0.copy(), x0.copy()
            xp[2] += h
            xm[2] -= h
            dF = model.forces(xp).F_spring - model.forces(xm).F_spring
            c = -dF / (2 * h) / ls1   # dF_spring/dphi = -c l_S'
        if len(p.damper.table_velocity):
            xp, xm = x0.copy(), x0.copy()
            xp[3] += h / ls1
            xm[3] -= h / ls1
            d = -(model.forces(xp).F_damper - model.forces(xm).F_damper) / (2 * h)
    return c, d


def jacobian(p: Params, m_C: float, *, c_C0: float | None = None, d_C0: float | None = None,
             friction: bool = True) -> Jacobian:
    """Analytic Jacobian of the rigid-body right-hand side at the trim for mass m_C [kg].

    c_C0, d_C0: strut spring [N/m] and damping [N s/m] rates to use (default: the local
    rates of the configured characteristics; the paper's "user-defined mean values").
    friction: add the friction model's viscous coefficient d_visc to d_C0 (the linearised
    friction: in slip F_fric = -L sign(v) - d_visc v, whose derivative in v is -d_visc; the
    stick phase and the Coulomb level are not linear and are left out, see docs)."""
    tr = trim(p, m_C)
    g, mW = p.masses.gravity, p.masses.m_W
    lA, lT, ls = p.geometry.l_A, p.geometry.l_T, p.geometry.l_Tstar
    cW, dW = p.tyre.c_W, p.tyre.d_W
    c_loc, d_loc = _strut_rates(p, m_C, tr)
    c = c_loc if c_C0 is None else float(c_C0)
    d = d_loc if d_C0 is None else float(d_C0)
    if friction and p.friction.model != "none":
        d += p.friction.d_visc
    s, co = math.sin(tr.phi0), math.cos(tr.phi0)
    lS = tr.l_S0
    l1 = -lA * lT * s / lS                       # l_S'  [m/rad]
    l2 = (-lA * lT * co - l1 * l1) / lS          # l_S'' [m/rad^2]
    ms = m_C + mW * co * co
    # gradients over v = [z_C, z_C_dot, phi, phi_dot, z_R, z_R_dot, F_act] at phi_dot = 0
    gFR = np.array([-cW, -dW, -cW * ls * s, -dW * ls * s, cW, dW, 0.0])
    gFS0 = np.array([0, 0, 0, 0, 0, 0, 1.0])     # without strut rates: only F_act
    gFSc = np.array([0, 0, -l1, 0, 0, 0, 0.0])   # per unit c: dF_spring = -c l_S' dphi
    gFSd = np.array([0, 0, 0, -l1, 0, 0, 0.0])   # per unit d: dF_damper = -d l_S' dphi_dot
    e_phi = np.array([0, 0, 1.0, 0, 0, 0, 0])
    # h_z = F_R - (m_C + m_W) g - m_W l* cos(phi) phi_dot^2: the phi_dot^2 term has zero gradient
    ghz = gFR
    # h_phi = l_S' F_S + l* sin(phi) F_R - m_W g l* sin(phi)
    ghp0 = (l2 * tr.F_S0 * e_phi + l1 * gFS0 + ls * (co * tr.F_R0 * e_phi + s * gFR)
            - mW * g * ls * co * e_phi)
    ghpc, ghpd = l1 * gFSc, l1 * gFSd
    # h_z = h_phi = 0 at the trim, so only the numerators' gradients survive:
    zr = lambda gz, gp: (ls * gz - s * gp) / (ls * ms)
    pr = lambda gz, gp: ((m_C + mW) * gp - mW * ls * s * gz) / (mW * ls * ls * ms)
    z0, zc, zd = zr(ghz, ghp0), zr(0 * ghz, ghpc), zr(0 * ghz, ghpd)
    p0, pc, pd = pr(ghz, ghp0), pr(0 * ghz, ghpc), pr(0 * ghz, ghpd)
    A0 = np.zeros((4, 4))
    A0[0, 1] = A0[2, 3] = 1.0
    A0[1], A0[3] = z0[:4], p0[:4]
    Ac, Ad = np.zeros((4, 4)), np.zeros((4, 4))
    Ac[1], Ac[3] = zc[:4], pc[:4]
    Ad[1], Ad[3] = zd[:4], pd[:4]
    B = np.zeros((4, 3))
    B[1], B[3] = z0[4:], p0[4:]
    eye = np.eye(4)
    zero4, zero3 = np.zeros(4), np.zeros(3)
    rows = {
        "z_C_ddot": (A0[1], Ac[1], Ad[1], B[1]),
        "phi": (eye[2], zero4, zero4, zero3),
        "z_C_dot": (eye[1], zero4, zero4, zero3),
        "z_C": (eye[0], zero4, zero4, zero3),
        "deflection": (-l1 * eye[2], zero4, zero4, zero3),
        "strut_velocity": (l1 * eye[3], zero4, zero4, zero3),
        "tyre_load": (gFR[:4], zero4, zero4, gFR[4:]),
    }
    return Jacobian(float(m_C), c, d, A0, Ac, Ad, B, rows)


def check_names(names, allowed, what) -> list[str]:
    """names (one or a list) checked against the allowed ones, else ParamsError naming them."""
    names = [names] if isinstance(names, str) else list(names)
    bad = [o for o in names if o not in allowed]
    if bad or not names:
        raise ParamsError(f"{what} {bad or names!r}: allowed names are {', '.join(allowed)}")
    return names


def check_outputs(outputs) -> list[str]:
    return check_names(outputs, OUTPUTS, "outputs")


def linearize(p: Params, m_C: float, outputs=DEFAULT_OUTPUTS, *, c_C0: float | None = None,
              d_C0: float | None = None, friction: bool = True):
    """The rig linearised at the trim for chassis mass m_C [kg] as a python-control StateSpace.

    States [z_C, z_C_dot, phi, phi_dot] (deviations from the trim; m, m/s, rad, rad/s),
    inputs [z_R, z_R_dot, F_act] (m, m/s, N), outputs by name from ``OUTPUTS`` (default
    eq. 14: [z_C_ddot, phi]).  See ``jacobian`` for c_C0, d_C0 and friction."""
    import control as ct

    outputs = check_outputs(outputs)
    J = jacobian(p, m_C, c_C0=c_C0, d_C0=d_C0, friction=friction)
    C = np.array([J.C(o) for o in outputs])
    D = np.array([J.D(o) for o in outputs])
    return ct.ss(J.A, J.B, C, D, inputs=INPUTS, outputs=list(outputs), states=STATES,
                 name=f"rig_{m_C:g}kg".replace(".", "p"))  # python-control forbids "." in names


def pade_coefficients(tau: float, order: int):
    """(num, den), highest power first, den monic: the [order/order] Pade approximant of
    exp(-s tau), den(s) = sum_k c_k (s tau)^k with c_k = (2n - k)! n! / ((2n)! k! (n - k)!) and
    num(s) = den(-s); ([1], [1]) for tau = 0 or order 0.  (Plain numbers: the mu analysis builds
    its systems without importing python-control.)"""
    if not (isinstance(order, int) and order >= 0):
        raise ParamsError(f"pade order {order!r}: must be an integer >= 0 (0: no delay)")
    if tau <= 0 or order == 0:
        return np.array([1.0]), np.array([1.0])
    n, f = order, math.factorial
    c = np.array([f(2 * n - k) * f(n) / (f(2 * n) * f(k) * f(n - k)) * tau ** k for k in range(n + 1)])
    den = c[::-1] / c[-1]
    num = (c * (-1.0) ** np.arange(n + 1))[::-1] / c[-1]
    return num, den


def _lag2_coefficients(T: float, d: float):
    """1 / (T^2 s^2 + 2 d T s + 1) (1 for T = 0)."""
    return (np.array([1.0]), np.array([T * T, 2 * d * T, 1.0])) if T > 0 else (np.array([1.0]), np.array([1.0]))


def delayed_lag2(tau: float, T: float, d: float, pade_order: int):
    """(num, den) of Pade(tau) / (T^2 s^2 + 2 d T s + 1)."""
    (n1, d1), (n2, d2) = pade_coefficients(tau, pade_order), _lag2_coefficients(T, d)
    return np.polymul(n1, n2), np.polymul(d1, d2)


def actuator_tf(p: Params, pade_order: int = 1):
    """(num, den) of G_Act(s) = Pade(tau_Act) / (T^2 s^2 + 2 d T s + 1) (eq. 13; docs/model.md, erratum 4)."""
    a = p.actuator
    return delayed_lag2(a.tau, a.T, a.d, pade_order)


def _named_ss(num_den, inputs, outputs, name):
    import control as ct

    return ct.ss(ct.tf(*num_den), inputs=inputs, outputs=outputs, name=name)


def actuator_model(p: Params, pade_order: int = 1):
    """Eq. (13) as docs/model.md, erratum 4, corrects it: G_Act = Pade(tau_Act) / (T^2 s^2 + 2 d T s + 1).
    Input ``u_act`` [N] (the commanded force), output ``F_act`` [N]."""
    return _named_ss(actuator_tf(p, pade_order), ["u_act"], ["F_act"], "actuator")


SENSOR_SIGNAL = {"acceleration": "z_C_ddot", "arm_angle": "phi", "velocity": "z_C_dot"}


def sensor_tf(p: Params, which: str = "velocity", pade_order: int = 1):
    """(num, den) of the configured sensor: second-order lag T, d and transport delay tau."""
    if which not in SENSOR_SIGNAL:
        raise ParamsError(f"sensor {which!r}: allowed are {', '.join(SENSOR_SIGNAL)}")
    s = getattr(p.sensors, which)
    return delayed_lag2(s.tau, s.T, s.d, pade_order)


def sensor_model(p: Params, which: str = "velocity", pade_order: int = 1):
    """The configured sensor (second-order lag T, d and transport delay tau) as an LTI system:
    input the true signal (``z_C_ddot``, ``phi`` or ``z_C_dot``), output ``<signal>_meas``."""
    num_den = sensor_tf(p, which, pade_order)
    sig = SENSOR_SIGNAL[which]
    return _named_ss(num_den, [sig], [sig + "_meas"], f"sensor_{which}")


def loop_delay_tf(Ts: float = 1e-3, pade_order: int = 1):
    """(num, den) of the digital loop's delay exp(-1.5 Ts s) (see loop_delay_model)."""
    if not (Ts > 0 and math.isfinite(Ts)):
        raise ParamsError(f"Ts = {Ts!r} s: the controller sample time must be positive")
    return pade_coefficients(1.5 * Ts, pade_order)


def loop_delay_model(Ts: float = 1e-3, pade_order: int = 1):
    """The digital loop as a delay: one sample of compute delay plus the zero-order hold's
    average delay Ts/2, i.e. exp(-1.5 Ts s) as a Pade approximation.  Input ``y_meas``,
    output ``y_held``.  (The ZOH's magnitude droop sinc(w Ts/2) is < 1 % below 45 Hz at
    Ts = 1 ms and is left out; docs/uncertain-model.md.)"""
    return _named_ss(loop_delay_tf(Ts, pade_order), ["y_meas"], ["y_held"], "loop_delay")
