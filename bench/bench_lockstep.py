"""Lockstep HIL frame path: ticks/s of the fast path, the Python nodes with the generated codecs,
cantools' reference path, an older revision's qcar.hil and the bus-free loop, in one run.

    .venv/bin/python bench/bench_lockstep.py [--duration 5] [--repeats 5] [--baseline REV]

A round measures back to back (in a rotating order, so drift of the machine's load does not
favour one): the bare loop (qcar.Plant + the C++ controller runtime called from Python, no bus:
the floor of any Python node loop), a full in-process session on the ``local`` bus with all logs
(bus.log and both signal CSVs) with its steady ticks in C++ (the fast path, the default), the
same session with every tick in the Python nodes through the generated codecs
(``fast_cycle=False``), the same session with every frame
packed and read by cantools itself (``reference_frames=True``), and with ``--baseline REV`` the
same session through the ``qcar/hil`` package of git revision REV (loaded from ``git show`` into
a temporary package; the C++ core is this tree's). Each figure is the median over the rounds;
the machine may be shared, so the ratios of one run are the figures to compare. Every round
checks that the sessions wrote the same bus.log frames (every line, its stamp in plant time:
older revisions stamped lockstep logs from 0 rather than from the fixed epoch) and the same
signals_plant.csv, byte for byte. Rates are
given per wall second and per CPU second of the benchmark's thread (everything of an in-process
session runs in it): on a loaded machine the CPU figures vary far less between rounds.
"""
from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tempfile
import time
from decimal import Decimal
from pathlib import Path

import numpy as np

import qcar
from qcar.hil.session import Session
from qcar.io.candump import LOCKSTEP_EPOCH

ROAD = "iso8608:C"
CONTROLLER = "velocity:-3000"
ROOT = Path(__file__).resolve().parent.parent


def baseline_package(rev: str, into: Path) -> str:
    """The qcar/hil package of git revision ``rev`` as package ``qcar_hil_baseline`` in ``into``
    (its name returned; ``into`` must be on sys.path, or given as a subprocess's path, to import it)."""
    pkg = into / "qcar_hil_baseline"
    pkg.mkdir()
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", rev,
                            "python/qcar/hil/"], capture_output=True, text=True,
                           check=True).stdout.split()
    if not names:
        sys.exit(f"--baseline {rev}: no python/qcar/hil/ at that revision")
    for name in names:
        (pkg / Path(name).name).write_bytes(subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:{name}"], capture_output=True,
            check=True).stdout)
    return pkg.name


def baseline_session_class(rev: str, into: Path):
    """``Session`` of the qcar/hil package at git revision ``rev``, imported as its own package."""
    name = baseline_package(rev, into)
    sys.path.insert(0, str(into))
    return importlib.import_module(f"{name}.session").Session


def bare_loop(p, road, n):
    """The offline loop order in Python without the bus."""
    plant = qcar.Plant(p, m_C=45.0, road=road, Ts=1e-3, dt=1e-4, solver="fixed", seed=0)
    rt = qcar.controllers.parse_controller_spec(CONTROLLER).runtime(1e-3, plant.y_trim)
    u = 0.0
    t, cpu = time.perf_counter(), time.thread_time()
    for _ in range(n):
        y = plant.sensors()
        plant.tick(u)
        u = rt.update(y)
    return n / (time.perf_counter() - t), n / (time.thread_time() - cpu)


def session_rate(session_class, p, road, duration, log_dir, expect_fast=False, **kw):
    """Ticks/s of a full lockstep session (setup, enable sequence, logs and summary included)."""
    session = session_class(params=p, mass=45.0, road=road, duration=duration, log_dir=log_dir,
                            bus="local",
                            controller=qcar.controllers.parse_controller_spec(CONTROLLER), **kw)
    t, cpu = time.perf_counter(), time.thread_time()
    summary = session.run()
    wall, cpu = time.perf_counter() - t, time.thread_time() - cpu
    if summary["ended"] != "completed":
        sys.exit(f"{log_dir.name}: the session ended {summary['ended']!r}")
    if expect_fast and summary["fast_cycle_ticks"] < 0.9 * summary["ticks"]:
        sys.exit(f"{log_dir.name}: the fast path ran {summary['fast_cycle_ticks']} ticks only")
    return summary["ticks"] / wall, summary["ticks"] / cpu


