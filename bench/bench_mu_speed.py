"""Benchmark (issue 11): the `qcar mu --gain -7000 --mass 45:125` analysis and one 5x5 mixed mu
evaluation, today's settings against the new ones, measured in the same run.

    baseline: robstab(guarantee=False) with mu_sweep's screening at 40 iterations (the
              implementation before issue 11: gridded bounds only)
    new:      robstab() (the bound proved on the whole frequency axis) with the given screening

Prints wall times (median of --repeats), the ratio baseline/new, both peaks and their relative
difference, and the median time of one 5x5 mussv upper bound at the suspension model's
frequencies.

    .venv/bin/python bench/bench_mu_speed.py [--repeats 1] [--lfr reduced|paper] [--screen 0]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import qcar
from qcar import uncertainty as U
from qcar.robust import mussv
from qcar.robust.analysis import _freq_resp, _lft_matrices


def analysis(p, spec, plant, R, omega, **kw):
    t = time.perf_counter()
    a = U.analyse(p, spec, R, plant=plant, omega=omega, **kw)
    return a, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gain", type=float, default=-7000.0)
    ap.add_argument("--lfr", choices=("reduced", "paper"), default="reduced")
    ap.add_argument("--freqs", type=int, default=220)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--screen", type=int, default=None, help="screen_maxiter of the new run (default: robstab's, 0)")
    a = ap.parse_args(argv)
    p = qcar.Params.testrig()
    spec = U.UncertaintySpec(m_range=(45.0, 125.0), eta_c=0.0, eta_d=0.0, input_unc=0.05)
    plant = U.plant_lfr(p, spec, a.lfr)
    omega = np.geomspace(1.0, 3000.0, a.freqs)
    tb, tn = [], []
    for _ in range(a.repeats):
        base, t = analysis(p, spec, plant, a.gain, omega, guarantee=False, screen_maxiter=40)
        tb.append(t)
        new, t = analysis(p, spec, plant, a.gain, omega, **({} if a.screen is None else {"screen_maxiter": a.screen}))
        tn.append(t)
    mb, mn = statistics.median(tb), statistics.median(tn)
    print(f"qcar mu --gain {a.gain:g} --mass 45:125 ({a.lfr} LFR, {a.freqs} frequencies)")
    print(f"  baseline (grid only, screen 40): {mb:7.2f} s   mu upper {base.mu_upper_peak:.5f} lower {base.mu_lower_peak:.5f}")
    print(f"  new (whole axis, screen {0 if a.screen is None else a.screen}):    {mn:7.2f} s   mu upper {new.mu_upper_peak:.5f} lower {new.mu_lower_peak:.5f}"
          f"   [{new.result.guarantee}, {len(new.result.coverage.intervals)} intervals]")
    print(f"  ratio baseline/new {mb / mn:.2f}; upper differs by {new.mu_upper_peak / base.mu_upper_peak - 1:+.3%}")
    # one 5x5 mixed evaluation (upper bound only, full iterations) at the model's frequencies
    cl = U.rs_setup(p, plant, spec, a.gain)
    A, B, C, D, blk, names, nw, nz, dt, atoms = _lft_matrices(cl)
    Ms = _freq_resp(A, B[:, :nw], C[:nz], D[:nz, :nw], np.geomspace(1.0, 3000.0, 15), 0)
    ts = []
    for M in Ms:
        t = time.perf_counter()
        mussv(M, blk, lower=False)
        ts.append(time.perf_counter() - t)
    print(f"  one {Ms.shape[1]}x{Ms.shape[2]} mixed upper bound: median {1e3 * statistics.median(ts):.1f} ms over {len(ts)} frequencies")


if __name__ == "__main__":
    main()
