"""Real-time HIL at 1 kHz with a busy process on another core: this tree's loop against an older
revision's, in-process and across processes, in one run.

    .venv/bin/python bench/bench_realtime.py --baseline REV [--duration 60] [--rt-priority 10]
                                             [--busy-cpu 1] [--stall-seconds 10] [--json FILE]

A spinning process pinned to ``--busy-cpu`` (os.sched_setaffinity) runs for the whole benchmark.
Four real-time runs of ``--duration`` s follow one another: in-process (both nodes in this
process) with this tree's ``qcar.hil`` and with the ``qcar/hil`` package of git revision REV
(loaded from ``git show`` into a temporary package; the C++ core is this tree's), then across
processes (plant node and controller node in two processes, python-can-remote server on
127.0.0.1 in this one, its threads at SCHED_FIFO too) with each. Every run has the same road,
controller and ``--rt-priority``; the sensor-loss and watchdog limits are lifted so that a
miss cannot end a run early. Reported per run: misses (ticks more than 0.5 ms late + skipped
slots) in % of the slots, lateness p50/p99/max, and where the loop has it the lateness histogram
and the real-time set-up (SCHED_FIFO, mlockall); across processes the plant process's SYNC
timing where it has one. The load average and the hypervisor's steal time (/proc/stat) of each
run are printed with the figures: on a virtual machine a vCPU the host takes away stalls even a
SCHED_FIFO loop, and the machine may be shared, so the figures of one run are the ones to
compare. Last, ``--stall-seconds`` of a SCHED_FIFO busy loop measure the machine's own floor:
the share of 1 ms periods in which the loop was held off for more than 0.5 ms although nothing
in the machine had a higher priority (no loop can miss fewer ticks than that).
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import qcar
from bench_lockstep import baseline_package  # the same baseline package as the lockstep bench
from qcar.hil.bus import RemoteServer
from qcar.hil.rtsetup import RealtimeSetup
from qcar.hil.session import Session
from qcar.plant.run import MAX_LIMIT_CYCLES

ROAD = "iso8608:C"
CONTROLLER = "velocity:-3000"
NO_LIMIT = MAX_LIMIT_CYCLES     # sensor-loss and watchdog cycles: a miss must not end the run
MISS_GAP = 500_000             # [ns] a stall longer than this makes a 1 kHz tick miss
BUSY = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True:\n    pass\n"


def session_class(package: str | None, path: Path | None):
    if package is None:
        return Session
    sys.path.insert(0, str(path))
    return importlib.import_module(f"{package}.session").Session


def make_session(cls, duration, log_dir, priority, **kw):
    p = qcar.Params.testrig()
    road = qcar.roads.parse_road_spec(ROAD, duration=duration + 1.0, seed=1)
    return cls(params=p, mass=45.0, road=road, duration=duration, log_dir=log_dir, realtime=True,
               sensor_loss_cycles=NO_LIMIT, watchdog_cycles=NO_LIMIT, rt_priority=priority,
               controller=qcar.controllers.parse_controller_spec(CONTROLLER), **kw)


def figures(summary: dict) -> dict:
    """The benchmark's figures of one summary (the controller's, or the plant process's)."""
    t = summary.get("timing") or {}
    if t.get("mode") != "realtime":
        return {"ended": summary.get("ended"), "timing": None}
    out = {"ended": summary["ended"], "slots": t["executed"] + t["skipped"],
           "misses": t["misses"], "late": t["late"], "skipped": t["skipped"],
           "miss_percent": 100 * t["miss_fraction"],
           **{f"lateness_{q}_ms": v for q, v in t["lateness_ms"].items()}}
    for key in ("overruns", "lateness_histogram", "work_ms"):
        if key in t:
            out[key] = t[key]
    setup = summary.get("realtime_setup")
    out["setup"] = ({"sched_fifo": setup["sched_fifo"]["applied"] or setup["sched_fifo"]["error"],
                     "mlockall": setup["mlockall"]["applied"] or setup["mlockall"]["error"]}
                    if setup else summary.get("scheduling"))
    out["faults"] = "; ".join(f"{f['kind']} at tick {f['tick']}" for f in summary["faults"])
    if "fault_counts" in summary and "sensor_frames_lost" in summary["fault_counts"]:
        out["sensor_frames_lost"] = summary["fault_counts"]["sensor_frames_lost"]
    return out


def in_process(cls, duration, log_dir, priority):
    return figures(make_session(cls, duration, log_dir, priority).run())


def across_processes(package, path, duration, log_dir, priority):
    """Plant and controller processes on a python-can-remote server served from this process.

    Every hop of a cycle is set up as the nodes are: the server's threads take SCHED_FIFO from
    the thread that starts them, and this process's memory is locked and its garbage collector
    off while they relay (a full collection of this process's heap would stall every frame).
    """
    with RealtimeSetup(priority, lock_memory=True, collect=True):
        server = RemoteServer().start()
        try:
            cmd = [sys.executable, __file__, "--node-process", "--duration", str(duration),
                   "--rt-priority", str(priority), "--bus", server.spec]
            if package is not None:
                cmd += ["--package", package, "--package-path", str(path)]
            procs = [subprocess.Popen(cmd + ["--role", role, "--log-dir", str(log_dir / role)])
                     for role in ("plant", "controller")]
            for proc in procs:
                proc.wait(timeout=duration * 3 + 120)
        finally:
            server.stop()
    ctrl = json.loads((log_dir / "controller" / "summary.json").read_text())
    plant = json.loads((log_dir / "plant" / "summary_plant.json").read_text())
    return {**figures(ctrl), "plant_process": figures(plant)}