def bus_frames(path):
    """bus.log's lines with their stamps in plant time: an older revision stamped lockstep frames
    from 0, this one from the fixed LOCKSTEP_EPOCH (the frames and their order are the same)."""
    lines = []
    for line in path.read_text().splitlines():
        stamp, rest = line.split(" ", 1)
        t = Decimal(stamp[1:-1])
        lines.append((t - LOCKSTEP_EPOCH if t >= LOCKSTEP_EPOCH else t, rest))
    return lines


def same_files(dirs):
    """Every session of the round wrote the same bus.log frames and plant signals."""
    first = bus_frames(dirs[0] / "bus.log"), (dirs[0] / "signals_plant.csv").read_bytes()
    for d in dirs[1:]:
        if bus_frames(d / "bus.log") != first[0]:
            sys.exit(f"{d.name}/bus.log differs from {dirs[0].name}/bus.log")
        if (d / "signals_plant.csv").read_bytes() != first[1]:
            sys.exit(f"{d.name}/signals_plant.csv differs from {dirs[0].name}/signals_plant.csv")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="plant seconds per session (5)")
    ap.add_argument("--repeats", type=int, default=5, help="rounds, medians reported (5)")
    ap.add_argument("--baseline", metavar="REV",
                    help="also time the qcar/hil package of this git revision")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    p = qcar.Params.testrig()
    road = qcar.roads.parse_road_spec(ROAD, duration=args.duration + 1.0, seed=1)
    n = int(round(args.duration / 1e-3))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        paths = {"fast": lambda d: session_rate(Session, p, road, args.duration, d,
                                                expect_fast=True),
                 "generated": lambda d: session_rate(Session, p, road, args.duration, d,
                                                     fast_cycle=False),
                 "cantools": lambda d: session_rate(Session, p, road, args.duration, d,
                                                    reference_frames=True)}
        if args.baseline:
            old = baseline_session_class(args.baseline, tmp)
            paths["baseline"] = lambda d: session_rate(old, p, road, args.duration, d)
        rounds = []
        for r in range(args.repeats):
            names = list(paths)
            names = names[r % len(names):] + names[:r % len(names)]
            rates = {"bare": bare_loop(p, road, n)}
            for name in names:
                rates[name] = paths[name](tmp / f"{name}{r}")
            same_files([tmp / f"{name}{r}" for name in paths])
            rounds.append(rates)
            print(f"round {r + 1} (wall / CPU ticks/s): " + ", ".join(
                f"{k} {w:.0f} / {c:.0f}" for k, (w, c) in rates.items()), flush=True)
    labels = {"bare": "bare loop (no bus)", "fast": "HIL, fast path (C++ steady cycle)",
              "generated": "HIL, Python nodes, generated codecs",
              "cantools": "HIL, cantools reference path",
              "baseline": f"HIL, qcar/hil of {args.baseline}"}
    pairs = (("fast", "bare"), ("generated", "bare"), ("cantools", "bare"), ("baseline", "bare"),
             ("generated", "cantools"), ("generated", "baseline"), ("fast", "generated"),
             ("fast", "baseline"))
    out = {}
    print(f"lockstep, {args.duration:g} s sessions, --bus local, all logs; medians of "
          f"{args.repeats} rounds:")
    print(f"  {'':34s} {'wall ticks/s':>12s} {'CPU ticks/s':>12s}")
    for i, clock in enumerate(("wall", "cpu")):
        out[f"{clock}_ticks_per_s"] = {k: float(np.median([r[k][i] for r in rounds]))
                                       for k in rounds[0]}
        out[f"{clock}_ratios"] = {f"{a}/{b}": float(np.median([r[a][i] / r[b][i]
                                                               for r in rounds]))
                                  for a, b in pairs if a in rounds[0] and b in rounds[0]}
    for k in rounds[0]:
        print(f"  {labels[k]:34s} {out['wall_ticks_per_s'][k]:12.0f} "
              f"{out['cpu_ticks_per_s'][k]:12.0f}")
    print("ratios (median of the rounds' ratios):")
    for k in out["wall_ratios"]:
        print(f"  {k:34s} {out['wall_ratios'][k]:12.3f} {out['cpu_ratios'][k]:12.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
