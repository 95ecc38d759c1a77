"""The rig's weighted generalised plant for synthesis (the paper's Fig. 7a).

Inputs [w (Delta channels); d; u], outputs [z (Delta channels); e; y]:
    d = [road (normalised; through the road filter to z_R and z_R_dot = s z_R),
         noise on each measurement (normalised), the phi trim offset (normalised)]
    e = [W_acc z_C_ddot, W_travel deflection, W_tyre tyre_load, W_force u]
    y = the chosen measurements (subset of z_C_ddot, phi, z_C_dot) after their sensor lag and
        the digital loop's delay (1.5 Ts Pade, as in the robust-stability set-up), plus noise.
The uncertain part is the trim-point LFR of qcar.uncertainty (plant_lfr, reduced by default)
with the strut (delta_c, delta_d) channels and the actuator's input uncertainty (actuator_lfr)
-- the same objects rs_setup analyses; with spec.friction also the strut friction's screening
(an added strut damping as the real atom delta_f, on the sampled-data loop's map at Ts: the
D step covers it like the other real parameters).  The controller knows only its design point (the
mid-range mass by default): phi is measured relative to that trim, and the phi offset at the
other masses, phi0(m) - phi0(m_design), enters as a low-frequency disturbance (the
``phi_offset`` weight), so the synthesis must keep the controller's DC gain from phi small
(a wash-out) instead of pushing a static force.

Travel and tyre load (errors only, never measured) are rows of the same uncertain LFR, so
they vary with the payload too (reduced_lfr realises rows with structural zeros, such as
the deflection row, in their own delta_TP blocks).

Wash-out (``weights.washout`` [Hz], rig/weights.toml): every measurement passes a fixed
first-order wash-out s/(s + 2 pi f) before the controller K' the H-infinity step designs,
and the exported controller is K' times that wash-out.  Its DC gain is then exactly zero
from every input: no static force from the phi trim offset at masses other than the design
point, none from a sensor bias, and no integration of the chassis velocity (an H-infinity
controller may otherwise put a pole at the plant's zero at s = 0: a design without the wash-out
had one at z = 0.9999945, a sky-spring on the integrated velocity).
The noise enters after the wash-out in the synthesis plant, so D21 keeps full row rank at
s = 0 and K' itself has a finite DC gain.  The default measurements are z_C_ddot and z_C_dot
(both 0 at the trim of every mass); phi is optional (docs/synthesis.md has the comparison).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qcar import uncertainty as U
from qcar.plant.linear import loop_delay_model, sensor_model, trim
from qcar.plant.params import Params, ParamsError
from qcar.robust import append, as_uncertain, lftdata, vstack
from qcar.uncertainty import SENSOR_OF

from .weights import Weights

__all__ = ["RigPlant", "rig_plant", "washout_filter", "MEASUREMENTS", "DEFAULT_MEASUREMENTS", "SENSOR_OF"]

MEASUREMENTS = ("z_C_ddot", "phi", "z_C_dot")
DEFAULT_MEASUREMENTS = ("z_C_ddot", "z_C_dot")
LFR_OUTPUTS = ("z_C_ddot", "phi", "z_C_dot", "deflection", "tyre_load")
PLANT_INPUTS = ("z_R", "z_R_dot", "F_act")


@dataclass
class RigPlant:
    """The generalised plant: ``P`` (python-control StateSpace, inputs [w; d; u], outputs
    [z; e; y]), ``blocks`` (r, c) per Delta block (the performance block last), the uncertain
    system ``open_loop`` (inputs [d; u], outputs [e; y]) it came from, names and sizes."""

    P: object
    blocks: list
    blk: np.ndarray            # the true (mixed) structure of the Delta channels (lftdata)
    names: list
    open_loop: object
    measurements: list
    disturbances: list
    errors: list
    m_design: float
    y_trim: list               # trim outputs at the design mass, one per measurement
    washout: object = None     # diag wash-out (ny x ny StateSpace) in front of K', or None
    friction: object = None    # the friction screening's FrictionMap (spec.friction), or None

    @property
    def ny(self):
        return len(self.measurements)


def _extended_plant(p, spec, kind, order, Ts):
    """The plant LFR with outputs LFR_OUTPUTS (measurements, then deflection, tyre_load); with
    spec.friction the screening's added strut damping on the map of the sampled-data loop at
    ``Ts`` (the loop the exported controller is checked and certified on, so design and check
    cover the same dampings)."""
    pl = U.plant_lfr(p, spec, kind, order=order, Ts=Ts if spec.friction else None, outputs=LFR_OUTPUTS,
                     inputs=PLANT_INPUTS)
    return pl.sys, pl


def _washout_tf(freq_hz: float):
    import control as ct

    return ct.tf([1.0, 0.0], [1.0, 2 * math.pi * freq_hz])


def washout_filter(freq_hz: float, n: int):
    """diag of n first-order wash-outs s/(s + 2 pi freq) (None for freq 0)."""
    return _diag([_washout_tf(freq_hz)] * n) if freq_hz else None


def _road_filter(w, corner_hz):
    """d -> [z_R; z_R_dot] = W(s) [1; s] / (s + a): road velocity ~ W d above the corner."""
    import control as ct

    a = 2 * math.pi * corner_hz
    Wr = w.tf()
    return ct.ss(ct.tf([[Wr.num[0][0]], [np.polymul(Wr.num[0][0], [1, 0])]],
                       [[np.polymul(Wr.den[0][0], [1, a])], [np.polymul(Wr.den[0][0], [1, a])]]))


def _diag(tfs):
    import control as ct

    return ct.append(*[ct.ss(t) for t in tfs]) if len(tfs) > 1 else ct.ss(tfs[0])


def rig_plant(p: Params, spec: U.UncertaintySpec, weights: Weights, measurements=DEFAULT_MEASUREMENTS,
              kind: str = "reduced", order: int = 2, Ts: float = 1e-3, pade_order: int = 1,
              m_design: float | None = None, loop_delay: bool = True, washout: bool = True) -> RigPlant:
    """The weighted generalised plant of the rig (see the module docstring).  loop_delay=False
    leaves out the digital loop's 1.5 Ts Pade (for the sampled-data analysis, which models the
    compute delay and the hold exactly); washout=False leaves out the measurement wash-out
    (for analysing the exported controller, which contains it)."""
    spec.check(p)
    meas = list(measurements)
    bad = [m for m in meas if m not in MEASUREMENTS] or ([] if meas else ["(none)"])
    if bad or len(set(meas)) != len(meas):
        raise ParamsError(f"measurements {meas}: choose distinct names from {list(MEASUREMENTS)}")
    meas = [m for m in MEASUREMENTS if m in meas]
    m_design = float(np.mean(spec.m_range)) if m_design is None else float(m_design)
    S, pl = _extended_plant(p, spec, kind, order, Ts)
    act = U.actuator_lfr(p, spec, pade_order)
    road = as_uncertain(_road_filter(weights.road, weights.road_corner))
    n_dp = 1                                              # disturbances that drive the plant
    # [d_road, u] -> plant inputs [z_R; z_R_dot; F_act]
    pre = append(road, act)
    O = S * pre                                           # -> 5 plant outputs
    nm = len(meas)
    # stack: [o (5); n (nm); d_off; u] from [d_road, n (nm), (d_off,) u]: the phi trim
    # offset is a disturbance only when phi is measured (otherwise post's d_off input is fed 0)
    n_off = 1 if "phi" in meas else 0
    nin = n_dp + nm + n_off + 1
    sel_du = np.zeros((n_dp + 1, nin))
    sel_du[:n_dp, :n_dp] = np.eye(n_dp)
    sel_du[n_dp, -1] = 1.0
    rest = np.zeros((nm + 2, nin))
    rest[:nm, n_dp:n_dp + nm] = np.eye(nm)
    rest[nm, n_dp + nm] = float(n_off)
    rest[nm + 1, -1] = 1.0
    stacked = vstack([O * as_uncertain(sel_du), as_uncertain(rest)])
    wo = washout_filter(weights.washout, len(meas))
    post = _post(p, weights, meas, Ts, pade_order, loop_delay, weights.washout if washout else 0.0)
    gen = as_uncertain(post) * stacked
    M, blk, names = lftdata(gen)
    blocks = []
    for r, c in np.asarray(blk):
        if c == 0:  # (repeated) scalar: each channel its own scalar block in the D step
            blocks += [(1, 1)] * abs(int(r))
        else:
            blocks.append((int(r), int(c)))
    nd, ne = n_dp + nm + n_off, 4
    blocks.append((nd, ne))
    tr = trim(p, m_design)
    y_trim = [{"z_C_ddot": 0.0, "phi": tr.phi0, "z_C_dot": 0.0}[m] for m in meas]
    dist = ["road"] + [f"noise_{m}" for m in meas] + ["phi_offset"] * n_off
    return RigPlant(M, blocks, blk, names, gen, meas, dist, ["acceleration", "travel", "tyre_load", "force"],
                    m_design, y_trim, wo, pl.friction)


def _post(p, weights, meas, Ts, pade_order, loop_delay=True, washout_hz=0.0):
    """[o (5); n (nm); d_off; u] -> [e (4); y (nm)] (known LTI part); ``washout_hz``: the
    wash-out in front of each measurement's noise (0: none)."""
    import control as ct

    nm = len(meas)
    W = weights.errors
    E = _diag([W["acceleration"].tf(), W["travel"].tf(), W["tyre_load"].tf(), W["force"].tf()])
    # e inputs: [z_C_ddot (o0), deflection (o3), tyre_load (o4), u]
    nin = 5 + nm + 2
    Se = np.zeros((4, nin))
    Se[0, 0], Se[1, 3], Se[2, 4], Se[3, nin - 1] = 1, 1, 1, 1
    rows = []
    delay = loop_delay_model(Ts, pade_order)
    for j, m in enumerate(meas):
        sens = sensor_model(p, SENSOR_OF[m], pade_order)
        noise = weights.noise[m].tf()
        sel_o, sel_n = np.zeros((1, nin)), np.zeros((1, nin))
        sel_o[0, LFR_OUTPUTS.index(m)] = 1
        sel_n[0, 5 + j] = 1
        y = ct.ss(sens) * ct.ss([], [], [], sel_o)
        if m == "phi":
            sel_d = np.zeros((1, nin))
            sel_d[0, 5 + nm] = 1
            y = y + ct.ss(weights.phi_offset.tf()) * ct.ss([], [], [], sel_d)
        if washout_hz:
            y = ct.ss(_washout_tf(washout_hz)) * y
        y = y + ct.ss(noise) * ct.ss([], [], [], sel_n)
        rows.append(ct.ss(delay) * y if loop_delay else y)
    parts = [E * ct.ss([], [], [], Se)] + rows
    return _vstack_ss(parts)


def _vstack_ss(parts):
    import control as ct
    from scipy.linalg import block_diag

    A = block_diag(*[np.asarray(x.A, float) for x in parts])
    B = np.vstack([np.asarray(x.B, float) for x in parts])
    C = block_diag(*[np.asarray(x.C, float) for x in parts])
    D = np.vstack([np.asarray(x.D, float) for x in parts])
    return ct.ss(A, B, C, D)
