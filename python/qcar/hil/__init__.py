"""qcar.hil: the rig on a CAN bus (hardware-in-the-loop style runtime).

Modules, one concern each (arrows point downwards):

    launch         HilRun: one run described as data, checked whole before anything is written
                   (qcar hil and qcar demo start runs through it), the lines reporting its end
    session        one run: buses, nodes, clock, logs, summary
    plant_node     drive (CiA 402) + sensors around the C++ plant
    controller_node  NMT master, SYNC producer, the controller's C++ runtime
    supervisor     command validation, watchdog, sensor-loss monitor, reject budget, faults
    drive          CiA 402 state machine and force set-point
    clock          lockstep and real-time pacing
    logs           bus.log (candump), .asc/.blf, signals CSV, summary.json
    bus            --bus specs, python-can buses, a python-can-remote server
    localbus       LocalBus: the fast in-process python-can bus (--bus local, the default)
    protocol       rig/qcar.dbc: frame codecs derived from cantools, E2E CRC
    gate           the μ-certificate gate (signed certificates, qcar.certificate)
    monitor        the read-only live page of a run (qcar hil --monitor): its feed and server

See docs/hil.md.
"""
from .bus import BUS_FORMS, BusSpecError, RemoteServer, parse_bus_spec
from .gate import NO_GATE_WARNING, GateError
from .launch import HilRun, build_session, summary_lines
from .localbus import LocalBus
from .logs import BUS_LOG_FORMATS, LogDirError
from .protocol import FrameError, Protocol
from .session import EXIT_CODES, NODES, Session

__all__ = ["Session", "Protocol", "FrameError", "parse_bus_spec", "BusSpecError", "RemoteServer",
           "LocalBus", "HilRun", "build_session", "summary_lines", "BUS_FORMS", "BUS_LOG_FORMATS", "NODES",
           "EXIT_CODES", "NO_GATE_WARNING", "GateError", "LogDirError"]
