"""``qcar hil``: the rig and a controller over a CAN bus (qcar.hil).

The options become a qcar.hil.HilRun, which is checked whole (rig, controller, road, bus, gate,
limits) before the log directory is touched, so bad input writes nothing. The exit code says how
the run ended (qcar.cli.main's table: 0 completed, 3 fault, 4 diverged, 130 interrupted, 1 error;
2 bad input).
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from qcar.cli import options

__all__ = ["add_arguments", "run", "main", "hil_run"]

MONITOR_HOLD = 10.0           # [s] the monitor serves the final state this long after the run
MAX_MONITOR_HOLD = 86400.0


def add_arguments(parser) -> None:
    """Options of ``qcar hil``."""
    from qcar.hil import BUS_FORMS, BUS_LOG_FORMATS, NODES  # (first: a missing HIL runtime says so here)
    from qcar.hil.monitor import DEFAULT_PORT

    a = parser.add_argument
    options.add_rig(parser)
    a("--controller", required=True, metavar="SPEC",
      help="'velocity:R' (R in N s/m, e.g. velocity:-3000), 'passive', or a discrete "
           "state-space controller file (.toml, see rig/controllers/example_ss.toml), or a controller FMU "
           "(.fmu: uncertified, runs only with --no-gate)")
    a("--mass", type=options.mass_value, default=45.0, metavar="KG", help="chassis mass m_C [kg] (45)")
    a("--road", default="iso8608:C", metavar="SPEC",
      help="road: flat, iso8608:C, iso8608:C:20, bump:0.05:0.5, csv:FILE (iso8608:C, as "
           "qcar simulate)")
    options.add_road_seed(parser, aliases=("--road-seed",))
    a("--duration", type=float, default=10.0, metavar="S", help="plant time to run [s] (10)")
    a("--Ts", type=float, default=1e-3, metavar="S", help="sample time = SYNC period [s] (1e-3)")
    a("--dt", type=float, default=1e-4, metavar="S", help="plant integration step [s] (1e-4)")
    options.add_noise_seed(parser)
    a("--realtime", action="store_true",
      help="pace SYNC on the wall clock (default: lockstep, as fast as possible)")
    a("--bus", default="local", metavar="SPEC",
      help=f"bus: {', '.join(BUS_FORMS)} (local: the fast in-process python-can bus)")
    a("--node", choices=NODES, default="all",
      help="run both nodes here (all), or one side for separate processes on a shared bus")
    a("--log-dir", required=True, metavar="DIR", help="directory for bus.log, signals, summary")
    a("--bus-log", default="log", metavar="FORMATS",
      help=f"bus log formats, comma-separated from {', '.join(BUS_LOG_FORMATS)} (log)")
    a("--mf4", action="store_true",
      help="also bus.mf4 when the run ends: bus.log decoded with the DBC as ASAM MDF4 (the signals with "
           "units and the raw frames as a CAN bus logging group), as `qcar log decode --format mf4`; "
           "by the node that logs the bus (all, controller)")
    options.add_safety_limits(parser)
    a("--rt-priority", type=int, default=10, metavar="N",
      help="with --realtime: run the loop under SCHED_FIFO priority N, 0 = leave it (10)")
    a("--spin-us", type=float, default=200.0, metavar="US",
      help="with --realtime: busy-wait the last US µs before each deadline, after a sleep (200)")
    a("--no-mlock", action="store_true",
      help="with --realtime: do not lock the process's memory (mlockall) for the run")
    a("--dbc", default=None, metavar="DBC", help="CAN database (rig/qcar.dbc)")
    a("--certificate", default=None, metavar="JSON",
      help="signed μ certificate (qcar certify --key) that must cover this run exactly")
    a("--trust", action="append", default=[], metavar="KEY.pub",
      help="public key whose certificates the rig accepts (repeatable; also the trusted_keys "
           "of RIG.gate.toml next to --rig)")
    a("--no-gate", action="store_true",
      help="run WITHOUT the certificate check (experiments only; recorded in the summary)")
    a("--quiet", action="store_true", help="no live status line")
    a("--monitor", nargs="?", const=DEFAULT_PORT, default=None, type=_port, metavar="PORT",
      help=f"serve a read-only live page of the run on http://127.0.0.1:PORT/ ({DEFAULT_PORT} "
           "without PORT; 0 picks a free port): signals, drive state, faults, gate verdict; from "
           "the process of the controller node (all, controller)")
    a("--monitor-hold", type=float, default=None, metavar="S",
      help=f"with --monitor: keep serving the run's final state S seconds after it ended "
           f"({MONITOR_HOLD:g}; Ctrl-C ends it sooner)")


def _port(text: str) -> int:
    from qcar.hil.monitor import check_port

    try:
        return check_port(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a port number 0..65535 (0: pick a free "
                                         "one)") from None


def _monitor_hold(args) -> float:
    hold = args.monitor_hold
    if hold is None:
        return MONITOR_HOLD
    if args.monitor is None:
        raise ValueError("--monitor-hold needs --monitor")
    if not (math.isfinite(hold) and 0 <= hold <= MAX_MONITOR_HOLD):
        raise ValueError(f"--monitor-hold {hold!r}: seconds in [0, {MAX_MONITOR_HOLD:g}]")
    return hold


def hil_run(args):
    """The qcar.hil.HilRun of the parsed options."""
    from qcar.hil import HilRun

    return HilRun(controller=args.controller, log_dir=args.log_dir, rig_path=args.rig, mass=args.mass,
                  road=args.road, road_seed=args.road_seed, duration=args.duration, Ts=args.Ts, dt=args.dt,
                  noise_seed=args.noise_seed, realtime=args.realtime, bus=args.bus, node=args.node,
                  bus_log=args.bus_log, limits=options.safety_limits(args), rt_priority=args.rt_priority,
                  spin_us=args.spin_us, lock_memory=not args.no_mlock,
                  dbc=args.dbc, certificate=args.certificate, trust=tuple(args.trust), no_gate=args.no_gate,
                  mf4=args.mf4)


def _status_printer(stream):
    def show(text: str) -> None:
        stream.write("\r" + text)
        stream.flush()
    return show


def run(args) -> int:
    """Run ``qcar hil``; returns the exit code of how the run ended."""
    from qcar.hil import build_session

    err = sys.stderr
    status = None if args.quiet or not err.isatty() else _status_printer(err)
    hold = _monitor_hold(args)
    monitor = server = None
    if args.monitor is not None:
        from qcar.hil.monitor import Monitor

        monitor = Monitor()
    session = build_session(hil_run(args), status, monitor)
    if monitor is not None:
        from qcar.hil.monitor import MonitorServer

        server = MonitorServer(monitor, args.monitor)     # a port in use: exit 2, nothing written
        print(f"qcar hil: monitor on {server.url} (read-only)", file=err, flush=True)
    try:
        return _run_session(session, status, err)
    finally:
        if server is not None:
            _hold(server, hold, err)


def _run_session(session, status, err) -> int:
    from qcar.hil import EXIT_CODES, NO_GATE_WARNING, summary_lines

    if session.gate.no_gate:
        print(NO_GATE_WARNING, file=err)
    for line in session.gate.as_dict()["policy_warnings"]:    # a weakened gate, said at every run
        print(line, file=err)
    if session.gate.fmu:
        print(f"WARNING: {session.gate.fmu} is an FMU controller: uncertified (qcar cannot prove it stable)", file=err)
    summary = session.run()
    if status is not None:
        err.write("\n")
    for line in summary_lines(summary, session.log_dir):
        print(line, file=err)
    return EXIT_CODES.get(summary["ended"], 1)


def _hold(server, hold: float, err) -> None:
    """Serve the final state ``hold`` s more (a lockstep run may end before a page opens)."""
    try:
        # not after Ctrl-C: whoever stopped the run wants the prompt back
        if hold > 0 and server.monitor.ended not in (None, "interrupted"):
            print(f"qcar hil: monitor: the run's final state stays on {server.url} for {hold:g} s "
                  "(--monitor-hold; Ctrl-C ends it now)", file=err, flush=True)
            time.sleep(hold)
    except KeyboardInterrupt:
        pass                          # the run is over and its summary written: just stop serving
    finally:
        server.close()


def main(argv=None) -> int:
    """``qcar hil ARGS`` (for callers that hold the hil options only)."""
    from qcar.cli.main import main as qcar_main

    return qcar_main(["hil", *(sys.argv[1:] if argv is None else argv)])
