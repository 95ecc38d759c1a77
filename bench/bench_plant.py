"""Plant benchmark: the C++ fixed stepper and CVODE against SciPy solve_ivp (RK45, LSODA) running
the same model written in Python (eq. 8 friction, actuator lag, sensor lags), at equal accuracy;
then the batch in SIMD lanes against the scalar batch and, with --baseline REV, the single case and
the scalar batch of revision REV (built in a temporary directory), all in the same run.

Prints ratios measured in this run (medians), the 10 s / 0.1 ms figure and batch scaling.
Run: .venv/bin/python bench/bench_plant.py [--baseline REV [--build-dir DIR]] [--repeats 7] [--skip-scipy]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import LSODA, RK45

if os.environ.get("QCAR_BENCH_BASELINE_PATH"):
    # a baseline worker: that revision's qcar, not the editable install's (its finder comes first)
    sys.meta_path[:] = [f for f in sys.meta_path if type(f).__name__ != "ScikitBuildRedirectingFinder"]
    sys.path.insert(0, os.environ["QCAR_BENCH_BASELINE_PATH"])

import qcar  # noqa: E402
from qcar.plant.simulation import _plant  # noqa: E402

T_END = 2.0          # simulated seconds for the solver comparison
REPEATS = 5
SCIPY_BUDGET = 60.0   # wall seconds each SciPy method may use


class PythonRig:
    """The rig's right-hand side in plain Python/numpy: the obvious SciPy alternative. The friction
    mode is selected inside the right-hand side (solve_ivp has no mode switching)."""

    def __init__(self, p: qcar.Params, m_C: float, road: qcar.roads.Road):
        c = p.to_core()
        self.p, self.m_C, self.road = p, m_C, road
        self.free = c.strut.free_length
        self.tr = qcar.trim(p, m_C)
        z = np.asarray(road.z)
        self.z = z
        self.m = np.gradient(z) if len(z) > 2 else np.zeros_like(z)  # Catmull-Rom tangents (per sample)
        self.m[1:-1] = 0.5 * (z[2:] - z[:-2])
        self.sens = [p.sensors.acceleration, p.sensors.arm_angle, p.sensors.velocity]

    def road_at(self, t):
        s = (t - self.road.t0) / self.road.dt
        k = min(max(int(s), 0), len(self.z) - 2)
        u = s - k
        p0, p1, m0, m1 = self.z[k], self.z[k + 1], self.m[k], self.m[k + 1]
        u2, u3 = u * u, u * u * u
        zr = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        zrd = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * m1)
        return zr, zrd / self.road.dt

    def rhs(self, t, x, u_act=0.0):
        p, g, fr = self.p, self.p.geometry, self.p.friction
        mC, mW, lt, grav = self.m_C, p.masses.m_W, g.l_Tstar, p.masses.gravity
        zc, zcd, phi, phid, Fa, Fad, L = x[:7]
        s, c = math.sin(phi), math.cos(phi)
        k = g.l_A * g.l_T
        lS = math.sqrt(g.l_A ** 2 + g.l_T ** 2 + 2 * k * c)
        dl = -k * s / lS
        ddl = (-k * c - dl * dl) / lS
        lSd = dl * phid
        zr, zrd = self.road_at(t)
        xi = zr - (zc - lt * c)
        xid = zrd - (zcd + lt * s * phid)
        FR = p.tyre.c_W * xi + p.tyre.d_W * xid
        if p.tyre.lift_off and (xi <= 0 or FR <= 0):
            FR = 0.0
        F_other = p.spring.c * (self.free - lS) - p.damper.d * lSd + Fa
        det = mW * lt * lt * (mC + mW * c * c)
        hz = FR - (mC + mW) * grav - mW * lt * c * phid * phid
        hp0 = s * lt * FR - mW * grav * lt * s
        a_phi, b_phi = ((mC + mW) * hp0 - mW * lt * s * hz) / det, (mC + mW) * dl / det
        a_z, b_z = (mW * lt * lt * hz - mW * lt * s * hp0) / det, -mW * lt * s * dl / det
        req = (((-lSd / fr.tau_stick) - ddl * phid * phid) / dl - a_phi) / b_phi - F_other
        if abs(lSd) <= fr.eps and abs(req) <= L:
            Ff = req
        else:
            direction = (1 if lSd > 0 else -1) if abs(lSd) > fr.eps else (1 if -req > 0 else -1)
            Ff = -L * direction - fr.d_visc * lSd
        FS = F_other + Ff
        phidd, zcdd = a_phi + b_phi * FS, a_z + b_z * FS
        a = p.actuator
        Fadd = (u_act - Fa - 2 * a.d * a.T * Fad) / (a.T * a.T)
        target = fr.F_coul + (fr.F_stat - fr.F_coul) * math.exp(-abs(lSd) / fr.v_strib)
        dx = [zcd, zcdd, phid, phidd, Fad, Fadd, (target - L) / fr.T_strib]
        for y, sn, (xs, xsd) in zip((zcdd, phi, zcd), self.sens, zip(x[7::2], x[8::2])):
            dx += [xsd, (y - xs - 2 * sn.d * sn.T * xsd) / (sn.T * sn.T)]
        return dx

    def x0(self):
        tr = self.tr
        x = np.zeros(13)
        x[0], x[2], x[6], x[9] = tr.z_C0, tr.phi0, self.p.friction.F_stat, tr.phi0
        return x


def scipy_run(rig, method, budget):
    """SciPy's solver stepped by hand (as solve_ivp does) so that a wall-clock budget can stop it:
    with the friction's mode switch inside the right-hand side, LSODA can crawl for minutes.
    Returns the time reached, z_C on the 1 ms grid up to there, and the evaluations."""
    cls = {"RK45": RK45, "LSODA": LSODA}[method]
    solver = cls(rig.rhs, 0.0, rig.x0(), T_END, rtol=1e-7, atol=1e-10, max_step=1e-3)
    grid = np.arange(0.0, T_END + 1e-12, 1e-3)
    zs, i, start = [rig.x0()[0]], 1, time.perf_counter()
    while solver.status == "running" and time.perf_counter() - start < budget:
        solver.step()
        dense = solver.dense_output()
        while i < len(grid) and grid[i] <= solver.t:
            zs.append(dense(grid[i])[0])
            i += 1
    return grid[i - 1], np.array(zs), solver.nfev


def median_time(fn, repeats=REPEATS):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def scipy_comparison():
    p = qcar.Params.testrig()
    road = qcar.roads.iso8608("C", speed=10.0, duration=T_END + 0.5, seed=1)
    print(f"passive rig, 45 kg, ISO 8608 class C at 10 m/s, {T_END:g} s simulated, full model "
          "(eq. 8 friction, actuator lag, 3 sensor lags); medians of repeated runs")

    ref = qcar.simulate(p, 45.0, road=road, t_end=T_END, settle=0.0, solver="cvode", rtol=1e-11, atol=1e-11)
    zref = ref["z_C"]

    t_fix, fix = median_time(lambda: qcar.simulate(p, 45.0, road=road, t_end=T_END, settle=0.0, dt=1e-4))
    t_cv, cv = median_time(lambda: qcar.simulate(p, 45.0, road=road, t_end=T_END, settle=0.0, solver="cvode",
                                                 rtol=1e-7, atol=1e-7))
    rig = PythonRig(p, 45.0, road)
    scipy_runs = {}
    for method in ("RK45", "LSODA"):
        t0 = time.perf_counter()
        t_reached, z, nfev = scipy_run(rig, method, budget=SCIPY_BUDGET)
        scipy_runs[method] = (time.perf_counter() - t0, t_reached, z, nfev)

    print(f"{'solver':<38} {'wall [ms]':>10} {'real-time x':>12} {'max |z_C err| [m]':>18} {'vs RK45':>9}")
    rk45_rate = scipy_runs["RK45"][1] / scipy_runs["RK45"][0]  # simulated s per wall s
    n = len(zref)
    for name, wall, sim_t, z in (("C++ fixed RK4, dt = 0.1 ms", t_fix, T_END, fix["z_C"]),
                                 ("C++ CVODE (BDF, roots), rtol 1e-7", t_cv, T_END, cv["z_C"])):
        err = np.max(np.abs(np.asarray(z) - zref))
        print(f"{name:<38} {1e3 * wall:>10.2f} {sim_t / wall:>12.1f} {err:>18.2e} {sim_t / wall / rk45_rate:>8.0f}x")
    for method, (wall, sim_t, z, nfev) in scipy_runs.items():
        m = min(len(z), n)
        err = np.max(np.abs(np.asarray(z[:m]) - zref[:m]))
        note = "" if sim_t >= T_END - 1e-9 else f"  (stopped after {SCIPY_BUDGET:g} s wall at t = {sim_t:.2f} s)"
        print(f"{'SciPy solve_ivp ' + method + ', rtol 1e-7':<38} {1e3 * wall:>10.0f} {sim_t / wall:>12.2f} "
              f"{err:>18.2e} {sim_t / wall / rk45_rate:>8.2f}x{note}")
    print(f"C++ fixed stepper: {1e9 * t_fix / fix.summary['fixed_steps']:.0f} ns per step (the loop, events and "
          "recording included)")

    long_road = qcar.roads.iso8608("C", speed=10.0, duration=10.5, seed=2)
    t10, _ = median_time(lambda: qcar.simulate(p, 45.0, road=long_road, controller="velocity:-3000", t_end=10.0,
                                               dt=1e-4, record_every=10_000, settle=0.0))
    print(f"10 s simulated at a 0.1 ms fixed step with R = -3000 (signals every 10 s: the summary, in effect): "
          f"{1e3 * t10:.1f} ms (real-time factor {10.0 / t10:.0f})")

    masses = np.linspace(45, 125, 8)
    ctrls = ["passive", "velocity:-3000"]
    roads = [qcar.roads.iso8608("C", 10.0, 5.0, seed=s) for s in (1, 2)]
    base = None
    for threads in (1, 2):
        t, _ = median_time(lambda: qcar.simulate_batch(p, masses, ctrls, roads, t_end=5.0, threads=threads, settle=0.0),
                           repeats=3)
        base = base or t
        print(f"batch of {len(masses) * len(ctrls) * len(roads)} cases x 5 s, {threads} thread(s): {1e3 * t:.0f} ms "
              f"({len(masses) * len(ctrls) * len(roads) / t:.1f} cases/s, speed-up {base / t:.2f})")



# ---- the batch in SIMD lanes, the single case, against a baseline revision ------------------------

ROOT = Path(__file__).resolve().parents[1]
BATCH_MASSES = [45.0, 56.4, 67.9, 79.3, 90.7, 102.1, 113.6, 125.0]
BATCH_CTRLS = ["passive", "velocity:-3000"]
SINGLE_RUNS = 5      # runs of the single case per round (its best counts)


def worker(lanes: int | None) -> None:
    """One measurement in this process (whichever qcar is importable): CPU-ns per fixed step of one case
    (2 s, 45 kg, class C; the best of SINGLE_RUNS runs) and the batch's cases per CPU second (32 cases
    x 5 s on one thread; lanes None: the revision's own default, which has no lanes option before they
    came). Prints JSON."""
    p = qcar.Params.testrig()
    road = qcar.roads.iso8608("C", speed=10.0, duration=T_END + 0.5, seed=1)
    qcar.simulate(p, 45.0, road=road, t_end=T_END, settle=0.0, dt=1e-4)  # warm-up
    single = math.inf
    for _ in range(SINGLE_RUNS):  # the best of a few: what a quiet machine gives, less the others' spells
        t0 = time.thread_time()  # CPU time of this thread, which runs the C++ loop: robust to a loaded machine
        r = qcar.simulate(p, 45.0, road=road, t_end=T_END, settle=0.0, dt=1e-4)
        single = min(single, 1e9 * (time.thread_time() - t0) / r.summary["fixed_steps"])
    roads = [qcar.roads.iso8608("C", 10.0, 5.0, seed=s) for s in (1, 2)]
    kw = {} if lanes is None else {"lanes": lanes}
    c0 = time.process_time()
    b = qcar.simulate_batch(p, BATCH_MASSES, BATCH_CTRLS, roads, t_end=5.0, threads=1, settle=0.0, **kw)
    cpu = time.process_time() - c0
    print(json.dumps({"qcar": qcar.__file__, "ns_per_step": single, "cases_per_cpu_s": len(b) / cpu,
                      "rms_acc": [float(v) for v in b["rms_acc"]]}))


def build_baseline(rev: str, into: Path) -> Path:
    """Revision rev's Python package with its own qcar._plant, built under into (kept there: a second
    run with the same --build-dir reuses it); returns its python/."""
    src = into / "src"
    if list((src / "python" / "qcar").glob("_plant*.so")):
        return src / "python"
    src.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True)
    if archive.returncode != 0:
        sys.exit(f"--baseline {rev}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive.stdout, check=True)
    pybind = subprocess.run([sys.executable, "-m", "pybind11", "--cmakedir"], capture_output=True, text=True,
                            check=True).stdout.strip()
    build = src / "build"
    print(f"building qcar._plant of {rev} in {build} ...", flush=True)
    subprocess.run(["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release", "-DQCAR_BUILD_TESTS=OFF",
                    "-DQCAR_BUILD_FMU=OFF", f"-DPython_EXECUTABLE={sys.executable}", f"-Dpybind11_DIR={pybind}"],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", str(build), "--target", "_plant", "-j2"], check=True, stdout=subprocess.DEVNULL)
    for so in build.glob("_plant*.so"):
        shutil.copy(so, src / "python" / "qcar" / so.name)
    return src / "python"


def run_worker(pythonpath: Path | None, lanes: int | None) -> dict:
    env = dict(os.environ)
    env.pop("QCAR_BENCH_BASELINE_PATH", None)
    if pythonpath is not None:
        env["QCAR_BENCH_BASELINE_PATH"] = str(pythonpath)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "none" if lanes is None else str(lanes)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(ROOT))
    if out.returncode != 0:
        sys.exit(f"worker failed: {out.stderr.strip()}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if pythonpath is not None and not res["qcar"].startswith(str(pythonpath)):
        sys.exit(f"the baseline worker imported {res['qcar']}, not the baseline's qcar")
    return res


def lanes_comparison(baseline: str | None, repeats: int, build_dir: str | None) -> None:
    with tempfile.TemporaryDirectory(prefix="qcar-bench-plant-") as tmp:
        base_path = build_baseline(baseline, Path(build_dir or tmp)) if baseline else None
        variants = {"lanes 4": (None, 4), "lanes 1": (None, 1)}
        if base_path is not None:
            variants[f"{baseline}"] = (base_path, None)
        runs = {k: [] for k in variants}
        for r in range(repeats):  # rounds in rotating order: a slow spell of the machine hits every variant
            names = list(variants)
            for name in names[r % len(names):] + names[:r % len(names)]:
                runs[name].append(run_worker(*variants[name]))
                print(f"  round {r + 1}, {name}: {runs[name][-1]['cases_per_cpu_s']:.1f} cases per CPU-s, "
                      f"{runs[name][-1]['ns_per_step']:.0f} ns per step", flush=True)
    med = {k: {m: statistics.median(x[m] for x in v) for m in ("ns_per_step", "cases_per_cpu_s")}
           for k, v in runs.items()}
    same = all(x["rms_acc"] == runs["lanes 1"][0]["rms_acc"] for x in runs["lanes 4"] + runs["lanes 1"])
    print(f"\nbatch of {len(BATCH_MASSES) * len(BATCH_CTRLS) * 2} cases x 5 s on one thread, and one case (2 s, "
          f"0.1 ms steps); medians of {repeats} rounds; lane kernel: {_plant.lane_isa()}")
    print(f"{'':<28} {'cases per CPU-s':>16} {'CPU-ns per step (1 case)':>26}")
    for k, m in med.items():
        label = {"lanes 4": "this build, lanes=4", "lanes 1": "this build, lanes=1"}.get(k, f"revision {k}")
        print(f"{label:<28} {m['cases_per_cpu_s']:>16.1f} {m['ns_per_step']:>26.0f}")
    print(f"lanes=4 / lanes=1: {med['lanes 4']['cases_per_cpu_s'] / med['lanes 1']['cases_per_cpu_s']:.2f}x cases "
          f"per CPU-s; the two give the same rms_acc on every case: {same}")
    if base_path is not None:
        b = med[baseline]
        print(f"lanes=4 / {baseline}'s batch: {med['lanes 4']['cases_per_cpu_s'] / b['cases_per_cpu_s']:.2f}x cases per "
              f"CPU-s; single case: {med['lanes 1']['ns_per_step']:.0f} CPU-ns per step against {b['ns_per_step']:.0f} "
              f"({b['ns_per_step'] / med['lanes 1']['ns_per_step']:.2f}x)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="REV", help="also measure revision REV (git), built in a temporary directory")
    ap.add_argument("--repeats", type=int, default=7, help="rounds of the lanes comparison (default 7)")
    ap.add_argument("--skip-scipy", action="store_true", help="only the lanes and baseline comparison")
    ap.add_argument("--build-dir", help="where to build (and keep) the baseline; default: a temporary directory")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(None if args.worker == "none" else int(args.worker))
        return
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    if not args.skip_scipy:
        scipy_comparison()
    lanes_comparison(args.baseline, args.repeats, args.build_dir)


if __name__ == "__main__":
    main()
