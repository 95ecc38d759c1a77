"""Wall time of the stability map (qcar.campaign.stabmap.run_map) against the map of an earlier
revision (``--baseline REV``: its qcar/campaign/stability.py, imported as its own module) and
against the new map with every bracket wide (``--no-seed``, chained as when seeded) and with its
defaults (nonlinear bisections wide, every mass its own task; always measured), on one Dask
LocalCluster, interleaved, median of ``--repeats``.

    .venv/bin/python bench/bench_map.py [--baseline REV] [--repeats 3] [--workers 2]
                                        [--mass 45:125:10] [--roads bump:0.05:0.5,...] [--mu]

Workloads (the same work for every variant):
- nonlinear: the nonlinear limit at every mass for every road, friction on and off (the earlier
  map runs one road on the rig as given per call, so it is called once per road and setting);
- mu (``--mu``): the friction-free μ boundary on the sub-ranges between neighbouring masses at
  60 frequencies, tolerance 100 N s/m (what the earlier map can compute; no cache).
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import qcar
from qcar.campaign import connect
from qcar.campaign.stability import rig_with_friction
from qcar.campaign.stabmap import MapSpec, run_map, sub_ranges
from qcar.plant.roads import parse_road_spec

ROOT = Path(__file__).resolve().parent.parent
DURATION = 3.0


def baseline_module(rev: str, into: Path):
    """qcar/campaign/stability.py of revision ``rev`` as a module of its own."""
    try:
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:python/qcar/campaign/stability.py"],
                              capture_output=True, check=True).stdout
    except subprocess.CalledProcessError:
        sys.exit(f"--baseline {rev}: no python/qcar/campaign/stability.py at that revision")
    path = into / "stability_baseline.py"
    path.write_bytes(text)
    spec = importlib.util.spec_from_file_location("stability_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not hasattr(mod, "stability_map"):
        sys.exit(f"--baseline {rev}: its stability.py has no stability_map (not the earlier map)")
    return mod


def old_map(mod, client, p, masses, roads, frictions, mu: bool) -> dict:
    out = {"nonlinear": []}
    for fr in frictions:
        for r in roads:
            road = parse_road_spec(r, duration=DURATION, seed=1)
            rows = mod.stability_map(client, rig_with_friction(p, fr), masses, [], road, DURATION,
                                     tol=100.0)["nonlinear"]
            out["nonlinear"] += [{**row, "road": r, "friction": fr} for row in rows]
    if mu:
        out["mu"] = mod.stability_map(client, p, [], sub_ranges(masses), parse_road_spec(roads[0], duration=DURATION),
                                      DURATION, 0.0, 0.05, mu_tol=100.0, freqs=60)["mu"]
    return out


def new_map(client, p, masses, roads, frictions, mu: bool, seeded: bool, seed_nonlinear: bool = True) -> dict:
    spec = MapSpec(masses=tuple(masses), roads=tuple(roads), frictions=tuple(frictions),
                   boundaries=("off",) if mu else (), duration=DURATION, seeded=seeded,
                   seed_nonlinear=seed_nonlinear, freqs=60, mu_tol=100.0)
    return run_map(client, p, spec)


def main() -> None:
    from qcar.cli import options

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="REV", help="git revision whose campaign map to time beside the new one")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mass", default="45:125:10")
    ap.add_argument("--roads", default="bump:0.01:0.5,bump:0.02:0.5,bump:0.05:0.5,iso8608:C,iso8608:D")
    ap.add_argument("--frictions", default="on,off")
    ap.add_argument("--mu", action="store_true", help="also the friction-free mu boundary (60 frequencies)")
    args = ap.parse_args()
    p = qcar.Params.testrig()
    masses = options.masses(args.mass)
    roads = args.roads.split(",")
    frictions = args.frictions.split(",")
    times = {"new (seeded)": [], "new (wide brackets)": [], "new (default)": []}
    with tempfile.TemporaryDirectory() as tmp, connect("local", args.workers) as client:
        variants = {"new (seeded)": lambda: new_map(client, p, masses, roads, frictions, args.mu, True),
                    "new (wide brackets)": lambda: new_map(client, p, masses, roads, frictions, args.mu, False),
                    "new (default)": lambda: new_map(client, p, masses, roads, frictions, args.mu, True, False)}
        if args.baseline:
            mod = baseline_module(args.baseline, Path(tmp))
            label = f"campaign map of {args.baseline}"
            times[label] = []
            variants[label] = lambda: old_map(mod, client, p, masses, roads, frictions, args.mu)
        runs = {}
        for k in range(args.repeats):
            for name, fn in variants.items():
                t0 = time.perf_counter()
                res = fn()
                times[name].append(time.perf_counter() - t0)
                runs.setdefault(name, res)
                print(f"repeat {k + 1}: {name}: {times[name][-1]:.1f} s", file=sys.stderr, flush=True)
    work = f"{len(masses)} masses x {len(roads)} roads x friction {'/'.join(frictions)}" + \
           (f" + mu friction off on {len(masses) - 1} sub-ranges (60 frequencies)" if args.mu else "")
    print(f"workload: {work}; LocalCluster({args.workers}); median of {args.repeats}")
    ref = statistics.median(times["new (seeded)"])
    print("| variant | median wall [s] | runs [s] | simulations | analyses | vs new (seeded) |")
    print("|---|---:|---|---:|---:|---:|")
    for name, ts in times.items():
        res = runs[name]
        sims = sum(r.get("simulations", 0) for r in res["nonlinear"])
        ana = sum(r.get("analyses", 0) for r in res.get("mu", []))
        med = statistics.median(ts)
        print(f"| {name} | {med:.1f} | {', '.join(f'{t:.1f}' for t in ts)} | {sims} | {ana} | {med / ref:.2f}x |")
    # the variants must find the same limits (within the bisection tolerance each, 100 N s/m)
    limits = {name: {(r["m_C"], r["road"], r["friction"]): r["R_stable"] for r in res["nonlinear"]}
              for name, res in runs.items()}
    ref_limits = limits["new (wide brackets)"]
    seeds = {name: sorted({r.get("seed", "wide") for r in res["nonlinear"]}) for name, res in runs.items()}
    print(f"brackets: {seeds}")
    for name, lim in limits.items():
        diff = max(abs(lim[k] - ref_limits[k]) for k in ref_limits)
        print(f"{name}: largest difference of a nonlinear limit from the wide-bracket map {diff:.0f} N s/m")


if __name__ == "__main__":
    main()
