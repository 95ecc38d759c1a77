"""Python face of the C++ plant: Plant (tick by tick, for the HIL node), simulate(), batches.

A whole simulation runs inside C++ (no Python call per step); signals come back as numpy
arrays without copies.
"""
from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field

import numpy as np

from qcar import _plant
from qcar.io.progress import hook
from qcar.plant.controllers import Controller, Passive, parse_controller_spec
from qcar.plant.params import Params, ParamsError
from qcar.plant.roads import Road

__all__ = ["Plant", "simulate", "simulate_batch", "SimResult", "BatchResult", "SOLVERS", "run_verdict",
           "check_run_options", "check_settle", "fastest_time_constant", "RK4_STABILITY", "QUIET_ROAD",
           "MIN_QUIET_ROAD", "QUIET_RATE", "VERDICTS", "STABLE_VERDICTS"]

SOLVERS = ("fixed", "cvode")
STATE_NAMES = ("z_C", "z_C_dot", "phi", "phi_dot", "F_act", "F_act_dot", "fric_state",
               "s_acc", "s_acc_dot", "s_phi", "s_phi_dot", "s_vel", "s_vel_dot")


# The quiet road after a run [s]: the run verdict's default, and the least it accepts (the second
# half, the tail that the decay rate is fitted over, must hold three 1 s envelope windows every
# 0.5 s; cpp/include/qcar/verdict.hpp). Near the stability limit decay rates are a few 0.01 /s:
# over the 8 s tail of 16 s the threshold's 0.02 /s is a 17 % change of the envelope, and the tail
# averages out the noise-driven motion of the critical mode (docs/model.md, "The run verdict").
QUIET_ROAD = 16.0
MIN_QUIET_ROAD = _plant.VERDICT_OPTIONS["min_quiet"]
# |decay rate| [1/s] below which a run on the quiet road is a limit cycle (docs/model.md, "The run verdict")
QUIET_RATE = _plant.VERDICT_OPTIONS["cycle_rate"]
# The verdicts (SimResult.verdict); stable ones first.
VERDICTS = ("settled", "decaying", "limit cycle", "growing", "diverged", "not judged")
STABLE_VERDICTS = ("settled", "decaying")
# The smallest step [s]: 10 000x below the fastest dynamics of the rig (the tyre's ~1 ms); below
# it a run is all stepping and no physics (and a 1e-12 s step would not end in a lifetime).
MIN_DT = 1e-7
# The most integration steps one run may take (t_end + settle over dt): minutes of C++ (a few
# microseconds a step with the controller); 3600 s at the default dt = 1e-4 s is 3.6e7.
MAX_STEPS = 10 ** 8

