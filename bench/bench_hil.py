"""HIL runtime benchmark: lockstep ticks/s, real-time 1 kHz in-process and across processes.

    .venv/bin/python bench/bench_hil.py [--lockstep-duration 10] [--lockstep-repeats 5]
                                        [--rt-duration 60]      # 0: lockstep only

Figures printed (and recorded in docs/bench-hil.md):
* lockstep ticks per second of a full in-process session (both nodes, all logs) on the default
  ``local`` bus (qcar's in-process python-can bus) and on python-can's ``virtual`` bus, against
  two baselines measured in the same run: the same loop without the bus (qcar.Plant + the C++
  controller runtime called from Python) and qcar.simulate (the whole loop in C++). The machine
  is shared: each figure is the median of ``--lockstep-repeats`` rounds, and a round measures
  everything back to back, so the ratios to the bare loop are the figures to compare;
* real-time 1 kHz in-process and across processes (plant node and controller node in two
  processes, python-can-remote server on 127.0.0.1 in this one): misses (ticks > 0.5 ms late plus
  skipped slots), p50/p99/max lateness, and across processes the SYNC -> reply time.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import qcar
from qcar.hil.bus import RemoteServer
from qcar.hil.rtsetup import RealtimeSetup
from qcar.hil.session import Session
from qcar.plant.run import MAX_LIMIT_CYCLES

ROAD = "iso8608:C"
CONTROLLER = "velocity:-3000"
RT_PRIORITY = 10                # SCHED_FIFO priority of the real-time runs (qcar hil's default)


def bare_loop(p, road, n):
    """The offline loop order in Python without the bus: the floor of any Python node loop."""
    plant = qcar.Plant(p, m_C=45.0, road=road, Ts=1e-3, dt=1e-4, solver="fixed", seed=0)
    rt = qcar.controllers.parse_controller_spec(CONTROLLER).runtime(1e-3, plant.y_trim)
    u = 0.0
    t = time.perf_counter()
    for _ in range(n):
        y = plant.sensors()
        plant.tick(u)
        u = rt.update(y)
    return n / (time.perf_counter() - t)


def lockstep_session(p, road, duration, log_dir, bus):
    """Ticks/s of a full lockstep session (setup, enable sequence, logs and summary included)."""
    session = Session(params=p, mass=45.0, road=road, duration=duration, log_dir=log_dir,
                      bus=bus, controller=qcar.controllers.parse_controller_spec(CONTROLLER))
    t = time.perf_counter()
    summary = session.run()
    rate = summary["ticks"] / (time.perf_counter() - t)
    assert summary["ended"] == "completed"
    return rate


def lockstep(p, road, duration, log_dir, repeats):
    """Medians over ``repeats`` rounds of: qcar.simulate, the bare loop, HIL local, HIL virtual."""
    n = int(round(duration / 1e-3))
    rounds = []
    for r in range(repeats):
        t = time.perf_counter()
        res = qcar.simulate(p, m_C=45.0, road=road, controller=CONTROLLER, t_end=duration,
                            Ts=1e-3, dt=1e-4, solver="fixed", seed=0)
        simulate_rate = n / (time.perf_counter() - t)
        assert res.stable
        bare = bare_loop(p, road, n)
        local = lockstep_session(p, road, duration, log_dir / f"local{r}", "local")
        virtual = lockstep_session(p, road, duration, log_dir / f"virtual{r}", "virtual")
        rounds.append({"hil_local_ticks_per_s": local, "hil_virtual_ticks_per_s": virtual,
                       "bare_loop_ticks_per_s": bare, "simulate_ticks_per_s": simulate_rate,
                       "local_over_bare": local / bare, "virtual_over_bare": virtual / bare,
                       "local_over_simulate": local / simulate_rate})
    return {key: float(np.median([r[key] for r in rounds])) for key in rounds[0]}


def timing_figures(summary, controller_csv):
    timing = summary["timing"]
    out = {"ended": summary["ended"], "slots": timing["executed"] + timing["skipped"],
           "executed": timing["executed"], "skipped": timing["skipped"], "late": timing["late"],
           "misses": timing["misses"], "miss_percent": 100 * timing["miss_fraction"],
           **{f"lateness_{k}_ms": v for k, v in timing["lateness_ms"].items()},
           "sensor_frames_lost": summary["fault_counts"]["sensor_frames_lost"]}
    with open(controller_csv) as f:
        names = f.readline().strip().split(",")
    data = np.genfromtxt(controller_csv, delimiter=",", skip_header=1, ndmin=2)
    reply = data[:, names.index("reply_ms")] if data.size else np.array([])
    reply = reply[np.isfinite(reply)]
    if reply.size:
        out.update({f"reply_{q}_ms": float(np.percentile(reply, q)) for q in (50, 99)})
        out["reply_max_ms"] = float(reply.max())
    out["faults"] = "; ".join(f"{f['kind']} at tick {f['tick']}" for f in summary["faults"])
    return out


def realtime_in_process(p, road, duration, log_dir, priority):
    session = Session(params=p, mass=45.0, road=road, duration=duration, log_dir=log_dir,
                      realtime=True, sensor_loss_cycles=MAX_LIMIT_CYCLES, watchdog_cycles=MAX_LIMIT_CYCLES,
                      rt_priority=priority,
                      controller=qcar.controllers.parse_controller_spec(CONTROLLER))
    summary = session.run()
    return timing_figures(summary, log_dir / "signals_controller.csv")


def realtime_across_processes(duration, log_dir, priority):
    cli = ["--controller", CONTROLLER, "--road", ROAD, "--duration", str(duration), "--no-gate",
           "--quiet", "--realtime", "--sensor-loss-cycles", str(MAX_LIMIT_CYCLES),
           "--watchdog-cycles", str(MAX_LIMIT_CYCLES), "--rt-priority", str(priority)]
    # The server's threads inherit SCHED_FIFO from the thread that starts them, like the two
    # node processes get it from --realtime: every hop of a cycle is then real-time scheduled.
    with RealtimeSetup(priority, collect=False):
        server = RemoteServer().start()
    try:
        procs = [subprocess.Popen([sys.executable, "-m", "qcar.hil", *cli, "--node", role,
                                   "--bus", server.spec, "--log-dir", str(log_dir / role)],
                                  stderr=subprocess.DEVNULL)
                 for role in ("plant", "controller")]
        for proc in procs:
            proc.wait(timeout=duration * 3 + 120)
    finally:
        server.stop()
    summary = json.loads((log_dir / "controller" / "summary.json").read_text())
    return timing_figures(summary, log_dir / "controller" / "signals_controller.csv")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lockstep-duration", type=float, default=10.0, help="plant seconds (10)")
    ap.add_argument("--lockstep-repeats", type=int, default=5,
                    help="lockstep rounds, medians reported (5)")
    ap.add_argument("--rt-duration", type=float, default=60.0,
                    help="real-time seconds (60; 0 skips the real-time runs)")
    ap.add_argument("--rt-priority", type=int, default=RT_PRIORITY,
                    help=f"SCHED_FIFO priority of the real-time runs, 0 = none ({RT_PRIORITY})")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    p = qcar.Params.testrig()
    road = qcar.roads.parse_road_spec(ROAD, duration=max(args.lockstep_duration,
                                                         args.rt_duration) + 1.0, seed=1)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        results["lockstep"] = lockstep(p, road, args.lockstep_duration, tmp / "lockstep",
                                       args.lockstep_repeats)
        print(f"lockstep (in-process, both nodes, bus.log + signals), medians of "
              f"{args.lockstep_repeats} rounds:")
        for k, v in results["lockstep"].items():
            print(f"  {k:28s} {v:12.0f}" if k.endswith("per_s") else f"  {k:28s} {v:12.4f}")
        realtime_runs = (("realtime 1 kHz in-process",
                          lambda: realtime_in_process(p, road, args.rt_duration, tmp / "rt",
                                                      args.rt_priority)),
                         ("realtime 1 kHz across processes (python-can-remote)",
                          lambda: realtime_across_processes(args.rt_duration, tmp / "remote",
                                                            args.rt_priority)))
        for name, fn in realtime_runs if args.rt_duration > 0 else ():
            results[name] = fn()
            print(f"{name}, {args.rt_duration:g} s, SCHED_FIFO {args.rt_priority or 'off'}:")
            for k, v in results[name].items():
                print(f"  {k:28s} {v if isinstance(v, str) else round(v, 4)}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
