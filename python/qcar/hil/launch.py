"""One HIL run described as data (:class:`HilRun`), checked whole before anything is written, and
the lines that report how it ended. ``qcar hil`` and ``qcar demo`` start runs through here.

Everything given is checked (rig, controller, road, bus, gate, limits) before the log directory
is touched, so bad input writes nothing: :func:`build_session` raises a ValueError naming the
option at fault (a GateError when the gate refuses).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from qcar.plant.run import RunConditions, SafetyLimits

from .bus import BusSpecError
from .gate import decide
from .logs import BUS_LOG_FORMATS, check_log_dir
from .session import Session, check_steps_per_tick, whole_ticks

__all__ = ["HilRun", "build_session", "summary_lines", "ROAD_MARGIN"]

ROAD_MARGIN = 1.0     # [s] of road beyond the duration: the stop sequence runs a little longer


@dataclass(frozen=True)
class HilRun:
    """A HIL run: the rig (``params``, from ``rig_path`` or the built-in test rig), the controller
    and road specs, the plant and loop, the bus and logs, the safety limits and the gate."""

    controller: str
    log_dir: Path
    params: object = None            # qcar.Params; None: loaded from rig_path (or the test rig)
    rig_path: str | None = None
    mass: float = 45.0
    road: str = "iso8608:C"
    road_seed: int = 1
    duration: float = 10.0
    Ts: float = 1e-3
    dt: float = 1e-4
    noise_seed: int = 0
    realtime: bool = False
    bus: str = "local"
    node: str = "all"
    bus_log: str = "log"
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    rt_priority: int = 10
    spin_us: float = 200.0
    lock_memory: bool = True
    dbc: str | None = None
    certificate: str | None = None
    trust: tuple = ()
    no_gate: bool = False
    mf4: bool = False


def _positive(name: str, value: float, unit: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
    return value


def _bus_log_formats(text: str) -> tuple[str, ...]:
    formats = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = [f for f in formats if f not in BUS_LOG_FORMATS]
    if bad or not formats:
        raise ValueError(f"--bus-log {text!r}: allowed formats {', '.join(BUS_LOG_FORMATS)} "
                         "(comma-separated)")
    return formats if "log" in formats else ("log",) + formats


def _params(run: HilRun):
    import qcar

    if run.params is not None:
        return run.params
    try:
        return qcar.Params.from_toml(run.rig_path) if run.rig_path else qcar.Params.testrig()
    except FileNotFoundError:
        raise ValueError(f"--rig {run.rig_path!r}: no such file") from None
    except ValueError as exc:
        raise ValueError(f"--rig {run.rig_path!r}: {exc}") from None


def build_session(run: HilRun, status=None, monitor=None) -> Session:
    """The Session of ``run``, every part checked first (ValueError / GateError name the option);
    ``monitor``: a qcar.hil.monitor.Monitor the session feeds."""
    import qcar

    _positive("--mass", run.mass, "kg")
    _positive("--duration", run.duration, "s")
    _positive("--Ts", run.Ts, "s")
    whole_ticks(run.duration, run.Ts)       # before the road is generated for that long
    _positive("--dt", run.dt, "s")
    check_steps_per_tick(run.Ts, run.dt)    # a bounded tick: signals are handled within it
    log_dir = Path(run.log_dir)
    check_log_dir(log_dir)
    params = _params(run)
    try:
        controller = qcar.controllers.parse_controller_spec(run.controller)
    except ValueError as exc:
        raise ValueError(f"--controller: {exc}") from None
    try:
        road = qcar.roads.parse_road_spec(run.road, duration=run.duration + ROAD_MARGIN, seed=run.road_seed)
    except ValueError as exc:
        raise ValueError(f"--road: {exc}") from None
    limits = run.limits
    conditions = RunConditions(params, controller, run.mass, run.Ts, limits.watchdog_cycles,
                               limits.sensor_loss_cycles, limits.ramp_rate)
    gate = decide(run.certificate, run.no_gate, conditions, run.rig_path, run.trust)
    describe = {"controller": run.controller, "road": run.road, "road_seed": run.road_seed,
                "rig": run.rig_path or "built-in test rig (qcar.Params.testrig())"}
    try:
        return Session(params=params, mass=run.mass, road=road, controller=controller,
                       duration=run.duration, log_dir=log_dir, Ts=run.Ts, dt=run.dt,
                       seed=run.noise_seed, realtime=run.realtime, bus=run.bus, node=run.node,
                       bus_log=_bus_log_formats(run.bus_log),
                       watchdog_cycles=limits.watchdog_cycles,
                       sensor_loss_cycles=limits.sensor_loss_cycles, ramp_rate=limits.ramp_rate,
                       dbc=run.dbc, gate=gate, describe=describe, status=status,
                       rig_path=run.rig_path, rt_priority=run.rt_priority, mf4=run.mf4,
                       spin_us=run.spin_us, lock_memory=run.lock_memory, monitor=monitor)
    except (BusSpecError, FileNotFoundError) as exc:
        raise ValueError(str(exc)) from None


def _timing_text(timing: dict) -> str:
    """Misses, lateness percentiles and the histogram of a real-time run ("" otherwise)."""
    if timing.get("mode") != "realtime" or not timing.get("executed"):
        return ""
    late = timing["lateness_ms"]
    bins = " ".join(f"{name} {count}" for name, count in timing["lateness_histogram"].items())
    return (f", misses {timing['misses']} of {timing['executed'] + timing['skipped']} "
            f"({100 * timing['miss_fraction']:.3f} %: late {timing['late']}, skipped "
            f"{timing['skipped']}), lateness ms p50 {late['p50']:.3f} p99 {late['p99']:.3f} "
            f"max {late['max']:.3f}, histogram {bins}")


def summary_lines(summary: dict, log_dir) -> list[str]:
    """How a run ended, for stderr: the first line, then the reason, a drive not confirmed off,
    and one line per fault."""
    line = (f"qcar hil: {summary['ended']} after {summary['sim_time_s']:.3f} s plant time, "
            f"{len(summary['faults'])} fault(s)")
    lines = [line + _timing_text(summary.get("timing") or {}) + f"; logs in {log_dir}"]
    for refused in ((summary.get("realtime_setup") or {}).get("refused") or ()):
        lines.append(f"  real time: {refused}")
    if summary.get("error"):
        lines.append(f"  reason: {summary['error']}")
    extra = (summary.get("plant_time_s") or 0.0) - summary["sim_time_s"]
    if extra > 0:
        lines.append(f"  the plant ran {extra:.3f} s more in the stop sequence (its ramp to zero)")
    if summary.get("summary_write_error"):
        lines.append(f"  ERROR: the summary in {log_dir} could not be written in full: "
                     f"{summary['summary_write_error']}")
    for state in (summary.get("log_errors") or {}).values():
        lines.append(f"  {state['error']} ("
                     + ("every line written at the end, from the disk reserve)" if state["complete"]
                        else "cut after its last complete line)"))
    shutdown = summary.get("shutdown") or {}
    if shutdown.get("drive_off") is False or shutdown.get("controller_confirmed_off") is False:
        lines.append(f"  WARNING: the drive was not confirmed off: {shutdown}")
    for fault in summary["faults"]:
        lines.append(f"  fault: {fault['kind']} ({fault['code']}) at tick {fault['tick']} "
                     f"[{fault['node']}]: {fault['message']}")
    return lines