# RK4's stability region reaches about 2.78 along the negative real axis: a fixed step must
# keep h / T_fastest below that, or the "divergence" would be the stepper's, not the rig's.
RK4_STABILITY = 2.5


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _check_options(p: Params, Ts, dt, solver, rtol=1e-8, atol=1e-8, seed=0):
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r} is not one of {', '.join(SOLVERS)}")
    if not (_is_real(Ts) and math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts = {Ts!r} s must be a positive sample time")
    if not (_is_real(dt) and math.isfinite(dt) and MIN_DT <= dt <= Ts):
        raise ValueError(f"dt = {dt!r} s must be in [{MIN_DT:g}, Ts = {Ts} s]")
    for name, tol in (("rtol", rtol), ("atol", atol)):
        if not (_is_real(tol) and math.isfinite(tol) and 0 < tol < 1):
            raise ValueError(f"{name} = {tol!r} must be in (0, 1)")
    if not (isinstance(seed, numbers.Integral) and not isinstance(seed, bool) and 0 <= seed < 2 ** 64):
        raise ValueError(f"seed = {seed!r} must be an integer in [0, 2^64)")


def _check_step(p: Params, m_C: float, dt: float, solver: str) -> None:
    """The fixed RK4 step must resolve the fastest dynamics at this mass (else a "divergence" would
    be the stepper's, not the rig's)."""
    if solver != "fixed":
        return
    name, T = fastest_time_constant(p, m_C)
    if dt > RK4_STABILITY * T:
        raise ValueError(f"dt = {dt} s is too large for the fixed RK4 stepper: the fastest dynamics "
                         f"({name} = {T:.3g} s) need dt <= {RK4_STABILITY * T:.3g} s (or use solver='cvode')")


# Recorded signals beyond this are refused before anything is allocated (say the limit, not OOM).
MAX_RECORD_BYTES = 2 ** 30


def _check_steps(t_end, settle, dt) -> None:
    """At most MAX_STEPS integration steps (the run and its settling test)."""
    steps = (t_end + settle) / dt
    if steps > MAX_STEPS:
        raise ValueError(f"t_end = {t_end:g} s (+ settle {settle:g} s) at dt = {dt:g} s is {steps:.3g} steps; "
                         f"the limit is {MAX_STEPS:.0e} steps per run: a larger dt or a shorter t_end")


def _check_t_end(t_end, Ts, record_every, n_signals: int = len(_plant.SIGNALS)) -> None:
    if not (_is_real(t_end) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end = {t_end!r} s must be a positive, finite number of seconds")
    if not (isinstance(record_every, numbers.Integral) and not isinstance(record_every, bool) and record_every >= 1):
        raise ValueError(f"record_every = {record_every!r} must be an integer >= 1")
    need = n_signals * 8 * (t_end / Ts / record_every + 1)
    if need > MAX_RECORD_BYTES:
        longest = MAX_RECORD_BYTES / (n_signals * 8) * Ts * record_every
        raise ValueError(f"t_end = {t_end:g} s would record {need / 2 ** 30:.3g} GiB of signals; the limit is "
                         f"{MAX_RECORD_BYTES / 2 ** 30:g} GiB, i.e. t_end <= {longest:.0f} s at Ts = {Ts:g} s "
                         f"(record_every = {record_every})")


def fastest_time_constant(p: Params, m_C: float | None = None) -> tuple[str, float]:
    """The shortest time constant of the model [s] and what it belongs to (for the step-size check).
    With ``m_C`` the mechanical modes of the rig linearised at that mass count too (a very stiff
    spring or strong damper makes the strut faster than the tyre)."""
    candidates = [("tyre (sqrt(m_W / c_W))", math.sqrt(p.masses.m_W / p.tyre.c_W))]
    if m_C is not None:
        from qcar.plant.linear import jacobian

        fastest = float(np.max(np.abs(np.linalg.eigvals(jacobian(p, float(m_C)).A))))
        if fastest > 0:
            candidates.append((f"the rig's fastest linear mode at {m_C:g} kg (1/|eigenvalue|)", 1.0 / fastest))
    if p.actuator.T > 0:
        candidates.append(("actuator.T", p.actuator.T))
    for name in ("acceleration", "arm_angle", "velocity"):
        T = getattr(p.sensors, name).T
        if T > 0:
            candidates.append((f"sensors.{name}.T", T))
    f = p.friction
    if f.model in ("stribeck", "coulomb_viscous"):
        candidates.append(("friction.tau_stick", f.tau_stick))
    if f.model == "stribeck" and f.T_strib > 0:
        candidates.append(("friction.T_strib", f.T_strib))
    if f.model == "lugre":
        # Bristle dynamics: z' = v - sigma0 |v| z / g(v) relaxes at sigma0 |v| / F_c; take 1 m/s.
        candidates.append(("friction.sigma0 (LuGre bristles at 1 m/s)", max(f.F_coul, 1e-9) / f.sigma0))
    return min(candidates, key=lambda c: c[1])


def _check_mass(p: Params, m_C):
    if not (_is_real(m_C) and math.isfinite(m_C) and m_C > 0):
        raise ParamsError(f"m_C = {m_C!r} kg must be a positive, finite chassis mass")


def _core_road(road: Road | None, t_end: float | None):
    if road is None:  # flat for ever: two samples 1e12 s apart
        return _plant.Road(t0=0.0, dt=1e12, z=np.zeros(2))
    if not isinstance(road, Road):
        raise TypeError(f"road must be a qcar.roads.Road, got {type(road).__name__}")
    if road.t0 > 0:
        raise ValueError(f"road {road.name!r} starts at t0 = {road.t0} s; the simulation starts at 0 s")
    if t_end is not None:
        road.covering(t_end)
    return _plant.Road(t0=road.t0, dt=road.dt, z=np.asarray(road.z, dtype=float))


class Plant:
    """The rig at one payload, advanced one controller sample at a time.

    ``sensors()`` are the measured [z_C_ddot, phi, z_C_dot] for tick k; ``tick(F_cmd)`` sets the
    drive's force set-point from t_k (the actuator's delay, lag and limits act on it) and
    integrates to t_{k+1}.
    """

    def __init__(self, p: Params, m_C: float, road: Road | None = None, Ts: float = 1e-3, dt: float = 1e-4,
                 solver: str = "fixed", seed: int = 0, rtol: float = 1e-8, atol: float = 1e-8):
        _check_options(p, Ts, dt, solver, rtol, atol, seed)
        _check_mass(p, m_C)
        _check_step(p, m_C, dt, solver)
        self.params, self.m_C, self.Ts, self.dt, self.solver = p, float(m_C), float(Ts), float(dt), solver
        self.road = road
        self._loop = _plant.PlantLoop(params=p.to_core(), m_C=float(m_C), road=_core_road(road, None), Ts=float(Ts),
                                      dt=float(dt), solver=solver, rtol=rtol, atol=atol, seed=int(seed))
        self.y_trim = np.asarray(self._loop.trim_outputs())

    @property
    def t(self) -> float:
        return self._loop.t

    @property
    def k(self) -> int:
        return self._loop.k

    def sensors(self) -> np.ndarray:
        return np.asarray(self._loop.sensors())

    def tick(self, F_cmd: float) -> None:
        if not (_is_real(F_cmd) and math.isfinite(F_cmd)):
            raise ValueError(f"F_cmd = {F_cmd!r} N must be a finite number")
        self._loop.tick(float(F_cmd))

    @property
    def trim(self):
        return self._loop.trim

    @property
    def state(self) -> dict:
        x = self._loop.state
        f = self._loop.forces()
        s = {name: float(x[i]) for i, name in enumerate(STATE_NAMES[:4])}
        s.update(F_act=f.F_act, z_R=self._loop.z_R, F_tyre=f.F_R, l_S=f.l_S, F_fric=f.F_fric, z_C_ddot=f.z_C_ddot)
        return s

    @property
    def ended(self):
        return "diverged" if self._loop.ended else None

    @property
    def reason(self) -> str:
        return self._loop.reason


@dataclass
class SimResult:
    """Signals by name (``res["z_C"]``), time ``res.t``, how the run ended and summary metrics."""

    signals: dict
    summary: dict
    m_C: float
    controller: str
    road: str
    trim: object = None

    @property
    def t(self) -> np.ndarray:
        return self.signals["t"]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; available: {', '.join(self.signals)}") from None

    @property
    def names(self):
        return list(self.signals)

    @property
    def ended(self) -> str:
        return self.summary["ended"]

    @property
    def reason(self) -> str:
        return self.summary["reason"]

    @property
    def stable(self) -> bool:
        """True when the run completed inside the rig's valid range and, on the quiet road after it
        (road held still for ``settle`` seconds, controller on), the chassis speed's envelope came
        to rest or decays at ``QUIET_RATE`` or faster (``verdict`` "settled" or "decaying"). A
        sustained oscillation (a limit cycle, e.g. from stick-slip friction or at the actuator's
        limits) or a growing one is not stable. Without a quiet road (``settle=0``): completed."""
        return bool(self.summary["stable"])

    def metrics(self) -> dict:
        """A batch table's columns (qcar._plant.SimRecord.TABLE) for this run, its time and reason aside."""
        return {k: self.summary[k] for k in _plant.SimRecord.TABLE if k not in ("t_end", "reason")}

    def to_csv(self, path, option: str = "--signals") -> None:
        from qcar.io.outfiles import atomic_path

        names = list(self.signals)
        data = np.column_stack([self.signals[n] for n in names])
        with atomic_path(path, option) as tmp:
            np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")

    def to_parquet(self, path, option: str = "--signals") -> None:
        """All signals as one Parquet table (pyarrow; the ``data`` extra)."""
        from qcar.io.outfiles import write_parquet

        write_parquet(self.signals, path, option, metadata=dict(m_C=self.m_C, controller=self.controller,
                                                                 road=self.road, **self.summary))

    def to_pandas(self):
        """All signals as a pandas DataFrame indexed by time t [s] (needs the ``data`` extra)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("SimResult.to_pandas needs pandas: pip install 'qcar[data]'") from None
        frame = pd.DataFrame({n: np.asarray(v) for n, v in self.signals.items() if n != "t"},
                             index=pd.Index(np.asarray(self.t), name="t"))
        frame.attrs.update(m_C=self.m_C, controller=self.controller, road=self.road)
        return frame

    @property
    def verdict(self) -> str:
        """The run verdict: "settled", "decaying", "limit cycle", "growing", "diverged" or, without
        a quiet road, "not judged" (see :data:`VERDICTS` and :func:`run_verdict`)."""
        return self.summary["verdict"]

    def verdict_text(self) -> str:
        """The verdict with its figures, in words (:func:`run_verdict`)."""
        return run_verdict(self.summary)

    def _repr_html_(self) -> str:
        """A notebook's view: the verdict, the RMS figures and z_C(t), F_act(t) (inline SVG)."""
        from qcar.io import html

        s = self.summary
        rows = [("RMS chassis acceleration", html.num(s.get("rms_acc"), unit="m/s²")),
                ("RMS chassis displacement", html.num(1e3 * s["rms_z_C"], unit="mm") if "rms_z_C" in s else "—"),
                ("RMS suspension travel", html.num(1e3 * s["rms_travel"], unit="mm") if "rms_travel" in s else "—"),
                ("RMS dynamic tyre load", html.num(s.get("rms_tyre"), unit="N")),
                ("max |F_act|", html.num(s.get("max_abs_F_act"), unit="N"))]
        plots = []
        for name, scale, unit in (("z_C", 1e3, "mm"), ("F_act", 1.0, "N")):
            if name in self.signals and len(self.t):
                y = scale * (np.asarray(self[name]) - (self[name][0] if name == "z_C" else 0.0))
                plots.append(html.line_svg(self.t, [(name, y, "-")], "t [s]",
                                           f"{name}{' − z_C(0)' if name == 'z_C' else ''} [{unit}]"))
        return html.card(f"SimResult: {self.m_C:g} kg, {self.controller}, {self.road}",
                         html.badge(self.verdict_text(), self.stable), html.fields(rows), *plots)


def simulate(p: Params, m_C: float, road: Road | None = None, controller: Controller | str | None = None,
             t_end: float = 1.0, Ts: float = 1e-3, dt: float = 1e-4, solver: str = "fixed", seed: int = 0,
             rtol: float = 1e-8, atol: float = 1e-8, record_every: int = 1, initial: dict | None = None,
             settle: float = QUIET_ROAD) -> SimResult:
    """Runs the rig with a controller over a road, all inside C++; returns a SimResult.

    ``initial``: deviations from the trim at t = 0 by name (z_C [m], z_C_dot [m/s], phi [rad],
    phi_dot [rad/s]), e.g. a release test ``initial={"z_C": 0.01}``.
    ``settle`` [s]: after t_end the road is held still and the loop runs on for up to this long (the
    quiet road) to give the run verdict and ``res.stable``; the run stops early once the rig is at
    rest. 0: no verdict ("not judged"); else at least ``MIN_QUIET_ROAD``. The recorded signals end at
    t_end either way.
    """
    _check_options(p, Ts, dt, solver, rtol, atol, seed)
    _check_settle(settle)
    _check_mass(p, m_C)
    _check_t_end(t_end, Ts, record_every)
    _check_steps(t_end, settle, dt)
    _check_step(p, m_C, dt, solver)
    ctrl = parse_controller_spec(controller if controller is not None else Passive())
    core_params = p.to_core()
    trim = _plant.equilibrium(core_params, float(m_C))
    # the controller brings its own design point (controllers.py): never the actual mass's trim
    out = _plant.simulate(params=core_params, m_C=float(m_C), road=_core_road(road, t_end), controller=ctrl.core(Ts),
                          t_end=float(t_end), Ts=float(Ts), dt=float(dt), solver=solver, rtol=rtol, atol=atol,
                          seed=int(seed), record_every=int(record_every), initial=_initial_offset(initial),
                          settle=float(settle))
    return SimResult(out.signals, _summary(out), float(m_C), ctrl.spec, road.name if road else "flat", trim)


def _summary(record) -> dict:
    """The run's summary (qcar._plant.SimRecord.SUMMARY) by name."""
    return {name: getattr(record, name) for name in record.SUMMARY}


def _initial_offset(initial: dict | None) -> list[float]:
    names = STATE_NAMES[:4]
    initial = dict(initial or {})
    unknown = set(initial) - set(names)
    if unknown:
        raise ValueError(f"initial: unknown state(s) {sorted(unknown)}; allowed: {', '.join(names)}")
    values = [float(initial.get(n, 0.0)) for n in names]
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"initial: values must be finite, got {initial}")
    return values


@dataclass
class BatchResult:
    """One row per case: mass, controller, road and the summary metrics (columns as numpy arrays)."""

    columns: dict = field(default_factory=dict)
    results: list = field(default_factory=list)

    def __len__(self):
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name):
        return self.columns[name]

    def rows(self) -> list[dict]:
        """One dict per case with plain Python values (bool, float, str): ready for json.dumps."""
        names = list(self.columns)
        return [dict(zip(names, vals)) for vals in zip(*(self.columns[n].tolist() for n in names))]

    def to_csv(self, path, option: str = "--out") -> None:
        """The table as RFC 4180 CSV (fields with commas or quotes are quoted), written atomically."""
        import csv

        from qcar.io.outfiles import atomic_write

        with atomic_write(path, option) as fh:
            w = csv.DictWriter(fh, fieldnames=list(self.columns))
            w.writeheader()
            w.writerows(self.rows())

    def to_pandas(self):
        """The table as a pandas DataFrame (needs the ``data`` extra: pip install qcar[data])."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("BatchResult.to_pandas needs pandas: pip install 'qcar[data]'") from None
        return pd.DataFrame({n: np.asarray(v) for n, v in self.columns.items()})

    def to_parquet(self, path, option: str = "--out") -> None:
        from qcar.io.outfiles import write_parquet

        write_parquet(self.columns, path, option)


def simulate_batch(p: Params, masses, controllers, roads, t_end: float, Ts: float = 1e-3, dt: float = 1e-4,
                   solver: str = "fixed", seed: int = 0, threads: int | None = None, keep_signals: bool = False,
                   progress=None, rtol: float = 1e-8, atol: float = 1e-8, settle: float = QUIET_ROAD,
                   lanes: int = 4) -> BatchResult:
    """Runs every (mass, controller, road) combination in parallel C++ threads.

    ``lanes``: with the fixed stepper, each thread steps this many cases at once in SIMD lanes (4,
    AVX2 where the CPU has it, else a portable kernel), or one at a time (1, the reference). Every
    case's results are the same either way, bit for bit; CVODE always runs one case at a time.

    ``progress``: None or False (silent), True (a progress bar on stderr when it is a terminal) or
    a callable(done, total). Each row has the
    summary metrics, the run verdict (``verdict``, ``decay_rate``, ``cycle_*``), ``stable`` (as
    SimResult.stable) and how the run ended (``ended``, ``reason``).
    """
    _check_options(p, Ts, dt, solver, rtol, atol, seed)
    _check_settle(settle)
    masses = [float(m) for m in np.atleast_1d(masses)]
    if not (_is_real(t_end) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end = {t_end!r} s must be a positive, finite number of seconds")
    _check_steps(t_end, settle, dt)
    if threads is not None and not (isinstance(threads, numbers.Integral) and not isinstance(threads, bool)
                                    and 1 <= threads <= 1024):
        raise ValueError(f"threads = {threads!r} must be an integer in [1, 1024] (None: all cores)")
    if not (isinstance(lanes, numbers.Integral) and not isinstance(lanes, bool) and lanes in (1, 4)):
        raise ValueError(f"lanes = {lanes!r} must be 1 (one case at a time) or 4 (four cases in SIMD lanes)")
    for m in masses:
        _check_mass(p, m)
        _check_step(p, m, dt, solver)
    ctrls = [parse_controller_spec(c) for c in controllers]
    roads = list(roads)
    if not masses or not ctrls or not roads:
        raise ValueError("simulate_batch needs at least one mass, one controller and one road")
    core_params = p.to_core()
    core_roads = [_core_road(r, t_end) for r in roads]
    core_ctrls = []
    cases_m, cases_r, cases_c, labels = [], [], [], []
    # One C++ controller per (mass, controller): each case needs its own controller state. The
    # controller carries its design point (controllers.py), so nothing here depends on the mass.
    for m in masses:
        for c in ctrls:
            obj = c.core(Ts)
            idx = -1
            if obj is not None:
                core_ctrls.append(obj)
                idx = len(core_ctrls) - 1
            for ri, r in enumerate(roads):
                cases_m.append(m)
                cases_r.append(ri)
                cases_c.append(idx)
                labels.append((c.spec, r.name))
    progress = hook(progress, "simulate_batch")
    n_threads = threads or os.cpu_count() or 1
    out = _plant.simulate_batch(params=core_params, masses=cases_m, road_idx=cases_r, ctrl_idx=cases_c,
                                roads=core_roads, controllers=core_ctrls, t_end=float(t_end), Ts=float(Ts),
                                dt=float(dt), solver=solver, rtol=rtol, atol=atol, seed=int(seed),
                                threads=int(n_threads), record_every=1 if keep_signals else 0, settle=float(settle),
                                progress=progress, lanes=int(lanes))
    cols = {"m_C": np.array(cases_m), "controller": np.array([lb[0] for lb in labels]),
            "road": np.array([lb[1] for lb in labels])}
    for key in _plant.SimRecord.TABLE:
        cols[key] = np.array([getattr(o, key) for o in out])
    results = []
    if keep_signals:
        results = [SimResult(o.signals, _summary(o), m, lb[0], lb[1]) for o, m, lb in zip(out, cases_m, labels)]
    return BatchResult(cols, results)


def run_verdict(summary: dict) -> str:
    """A run's verdict in words, with its figures: "settled", "decaying at 0.31 /s", "limit cycle:
    36.9 mm/s RMS at 5.9 Hz, +-456 N", "growing at 0.08 /s", "diverged" (then ``reason`` says when
    and why) or "not judged" (no quiet road). ``summary``: a SimResult's summary or a batch row."""
    v = summary["verdict"]
    if v == "decaying":
        return f"decaying at {summary['decay_rate']:.3g} /s"
    if v == "growing":
        return f"growing at {-summary['decay_rate']:.3g} /s"
    if v == "limit cycle":
        return (f"limit cycle: {1e3 * summary['cycle_amplitude']:.3g} mm/s RMS at {summary['cycle_frequency']:.3g} Hz, "
                f"+-{summary['cycle_force']:.0f} N")
    return v


def _check_settle(settle) -> None:
    if not (_is_real(settle) and math.isfinite(settle) and (settle == 0 or settle >= MIN_QUIET_ROAD)):
        raise ValueError(f"settle = {settle!r} s: the quiet road after the run must be 0 (no verdict) or at least "
                         f"{MIN_QUIET_ROAD:g} s ({QUIET_ROAD:g} s resolves decay rates near the stability limit)")


# The run options' checks, for callers that validate a run before building it (qcar.campaign).
check_run_options = _check_options
check_settle = _check_settle