def node_process(args) -> None:
    """One node of an across-processes run (this script started as a child)."""
    cls = session_class(args.package, args.package_path and Path(args.package_path))
    session = make_session(cls, args.duration, Path(args.log_dir), args.rt_priority,
                           node=args.role, bus=args.bus)
    session.run()


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def cpu_ticks() -> list[int]:
    """/proc/stat's CPU line: user nice system idle iowait irq softirq steal ..."""
    return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]


def steal_percent(before: list[int], after: list[int]) -> float:
    """CPU time the hypervisor took from this machine's vCPUs, in % of all CPU time: stalls that
    no scheduling inside the machine can prevent."""
    total = sum(after[:8]) - sum(before[:8])
    return 100.0 * (after[7] - before[7]) / total if total else 0.0


def machine_stalls(seconds: float, priority: int) -> dict:
    """The machine's own floor: a SCHED_FIFO busy loop (in bursts of 0.3 s, 30 % of the time, far
    from the RT throttle) records every gap of more than MISS_GAP between two clock readings, i.e.
    every time the loop did not run although nothing in the machine had a higher priority (the
    hypervisor took the vCPU, an interrupt, a non-preemptible stretch of the kernel). A stall of
    that length in a 1 ms period makes the period's tick miss, whatever the loop does."""
    gaps, spun = [], 0
    with RealtimeSetup(priority, collect=False):
        now = time.perf_counter_ns
        while spun < seconds * 1e9:
            end = now() + 300_000_000
            last = now()
            while last < end:
                t = now()
                if t - last > MISS_GAP:
                    gaps.append(t - last)
                last = t
            spun += 300_000_000
            time.sleep(0.7)
    return {"spun_s": spun * 1e-9, "stalls": len(gaps),
            "stall_percent_of_1ms_periods": 100.0 * len(gaps) / (spun * 1e-6),
            "longest_ms": max(gaps) * 1e-6 if gaps else 0.0}


def print_table(results: dict, rev: str) -> None:
    print(f"{'':44s} {'misses %':>9s} {'late':>5s} {'skipped':>7s} {'p50 ms':>7s} "
          f"{'p99 ms':>7s} {'max ms':>7s} {'steal %':>7s}")
    for name, r in results.items():
        if not isinstance(r, dict) or "miss_percent" not in r:
            continue
        for label, row in ((name, r), (f"{name}, plant process", r.get("plant_process"))):
            if row and "miss_percent" in row:
                print(f"  {label.replace('baseline', rev):42s} {row['miss_percent']:9.3f} "
                      f"{row['late']:5d} {row['skipped']:7d} {row['lateness_p50_ms']:7.3f} "
                      f"{row['lateness_p99_ms']:7.3f} {row['lateness_max_ms']:7.3f} "
                      f"{r['steal_percent']:7.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="REV", help="git revision whose qcar/hil is the old loop")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per run (60)")
    ap.add_argument("--rt-priority", type=int, default=10, help="SCHED_FIFO priority (10)")
    ap.add_argument("--busy-cpu", type=int, default=1, help="CPU of the busy process (1)")
    ap.add_argument("--stall-seconds", type=float, default=10.0,
                    help="seconds of busy loop in the machine-stall measurement (10)")
    ap.add_argument("--json", help="also write the figures to this file")
    for name in ("--node-process", "--role", "--bus", "--log-dir", "--package", "--package-path"):
        ap.add_argument(name, help=argparse.SUPPRESS,
                        **({"action": "store_true"} if name == "--node-process" else {}))
    args = ap.parse_args()
    if args.node_process:
        return node_process(args)
    if not args.baseline:
        ap.error("--baseline REV is required (the revision whose loop is the reference)")
    if args.busy_cpu not in os.sched_getaffinity(0):
        ap.error(f"--busy-cpu {args.busy_cpu}: not one of this process's CPUs "
                 f"{sorted(os.sched_getaffinity(0))}")
    results = {"duration_s": args.duration, "rt_priority": args.rt_priority,
               "baseline": args.baseline, "load_before": load()}
    busy = subprocess.Popen([sys.executable, "-c", BUSY, str(args.busy_cpu)])
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            package = baseline_package(args.baseline, tmp)
            old = session_class(package, tmp)
            runs = {"in-process, this tree": lambda: in_process(Session, args.duration,
                                                                tmp / "in-new", args.rt_priority),
                    "in-process, baseline": lambda: in_process(old, args.duration,
                                                               tmp / "in-old", args.rt_priority),
                    "across processes, this tree": lambda: across_processes(
                        None, None, args.duration, tmp / "x-new", args.rt_priority),
                    "across processes, baseline": lambda: across_processes(
                        package, tmp, args.duration, tmp / "x-old", args.rt_priority)}
            for name, fn in runs.items():
                t, ticks = time.perf_counter(), cpu_ticks()
                results[name] = fn()
                results[name]["steal_percent"] = steal_percent(ticks, cpu_ticks())
                results[name]["load_after"] = load()
                print(f"{name.replace('baseline', args.baseline)} ({time.perf_counter() - t:.0f} s "
                      f"wall): {json.dumps(results[name])}", flush=True)
        results["machine_stalls"] = machine_stalls(args.stall_seconds, args.rt_priority)
        print(f"machine stalls of a SCHED_FIFO busy loop: {json.dumps(results['machine_stalls'])}")
    finally:
        busy.kill()
        busy.wait()
    results["load_after"] = load()
    print(f"1 kHz, {args.duration:g} s per run, SCHED_FIFO {args.rt_priority}, busy process on "
          f"CPU {args.busy_cpu}; load average before {results['load_before']}, after "
          f"{results['load_after']}")
    print_table(results, args.baseline)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
